# The embedded default: a small LLaMA trained from scratch on this project's data, on a 2-core CPU
# (~15 min on an idle 2-core machine). Data first (~2 min):
#   align2act data build --split builtin-train --n 4000 --frames-per-scenario 5 --instruction-style short \
#       --frame-mode route_delta --max-agents 8 --out data/train.jsonl
# then `align2act train --config configs/train/embedded_cpu.yaml`. The committed model under
# align2act/assets/models/embedded/ was trained with exactly these settings (see its MODEL_CARD.md).
data: data/train.jsonl
output_dir: runs/embedded
model: embedded          # a fresh LlamaConfig (model_config) with a BPE trained on the corpus
model_config: {hidden_size: 256, intermediate_size: 768, num_hidden_layers: 4, num_attention_heads: 8,
               num_key_value_heads: 4}
tokenizer_vocab: 1024    # digits one token each
lora: false
max_tokens: 1024
epochs: 2
max_steps: 1000
batch_size: 8
grad_accum: 1
lr: 1.0e-3
min_lr: 1.0e-4
weight_decay: 0.02
grad_clip: 2.0
warmup_steps: 40
dtype: fp32              # bf16 is ~8x slower on this CPU (no AVX-512/AMX)
seed: 0
save_every: 100
log_every: 10
num_threads: 2
