# The `rules` planner (the shield's rule proposals scored by its rules, no LLM, no MPC): `planner=align2act_rules`.
align2act_rules:
  _target_: align2act.nuplan.planner.Align2ActRulesPlanner
  _convert_: 'all'
  config: null             # a shield config name or YAML path; null: the defaults
  map_radius: 120.0
  max_agents: 32
