# Phase 2 of the chain ablation (see embedded_cpu_no_chain.yaml): as `embedded_cpu_phase2`, on the data without
# the chain. `align2act train --config embedded_cpu_no_chain_phase2`.
data: data/train_no_chain.jsonl
output_dir: runs/embedded_no_chain_phase2
model: runs/embedded_no_chain/model   # phase 1's output (its tokenizer comes with it)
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
