# Phase 2 of the embedded default: continue from phase 1 (configs/train/embedded_cpu.yaml) at a lower
# learning rate, on the same data. `align2act train --config configs/train/embedded_cpu_phase2.yaml`.
data: data/train.jsonl
output_dir: runs/embedded_phase2
model: runs/embedded/model   # phase 1's output (its tokenizer comes with it)
lora: false
max_tokens: 1024
epochs: 2
max_steps: 1000
batch_size: 8
grad_accum: 1
lr: 3.0e-4
min_lr: 3.0e-5
weight_decay: 0.02
grad_clip: 2.0
warmup_steps: 20
dtype: fp32
seed: 0
save_every: 100
log_every: 10
num_threads: 2
