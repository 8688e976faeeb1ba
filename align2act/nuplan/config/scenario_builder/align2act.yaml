# Our scenarios for nuPlan's run_simulation: `scenario_builder=align2act` (needs NUPLAN_SIMULATION_ALLOW_ANY_BUILDER=1).
_target_: align2act.nuplan.scenario_builder.Align2ActScenarioBuilder
_convert_: 'all'
split: builtin-test14   # builtin-test14 | builtin-train | handbuilt | null
paths: null             # imported scenario files / folders (align2act scenarios import --out ...)

defaults:
  - vehicle_parameters: nuplan_vehicle_parameters  # nuPlan's configs read scenario_builder.vehicle_parameters
