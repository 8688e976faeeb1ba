# The paper's fine-tuning settings (Align2Act on LLaMA-2-7B with LoRA). Needs a GPU; on this CPU it is a
# reference only. `model:` is a local HF folder holding LLaMA-2-7B (not downloaded by this project).
data: data/train.jsonl
output_dir: runs/paper_llama2_7b
model: /path/to/Llama-2-7b-hf
lora: true
lora_rank: 16
lora_alpha: 16
lora_dropout: 0.05
train_norms: true        # RMSNorm weights via peft modules_to_save
lora_bias: all
add_biases: false        # true: attention_bias/mlp_bias zero-initialised (Accessory's bias tuning, 41.6 M)
max_tokens: 2048
epochs: 6
batch_size: 1
grad_accum: 2
lr: 5.0e-5
min_lr: 5.0e-6           # cosine decay
weight_decay: 0.02
grad_clip: 2.0
warmup_epochs: 1.0       # warm-up during the first epoch
dtype: bf16
seed: 0
save_every: 500
