# Issue 12's facts experiment: the embedded default's model and optimiser on four times its data, prompts that
# state the lead, the ego's step and the agents near the nominal drive (PromptConfig.facts). One phase, sized to
# the 60-minute budget on a 2-core CPU with the data build included: ~9 min for 16 000 samples (SmolLM2
# converted first, as in embedded_cpu.yaml), then 1100 steps in ~42 min (2535 s measured: the prompts are a fifth
# longer than embedded_cpu's, so a step costs more):
#   align2act data build --split builtin-train --n 16000 --frames-per-scenario 5 --instruction-style short \
#       --frame-mode route_delta --max-agents 8 --facts --out data/train_facts.jsonl
# then `align2act train --config embedded_cpu_facts`. The trained model's prompt_config.json (from the data's
# card) tells the planner to prompt with the facts. Results: docs/results.md ("Prompt facts and four times
# the data").
data: data/train_facts.jsonl
output_dir: runs/embedded_facts
max_tokens: 1024
epochs: 1
max_steps: 1100
batch_size: 8
grad_accum: 1
lr: 1.0e-3
min_lr: 1.0e-4
warmup_steps: 40
save_every: 500
num_threads: 2
