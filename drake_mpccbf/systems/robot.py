"""The simulated TurtleBot3 Burger: discrete unicycle kinematics."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_mpccbf.dynamics import saturate, unicycle_step, wrap_angle
from drake_mpccbf.scenario import RobotLimits


class DifferentialDriveRobot(LeafSystem):
    """Eq. (1) stepped every dt, with the input saturated to the robot's limits.

    Input ports:
      command: [v, omega], shape (2,) [m/s, rad/s].
    Output ports:
      pose: [x, y, theta], shape (3,) [m, m, rad], theta wrapped to [-pi, pi).

    State: the pose, updated by a periodic discrete update at dt. The update
    at t_k applies the command held at t_k, so z_{k+1} = step(z_k, u_k).
    """

    def __init__(self, limits: RobotLimits, dt: float, initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        super().__init__()
        self._limits = limits
        self._dt = dt
        self._command_port = self.DeclareVectorInputPort("command", 2)
        self._state_index = self.DeclareDiscreteState(BasicVector(np.asarray(initial_pose, dtype=float)))
        self.DeclareStateOutputPort("pose", self._state_index)
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self.UpdatePose)

    def UpdatePose(self, context: Context, next_state: DiscreteValues) -> None:
        z = context.get_discrete_state(self._state_index).value()
        u = saturate(self._command_port.Eval(context), self._limits.v_max, self._limits.omega_max)
        z_next = unicycle_step(z, u, self._dt)
        z_next[2] = wrap_angle(z_next[2])
        next_state.set_value(self._state_index, z_next)
