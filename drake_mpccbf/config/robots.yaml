# The robot profiles: each names a robot and is the delta on the schema's defaults that makes a scenario drive it,
# the plant, the input set the controller plans in, the response it predicts and the LiDAR driver together. A
# scenario chooses one with robot_profile (or --robot); the profile is laid on first, the scenario's own keys on
# top. Why each value is what it is: docs/design/robot.md.

ideal:
  about: "the paper's robot: eq. (1), each command applied at once and exactly within robot's box"
  keys: {}

burger:
  about: "a TurtleBot3 Burger with an LDS-02: its firmware, motors and LiDAR driver, compensated by the controller"
  keys:
    plant:
      model: turtlebot3  # the Burger's node, OpenCR firmware, XL430 motors, odometry and a sweeping LiDAR
      lidar_driver: ld08  # ROBOTIS' LDS-02 driver: ranges listed counter-clockwise, stamped when published
    robot:
      wheel_speed_max: 0.2097  # plan within the wheel-limit polygon: the motors' Velocity Limit, 265 x 0.229 rpm
    controller:
      response:
        lag_s: 0.1  # the plant's wheel lag
        latency_s: 0.055  # the plant's 0.05 s latency plus half the firmware's 10 ms wait for its loop
        bound_error: true  # keep (19) for every pose within the bound of what the model leaves out
    planner:
      turn_in_place: true  # the slower Burger's law curls in for seconds near the goal: turn there instead
      pass_behind_movers: true  # a mover nearly as fast as the Burger pushes it ahead of itself, out of the way
      approach_speed_min: 0.05  # the law's last 10 cm take 3.5 s at k_rho e; at 0.05 m/s the lag overshoots 8 mm
