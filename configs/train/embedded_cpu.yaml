# The embedded default: a small LLaMA trained from scratch on this project's data, on a 2-core CPU.
# First: `align2act data build --split builtin-train --n 1000 --frames-per-scenario 6 --instruction-style short
#          --out data/train.jsonl` (~530 tokens per sample). Measured ~1.2-1.9 s per sample-pass on this shared
#          2-core CPU -> 3 epochs of 1000 samples is about 1 hour.
data: data/train.jsonl
output_dir: runs/embedded
model: embedded
model_config: {hidden_size: 256, intermediate_size: 768, num_hidden_layers: 4, num_attention_heads: 8,
               num_key_value_heads: 4}
tokenizer_vocab: 1024    # BPE trained on the corpus, digits one per token
lora: false
max_tokens: 2048
epochs: 3
batch_size: 1
grad_accum: 2
lr: 1.0e-3
min_lr: 1.0e-4
weight_decay: 0.02
grad_clip: 2.0
warmup_steps: 100
dtype: fp32              # bf16 is ~8x slower on this CPU (no AVX-512/AMX)
seed: 0
save_every: 200
num_threads: 2
