# Phase 2 of the embedded default: continue from phase 1 (`embedded_cpu`) at a lower learning rate, on the
# same data. `align2act train --config embedded_cpu_phase2`.
data: data/train.jsonl
output_dir: runs/embedded_phase2
model: runs/embedded/model   # phase 1's output (its tokenizer comes with it)
max_tokens: 1024
epochs: 2
max_steps: 1000
batch_size: 8
grad_accum: 1
lr: 3.0e-4
min_lr: 3.0e-5
warmup_steps: 20
save_every: 100
num_threads: 2
