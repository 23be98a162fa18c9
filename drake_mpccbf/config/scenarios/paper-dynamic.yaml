# Paper Sec. 3.4: obstacle from (3, 3) at 0.1 m/s heading -3pi/4, head-on toward the robot.
# Every parameter is written out; see docs/guide/scenarios.md for the meaning of each key.
description: "Paper Sec. 3.4: obstacle from (3, 3) at 0.1 m/s heading -3pi/4, head-on toward the robot."
robot:                      # TurtleBot3 Burger (paper Table 1)
  v_max: 0.22               # [m/s]
  omega_max: 2.84           # [rad/s]
  wheel_speed_max: .inf     # [m/s] |v| + (L/2)|omega| <= it; the real Burger's wheels: 0.2097 (docs/design/robot.md)
  wheel_separation: 0.16    # L [m]
plant:                      # the robot simulated (docs/design/robot.md)
  model: ideal              # eq. (1), the command applied at once (paper); turtlebot3: the Burger's firmware and motors
  command_latency_s: 0.05   # [s] turtlebot3: command sent -> firmware (an assumption)
  wheel_lag_s: 0.1          # [s] turtlebot3: first-order lag of each wheel (an assumption)
  over_limit: reject        # turtlebot3: a wheel goal over the motor's Velocity Limit is refused (or clamp)
  velocity_limit: 265       # turtlebot3: the XL430-W250's Velocity Limit register [0.229 rpm]
  wheel_slip: [0.0, 0.0]    # turtlebot3: share of each wheel's turn [left, right] not made over the ground (an assumption)
  gyro_bias_rad_s: 0.0      # [rad/s] turtlebot3: the IMU's yaw-rate bias, in the odometry's heading (an assumption)
  odometry_heading: imu     # turtlebot3: the odometry's heading from the IMU (the Burger's use_imu: true) or wheels
  lidar_sweep: true         # turtlebot3: each beam from where the robot is as the LDS-02 turns (false: all at once)
  scan_latency_s: 0.03      # [s] turtlebot3: the sweep's last beam -> the estimator (an assumption)
  lidar_driver: ros         # turtlebot3: /scan's stamps and beam order: ros (the convention) or ld08 (the LDS-02's)
  lidar_stamp_delay_s: 0.005  # [s] turtlebot3, ld08: the last beam -> the driver's stamp (an assumption)
controller:
  dt: 0.1                   # [s] (paper)
  horizon: 8                # N (paper)
  # The paper gives no weights. Q weights position error 10x heading error so the
  # robot tracks the planner's path first; R weighs the deviation from the
  # planner's reference input (omega lightly, so the MPC may steer hard to avoid);
  # P = 5 Q makes the terminal state dominate the stage costs.
  state_weights: [10.0, 10.0, 1.0]        # Q diagonal, on [x, y, theta] error
  input_weights: [1.0, 0.05]              # R diagonal, on [v, omega] - reference input
  terminal_weights: [50.0, 50.0, 5.0]     # P diagonal, on the error at step N
  gamma: 0.2                # DCBF decay: h may shrink by at most 20 % per step
  safety_margin: 0.3        # r_s [m] (paper: "safety radius 0.3"); keep-out = r_obs + r_s
  uncertainty_sigmas: 3.0   # robust margin: keep-out grows by 3 std of an estimate's centre
  max_obstacles: 3          # DCBF rows reserved per step (the nearest obstacles are kept)
  drop_inactive_obstacles: true  # leave out obstacles whose DCBF rows cannot bind within the horizon
  accept_feasible_reference: true  # a reference that already meets every constraint is the optimum (cost 0): no solve
  solver: ipopt             # ipopt (default), snopt, or sqp (docs/results/performance.md)
  sqp:                      # used when solver: sqp
    iterations: 1           # QPs per warm-started step (1: real-time iteration)
    cold_iterations: 20     # the most QPs without a previous plan
    tolerance: 1.0e-6       # a cold start stops when no variable moves more than this
    qp_solver: osqp         # osqp (one persistent workspace) or clarabel (through MathematicalProgram)
    hessian_floor: 1.0e-6   # eigenvalue floor of the convexified Lagrangian Hessian blocks
  max_solve_time_s: 0.5     # [s] IPOPT's max_cpu_time; a slower solve falls back
  kind: mpc_cbf             # mpc_cbf, or cbf_qp: the OSQP CBF-QP baseline (same planner, same checks)
  barrier: viability        # viability: the kernel's V = W - R (docs/design/viability.md); distance: h = |p - c|^2 - R^2
  cbf_qp:
    lookahead: 0.1          # [m] the baseline's barrier point ahead of the robot centre
    weights: [1.0, 0.02]    # W diagonal on [v, omega] - nominal (steering is cheap)
  response:                 # the controller's model of the robot's answer (docs/design/robot.md); zeros: eq. (1), the paper
    latency_s: 0.0          # [s] command sent -> it takes over, <= dt; the Burger: plant.command_latency_s + 0.005
    lag_s: 0.0              # [s] first-order lag of [v, omega]; the Burger: plant.wheel_lag_s
    bound_error: false      # keep the first step's condition for every pose the model may miss (turtlebot3 plant)
planner:
  k_rho: 0.5                # [1/s]
  k_alpha: 1.5              # [1/s]
  k_beta: 1.0
  guard_margin: 0.15        # [m] beyond the keep-out circle
  guard_distance: 0.6       # [m]
  guard_growth_s: 2.0       # [s] a moving obstacle's guard circle grows by the distance it covers in this time
  meeting_lead_max_s: 3.0   # [s] a moving obstacle is avoided where the robot would meet it, at most this far ahead
workspace: {x_min: -1.0, x_max: 4.0, y_min: -1.0, y_max: 4.0, walled: false, wall_offset: 0.5}   # [m] walled: closed walls wall_offset outside the box
obstacles:
  - position: [3.0, 3.0]
    radius: 0.15
    velocity: [-0.07071067811865475, -0.07071067811865475]  # 0.1 m/s at heading -3pi/4
walls: []                   # polylines the LiDAR sees: [{points: [[x, y], ...], closed: false}]
perception: lidar           # lidar: LiDAR -> estimator -> controller; oracle: true obstacles
lidar:                      # LDS-02-like
  beams: 360
  range_min: 0.16           # [m]; closer surfaces read NaN
  range_max: 8.0            # [m]
  period: 0.2               # [s]
  noise_std: 0.01           # [m]
  vary_beam_count: true
  beam_count_spread: 10     # beams per sweep in [350, 360]
  dropout_probability: 0.0  # chance a beam that hits reads NaN anyway (fault injection)
  fail_after_s: .inf        # [s] no sweep after this time (a dead sensor); .inf: never
  seed: 0
  fault_injection: false    # true: a sensor noisier or lossier than the estimator is set for, on purpose
estimator:
  cluster_gap: 0.1          # [m]
  min_points: 4
  max_radius: 0.6           # [m]
  max_fit_rms: 0.03         # [m]
  gate: 0.4                 # [m]
  confirm_hits: 3
  max_misses: 4
  acceleration_std: 0.05    # [m/s^2]
  measurement_std: 0.01     # [m]
  undistort: true           # each beam placed with the pose when it was taken (a turning sensor on a moving robot)
sensor_health:              # what a healthy LiDAR must show (docs/design/sensor-health.md)
  min_return_fraction: 0.7  # of the beams that should return (walls, confirmed tracks)
  min_expected_beams: 5     # fewer: the scan cannot be judged (an open world with nothing tracked)
  range_tolerance: 0.1      # [m] a return beyond the surface it should hit, by more than this, is missing
  max_range_noise: 0.02     # [m] robust std of wall returns about their expected range
  max_age_s: 0.5            # [s] older obstacle estimates leave the controller blind: it stands still
  max_pose_extrapolation_s: 0.1  # [s] a scan newer than the pose history is placed this far ahead at most
  blind_escape_s: 3.0       # [s] blind, it moves only when its last view has an obstacle reaching it this soon; 0: never
start: {x: 0.0, y: 0.0, theta: 0.0}
goal: {x: 3.0, y: 3.0, theta: 0.0}
goal_tolerance: 0.15        # ||z - z_f|| (paper, Algorithm 1)
time_limit_s: 60.0          # [s]
