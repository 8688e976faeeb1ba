# The LLM stage of the planner. `model: embedded` = the project's own trained model (committed under
# align2act/assets/models/embedded, with its own prompt_config.json); `smollm2` = the converted SmolLM2-135M-Instruct; or any HF folder.
model: embedded
adapter: null            # a peft LoRA folder (safetensors) on top of `model`
dtype: fp32              # bf16 measured 8x slower on this CPU
prompt:
  max_agents: 32
  agent_range_m: 80.0
  route_step_m: 10.0
  route_min_ahead_m: 40.0
  route_max_ahead_m: 120.0
  history_step_s: 0.5
  history_s: 2.0
  turn_lookahead_m: 300.0
  instruction_style: full   # short for models trained from scratch here (~60 tokens)
  frame_mode: route_delta  # ego (the paper's) | route | route_delta: route_delta planned best in closed loop
                           # (embedded MODEL_CARD.md); route frames cost ~100 vs ~138 SmolLM2 tokens for 16 poses
generation:
  max_new_tokens: 400
  temperature: 0.0       # the paper: greedy
  top_p: 0.75
  constrained: true
  prefix_cache: true
  seed: 0
