# Shield defaults (DESIGN §4, §5). Unknown keys are rejected by shield.config.load_config.
hazard_distance: 3.0          # m, footprint-to-footprint: < this is a hazard
critical_distance: 1.5        # m, < this is critical; overlap is a collision
drivable_tolerance: 0.3       # m, a corner farther outside the drivable area than this is a violation (nuPlan)
speed_tolerance: 0.0          # m/s allowed above the limit
at_limit_band: 0.1            # m/s below the limit that still counts as "at the limit"
accel_at_limit_tolerance: 0.1 # m/s^2 of acceleration tolerated while at/above the limit
overspeed_slowdown_decel: 2.0 # m/s^2: over the limit now, the speed must come down at least this fast...
overspeed_slowdown_delay: 1.0 # s ...after this reaction time (a speed not yet sheddable is not flagged)
comfort_decel: 3.0            # m/s^2, yellow light: stop if doable within this; re-timed stops use it
stop_line_margin: 1.0         # m, front bumper stops this far before a stop line (the tracker overshoots a little)
# side-by-side parallel traffic: a critical (< critical_distance, no overlap) finding on the ego's left/right
# with a vehicle (driving, or parked: see parallel_min_speed) whose heading stays within the tolerance and whose
# lateral gap never falls below the floor (while within hazard_distance) is reported but advisory (no
# correction). Pedestrians, cyclists, static objects, front/rear findings and closing gaps stay blocking.
parallel_advisory: true
parallel_heading_tolerance: 0.2   # rad, |agent heading - ego heading|
parallel_min_lateral_gap: 0.5     # m, lateral gap floor in the ego's frame
parallel_min_speed: 0.0           # m/s, a slower vehicle stays blocking unless the ego stands too. 0: a parked car
                                  # beside the path with a stable gap >= the floor is advisory too (0.5 stopped the
                                  # ego for good beside a car parked in a pickup bay, 1.2 m off its path)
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
retime_speed_factors: [1.0, 0.6, 0.3]       # x the proposal's own speed; the IDM also stops for lines/agents
proposals:
  horizon: 8.0
  dt: 0.1                                       # s between output poses
  rollout_dt: 0.2                               # s, IDM integration step (sampled to dt with constant accel)
  lateral_offsets: [-1.0, 0.0, 1.0]             # m from the route centerline (PDM-Closed's set)
  speed_fractions: [0.2, 0.4, 0.6, 0.8, 1.0]   # of the route speed limit (IDM target speeds)
  default_speed_limit: 13.4                     # m/s when the route has no limit
  idm_accel_max: 1.5
  idm_min_gap: 2.0                              # m, standstill gap kept to an agent stopped for (IDM s0),
                                                # in the rule proposals and in re-timed corrections alike
  idm_headway: 1.5
  idm_delta: 4.0
  corridor_margin: 0.3                          # m added to the ego half-width when looking for lead agents
  lookahead_vehicle: 2.0                        # s: a vehicle entering the corridor this soon is an obstacle now
  lookahead_vru: 4.0                            # s: the same for pedestrians and bicycles (they cross slowly)
  vru_caution_lateral: 3.0                      # m beyond the corridor: a standing pedestrian/cyclist this close...
  vru_caution_decel: 1.0                        # m/s2 ...caps the approach speed to what stops at this decel...
  vru_caution_speed: 3.0                        # m/s ...but never below this (creep past if it stays put)
  idm_jerk: 1.5                                 # m/s3, rollout jerk limit (lifted only for urgent braking)
  idm_jerk_ramp_in: 1.0                         # s over which that limit grows from 0: plans first continue the current accel
  offset_blend: 2.0                             # s per sqrt(m) of shift over which a new lateral offset is reached...
  offset_blend_min: 8.0                         # ...and at least this many m
  error_blend: 0.2                              # s over which the ego's own error from its target offset is taken out...
  error_blend_min: 1.0                          # ...at least this many m (the tracker closes the rest; a slow blend drifts)
  error_blend_curvature: 0.0                    # 1/m, > 0: ...and long enough that the blend curves less than this.
                                                # Off for the rules planner (it feeds nuPlan's lagging LQR; measured,
                                                # it left the road in a right turn with 0.1-0.22); the pipeline sets
                                                # 0.1 when its MPC is on (an MPC brakes to follow a fast blend)
  center_preference: 0.02                       # score per m of offset: an offset must win by more than this
  curve_lat_accel: 2.5                          # m/s2: target speeds in curves keep v^2 kappa below this...
  curve_yaw_fraction: 0.8                       # ...and the yaw rate below this fraction of yaw_rate_max...
  curve_decel: 1.5                              # m/s2 ...slowing down for the curve ahead at most this hard
  weight_progress: 5.0
  weight_ttc: 5.0
  weight_speed_limit: 4.0
  weight_comfort: 2.0
  ttc_threshold: 0.95                            # s, nuPlan's TTC bound
