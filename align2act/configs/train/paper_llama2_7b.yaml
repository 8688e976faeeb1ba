# The paper's fine-tuning settings (Align2Act on LLaMA-2-7B with LoRA). Needs a GPU; on this CPU it is a
# reference only. `model:` is a local HF folder holding LLaMA-2-7B (not downloaded by this project).
# TrainConfig's defaults (align2act/llm/config.py) are the paper's: 6 epochs of 2048 tokens, batch 1 x 2
# accumulated, lr 5e-5 cosine to 5e-6 after a one-epoch warm-up, weight decay 0.02, clip 2.0; and so are
# LoraSettings' (rank 16, alpha 16, dropout 0.05 on the attention and MLP projections, RMSNorm weights
# trained, bias "all"). add_biases: true adds zero-initialised attention/MLP biases (Accessory's bias
# tuning, 41.6 M trainable parameters).
data: data/train.jsonl
output_dir: runs/paper_llama2_7b
model: /path/to/Llama-2-7b-hf
lora: {}
dtype: bf16
save_every: 500
