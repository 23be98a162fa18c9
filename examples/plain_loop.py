"""Drive the MPC-CBF from a loop of your own: your robot model, your obstacle list (``perception: oracle``).

    python examples/plain_loop.py

The robot here is a unicycle whose speeds follow the command with a 20 ms lag, integrated at 1 kHz; the
obstacle is the paper's, moving head-on at 0.1 m/s. Exits 0 when the goal is reached outside the keep-out.
"""

import numpy as np

from drake_mpccbf import Navigator, Obstacle, ObstacleList, load_scenario
from drake_mpccbf.robot.kinematics import pose_error

scenario = load_scenario("paper-dynamic", overrides=["perception=oracle"])
navigator = Navigator(scenario)  # the planner, the MPC-CBF, its safety check and fallback
dt, goal = scenario.controller.dt, scenario.goal.as_array()
pose, speeds = np.zeros(3), np.zeros(2)  # your robot: [x, y, theta] [m, rad], [v, omega] [m/s, rad/s]
start, velocity = np.array([3.0, 3.0]), 0.1 * np.array([-1.0, -1.0]) / np.sqrt(2)  # the obstacle
closest = np.inf
for k in range(int(60 / dt)):
    t = k * dt
    centre = start + t * velocity
    seen = ObstacleList(t, (Obstacle(p_WO=centre, radius=0.15, v_WO=velocity),))  # stamped when seen
    command, diagnostics = navigator.step(t, pose, obstacles=seen)
    for _ in range(100):  # 0.1 s of your robot, 1 ms steps
        speeds += (command - speeds) * (0.001 / 0.02)
        pose += 0.001 * np.array([speeds[0] * np.cos(pose[2]), speeds[0] * np.sin(pose[2]), speeds[1]])
    closest = min(closest, np.linalg.norm(pose[:2] - (centre + dt * velocity)))
    if np.linalg.norm(pose_error(pose, goal)) < scenario.goal_tolerance:
        break
keep_out = 0.15 + scenario.controller.safety_margin
print(f"t = {t:.1f} s, pose {np.round(pose, 3)}, closest approach {closest:.3f} m (keep-out {keep_out:.2f} m)")
raise SystemExit(0 if np.linalg.norm(pose_error(pose, goal)) < scenario.goal_tolerance and closest > keep_out else 1)
