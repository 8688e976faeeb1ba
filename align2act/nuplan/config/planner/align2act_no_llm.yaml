# Align2Act without the LLM (rule proposals -> shield -> MPC): `planner=align2act_no_llm`.
align2act_no_llm:
  _target_: align2act.nuplan.planner.Align2ActPlanner
  _convert_: 'all'
  config: no_llm
  shield: true
  mpc: true
  mpc_backend: null
  model: null
  adapter: null
  replan_every: null
  map_radius: 120.0
  max_agents: 32
