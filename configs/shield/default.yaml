# Shield defaults (DESIGN §4, §5). Unknown keys are rejected by shield.config.load_config.
hazard_distance: 3.0          # m, footprint-to-footprint: < this is a hazard
critical_distance: 1.5        # m, < this is critical; overlap is a collision
drivable_tolerance: 0.3       # m, a corner farther outside the drivable area than this is a violation (nuPlan)
speed_tolerance: 0.0          # m/s allowed above the limit
at_limit_band: 0.1            # m/s below the limit that still counts as "at the limit"
accel_at_limit_tolerance: 0.1 # m/s^2 of acceleration tolerated while at/above the limit
comfort_decel: 3.0            # m/s^2, yellow light: stop if doable within this; re-timed stops use it
stop_line_margin: 0.5         # m, front bumper stops this far before a stop line
agent_stop_margin: 2.0        # m, extra distance kept to an agent we stop for
# kinematic bounds, matching the MPC (DESIGN §6)
accel_min: -4.0
accel_max: 2.3
jerk_max: 4.0
max_curvature: 0.2216         # 1/m, tan(0.6 rad steering) / wheelbase 3.089
yaw_rate_max: 0.9             # rad/s
speed_max: 40.0               # m/s, sanity bound
max_reverse_speed: 0.5        # m/s backward motion tolerated (noise at standstill)
min_step_for_curvature: 0.2   # m, curvature is not measured over shorter steps
reach_tolerance: 1.0          # m, first pose vs what the current state can reach
reach_heading_tolerance: 0.2  # rad
kinematic_bound_slack: 0.05   # fraction above a bound tolerated (finite-difference noise of 0.5 s poses)
pose_counts: [16, 80]         # accepted proposal lengths
max_horizon: 8.05             # s, last proposal time allowed
emergency_decel: 4.0          # m/s^2, comfortable emergency stop (= MPC bound)
hard_emergency_decel: 7.0     # m/s^2, only when a collision is otherwise certain
rules:
  collision: true
  traffic_light: true
  speed_limit: true
  drivable_area: true
  lane_boundary: true
  kinematics: true
corrections:
  retime: true
  pull_back: true
  replace: true
  emergency: true
retime_speed_factors: [1.0, 0.8, 0.6, 0.4, 0.2]
proposals:
  horizon: 8.0
  dt: 0.1
  lateral_offsets: [-1.0, -0.5, 0.0, 0.5, 1.0]
  speed_fractions: [0.2, 0.4, 0.6, 0.8, 1.0]   # of the route speed limit (IDM target speeds)
  default_speed_limit: 13.4                     # m/s when the route has no limit
  idm_accel_max: 1.5
  idm_decel: 3.0
  idm_min_gap: 2.0
  idm_headway: 1.5
  idm_delta: 4.0
  corridor_margin: 0.3                          # m added to the ego half-width when looking for lead agents
  offset_blend: 3.0                             # s over which a lateral offset is reached
  weight_progress: 5.0
  weight_ttc: 5.0
  weight_speed_limit: 4.0
  weight_comfort: 2.0
  ttc_threshold: 0.95                            # s, nuPlan's TTC bound
