# Every scenario of the builder's split / paths: `scenario_filter=align2act_all`.
_target_: nuplan.planning.scenario_builder.scenario_filter.ScenarioFilter
_convert_: 'all'
scenario_types: null          # our scenario types (nuPlan's names), e.g. [starting_left_turn]
scenario_tokens: null         # our scenario ids (builtin/<type>/<seed>) or tokens
log_names: null               # (does not apply to our scenarios)
map_names: null               # (does not apply to our scenarios)
num_scenarios_per_type: null
limit_total_scenarios: null   # int: a count; float < 1: a fraction
timestamp_threshold_s: null
ego_displacement_minimum_m: null
ego_start_speed_threshold: null
ego_stop_speed_threshold: null
speed_noise_tolerance: null
expand_scenarios: false
remove_invalid_goals: false
shuffle: false
