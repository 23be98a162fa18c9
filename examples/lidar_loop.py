"""Feed LiDAR scans to the controller stack from a loop of your own (``perception: lidar``).

    python examples/lidar_loop.py

Your LiDAR driver hands over a sweep every 0.2 s (here the package's LDS-02 model stands in for it, in the
paper's static scenario inside a room); at the control samples in between there is no new sweep: ``NO_SCAN``.
The estimator tracks the obstacles and judges each sweep's health, as in ``drake-mpccbf simulate``.
"""

import numpy as np

from drake_mpccbf import NO_SCAN, Navigator, load_scenario
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.robot.kinematics import pose_error, unicycle_step
from drake_mpccbf.truth import true_obstacles

scenario = load_scenario("paper-static-walled")
navigator = Navigator(scenario)
dt, goal, walls = scenario.controller.dt, scenario.goal.as_array(), wall_segments(scenario.all_walls())
pose, scan = scenario.start.as_array(), NO_SCAN
for k in range(int(60 / dt)):
    t = k * dt
    command, diagnostics = navigator.step(t, pose, scan=scan)
    # Your driver: a sweep taken now (5 Hz, stamped t) is handed over at the next sample, as simulate does.
    scan = (
        NO_SCAN
        if k % 2
        else simulate_scan(pose, true_obstacles(scenario.obstacles, t), walls, config=scenario.lidar, stamp=t)
    )
    pose = unicycle_step(pose, command, dt)
    if np.linalg.norm(pose_error(pose, goal)) < scenario.goal_tolerance:
        break
tracks = navigator.obstacles_seen
print(f"t = {t:.1f} s, pose {np.round(pose, 3)}, mode {diagnostics.mode}, {len(tracks)} obstacle(s) tracked")
raise SystemExit(0 if np.linalg.norm(pose_error(pose, goal)) < scenario.goal_tolerance else 1)
