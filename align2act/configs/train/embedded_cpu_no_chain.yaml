# The chain ablation (the paper's Table: with vs without the chain): the embedded default's model, data and
# budget, trained to write the trajectory only. The same scenarios and frames as `embedded_cpu`, answers
# without the four chain steps (~2 min; SmolLM2 converted first, as in embedded_cpu.yaml):
#   align2act data build --split builtin-train --n 4000 --frames-per-scenario 5 --instruction-style short \
#       --frame-mode route_delta --max-agents 8 --no-chain --out data/train_no_chain.jsonl
# then `align2act train --config embedded_cpu_no_chain` and `align2act train --config embedded_cpu_no_chain_phase2`
# (the two phases of the embedded default: 1000 + 1000 steps). The trained model's prompt_config.json (written
# from the data's card) tells the planner to prompt, decode and parse without the chain.
data: data/train_no_chain.jsonl
output_dir: runs/embedded_no_chain
max_tokens: 1024
epochs: 2
max_steps: 1000
batch_size: 8
grad_accum: 1
lr: 1.0e-3
min_lr: 1.0e-4
warmup_steps: 40
save_every: 100
num_threads: 2
