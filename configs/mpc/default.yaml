# MPC smoother defaults (DESIGN §6). Unknown keys are rejected by MPCConfig.from_yaml.
# OSQP LTV-QP back-end, 0.1 s x 80 steps.
backend: osqp
dt: 0.1
horizon_s: 8.0
a_min: -4.0
a_max: 2.3
jerk_max: 4.0
delta_max: 0.6
delta_rate_max: 0.5
v_min: 0.0
lat_accel_max: 4.5
yaw_rate_max: 0.9
yaw_accel_max: 1.8
retime: true
retime_lat_accel: 3.5
retime_yaw_rate: 0.8
retime_accel: 2.0
retime_decel: 3.0
stop_margin_m: 0.05
w_lon: 1.0
w_lat: 4.0
w_heading: 10.0
w_speed: 0.5
w_accel: 0.05
w_steer: 0.1
w_jerk: 0.5
w_steer_rate: 5.0
w_terminal: 2.0
w_slack_l1: 10.0
w_slack_l2: 10.0
w_stop_l1: 100.0
max_iter: 4000
time_limit_s: 0.05
eps_abs: 0.001
eps_rel: 0.001
polish: false
osqp_rho: 0.1
osqp_rho_interval: 0      # 0: OSQP picks when to adapt rho
osqp_check_every: 5       # termination check interval (iterations)
osqp_scaling: 5           # Ruiz passes, recomputed at each matrix update
sqp_max_passes: 2
sqp_gap_m: 0.3
warm_start: true
call_period_s: 0.1
nlp_max_iter: 200
nlp_tol: 1.0e-06
jit: false
vehicle:
  length: 5.176
  width: 2.297
  wheelbase: 3.089
  rear_axle_to_rear_bumper: 1.127
