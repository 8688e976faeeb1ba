# SmolLM2-135M-Instruct + LoRA (rank 16) on the CPU: `align2act llm convert-smollm2` first; set `model:` to
# the printed folder (default ~/.cache/align2act/smollm2-135m-instruct).
data: data/train.jsonl
output_dir: runs/smollm2_lora
model: ~/.cache/align2act/smollm2-135m-instruct
lora: true
lora_rank: 16
lora_alpha: 32
train_norms: true
lora_bias: all
max_tokens: 2048
epochs: 1
batch_size: 1
grad_accum: 2
lr: 2.0e-4
min_lr: 2.0e-5
weight_decay: 0.02
grad_clip: 2.0
warmup_steps: 50
dtype: fp32
seed: 0
save_every: 100
num_threads: 2
