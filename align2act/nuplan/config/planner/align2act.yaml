# Align2Act (LLM proposal -> shield -> MPC) as a nuPlan planner: `planner=align2act`.
# Ablations are one override each, e.g. `planner.align2act.shield=false`, `planner.align2act.config=no_llm`.
align2act:
  _target_: align2act.nuplan.planner.Align2ActPlanner
  _convert_: 'all'
  config: default          # a pipeline config name (align2act/configs/pipeline/) or a YAML path
  shield: true             # the rule shield on / off
  mpc: true                # the MPC smoother on / off
  mpc_backend: null        # osqp | ipopt | fatrop; null: as the pipeline config says
  model: null              # the LLM (HF folder, "embedded", "smollm2"); null: as the pipeline config says
  adapter: null            # a LoRA adapter folder on top of `model`
  replan_every: null       # simulation steps between LLM calls; null: as the pipeline config says
  map_radius: 120.0        # m of map around the ego converted for the planner
  max_agents: 32           # nearest agents the planner sees
