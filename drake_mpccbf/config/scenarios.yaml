# The shipped scenarios: each is a delta on the schema's defaults (drake_mpccbf/config/schema.py), the keys that
# differ. Every parameter is explained in the schema and in docs/guide/scenarios.md; `drake-mpccbf show-scenario
# NAME` prints a scenario in full. NAME-walled is NAME with workspace.walled: true, the same run inside a room.

paper-static:
  description: "Paper Sec. 3.3: static obstacle at (1.5, 1.5), radius 0.15 m, on the straight line to the goal."
  controller: {max_obstacles: 3}
  obstacles:
    - {position: [1.5, 1.5], radius: 0.15}
  start: {x: 0.0, y: 0.0, theta: 0.0}
  goal: {x: 3.0, y: 3.0, theta: 0.0}

paper-dynamic:
  description: "Paper Sec. 3.4: obstacle from (3, 3) at 0.1 m/s heading -3pi/4, head-on toward the robot."
  controller: {max_obstacles: 3}
  obstacles:
    - {position: [3.0, 3.0], radius: 0.15, velocity: [-0.07071067811865475, -0.07071067811865475]}
  start: {x: 0.0, y: 0.0, theta: 0.0}
  goal: {x: 3.0, y: 3.0, theta: 0.0}

crowded:
  description: "Crowded: 6 static obstacles and 2 moving ones whose paths cross the robot's path."
  workspace: {x_max: 5.0, y_max: 5.0}
  obstacles:
    - {position: [1.2, 0.9], radius: 0.15}
    - {position: [0.6, 2.2], radius: 0.2}
    - {position: [2.3, 2.0], radius: 0.2}
    - {position: [2.8, 0.7], radius: 0.15}
    - {position: [1.9, 3.4], radius: 0.15}
    - {position: [3.4, 3.0], radius: 0.15}
    - {position: [-0.5, 1.6], radius: 0.15, velocity: [0.1, 0.0]}     # crosses the path left to right
    - {position: [4.2, 4.8], radius: 0.15, velocity: [-0.01, -0.08]}  # comes down the right side, head-on
  start: {x: 0.0, y: 0.0, theta: 0.0}
  goal: {x: 4.0, y: 4.0, theta: 0.0}
  time_limit_s: 90.0
