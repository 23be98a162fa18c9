description: 'Paper Sec. 3.4: obstacle from (3, 3) at 0.1 m/s heading -3pi/4, head-on
  toward the robot.'
robot_profile: ideal
mismatch_study: false
robot:
  v_max: 0.22
  omega_max: 2.84
  wheel_speed_max: .inf
  wheel_separation: 0.16
plant:
  model: ideal
  command_latency_s: 0.05
  wheel_lag_s: 0.1
  over_limit: reject
  velocity_limit: 265
  wheel_slip: [0.0, 0.0]
  gyro_bias_rad_s: 0.0
  odometry_heading: imu
  lidar_sweep: true
  scan_latency_s: 0.03
  lidar_driver: ros
  lidar_stamp_delay_s: 0.005
controller:
  dt: 0.1
  horizon: 8
  state_weights: [10.0, 10.0, 1.0]
  input_weights: [1.0, 0.05]
  terminal_weights: [50.0, 50.0, 5.0]
  gamma: 0.2
  safety_margin: 0.3
  uncertainty_sigmas: 3.0
  max_obstacles: 3
  drop_inactive_obstacles: true
  accept_feasible_reference: true
  solver: ipopt
  sqp:
    iterations: 1
    cold_iterations: 20
    tolerance: 1.0e-06
    qp_solver: osqp
    hessian_floor: 1.0e-06
  max_solve_time_s: 0.5
  kind: mpc_cbf
  barrier: viability
  cbf_qp:
    lookahead: 0.1
    weights: [1.0, 0.02]
  response:
    latency_s: 0.0
    lag_s: 0.0
    bound_error: false
planner:
  k_rho: 0.5
  k_alpha: 1.5
  k_beta: 1.0
  guard_margin: 0.15
  guard_distance: 0.6
  guard_growth_s: 2.0
  meeting_lead_max_s: 3.0
  turn_in_place: false
  pass_behind_movers: false
  approach_speed_min: 0.0
workspace:
  x_min: -1.0
  x_max: 4.0
  y_min: -1.0
  y_max: 4.0
  walled: false
  wall_offset: 0.5
obstacles:
- position: [3.0, 3.0]
  radius: 0.15
  velocity: [-0.07071067811865475, -0.07071067811865475]
walls: []
perception: lidar
lidar:
  beams: 360
  range_min: 0.16
  range_max: 8.0
  period: 0.2
  noise_std: 0.01
  vary_beam_count: true
  beam_count_spread: 10
  dropout_probability: 0.0
  fail_after_s: .inf
  seed: 0
  fault_injection: false
estimator:
  cluster_gap: 0.1
  min_points: 4
  max_radius: 0.6
  max_fit_rms: 0.03
  gate: 0.4
  confirm_hits: 3
  max_misses: 4
  acceleration_std: 0.05
  measurement_std: 0.01
  undistort: true
sensor_health:
  min_return_fraction: 0.7
  min_expected_beams: 5
  range_tolerance: 0.1
  max_range_noise: 0.02
  max_age_s: 0.5
  max_pose_extrapolation_s: 0.1
  blind_escape_s: 3.0
start:
  x: 0.0
  y: 0.0
  theta: 0.0
goal:
  x: 3.0
  y: 3.0
  theta: 0.0
goal_tolerance: 0.15
time_limit_s: 60.0
