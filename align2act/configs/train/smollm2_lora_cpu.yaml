# SmolLM2-135M-Instruct + LoRA (rank 16) on the CPU: `align2act llm convert-smollm2` first; set `model:` to
# the printed folder (default ~/.cache/align2act/smollm2-135m-instruct).
data: data/train.jsonl
output_dir: runs/smollm2_lora
model: ~/.cache/align2act/smollm2-135m-instruct
lora:
  alpha: 32
epochs: 1
lr: 2.0e-4
min_lr: 2.0e-5
warmup_steps: 50
save_every: 100
num_threads: 2
