# The full Align2Act pipeline: LLM proposal -> shield -> MPC.
llm:
  enabled: true
  model: null          # null = the embedded default model
  adapter: null
  replan_every: 10     # steps (0.1 s each) between LLM calls; shield and MPC run every step
  temperature: 0.0     # the paper decodes greedily ...
  top_p: 0.75          # ... with top-p 0.75 when sampling
  constrained: true
  max_new_tokens: 400
shield: true
shield_config: null    # configs/shield/default.yaml defaults
mpc: true
mpc_config: null       # configs/mpc/default.yaml defaults (OSQP)
mpc_error_blend_curvature: 0.1   # 1/m: with the MPC on, rule proposals blend the ego's lateral error out this
                                 # gently (the MPC braked to follow the rules planner's fast blend); 0: off
