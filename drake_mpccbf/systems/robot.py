"""The simulated TurtleBot3 Burger: ``plant.model`` ideal (eq. (1)) or turtlebot3 (drake_mpccbf.robot.plant)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_mpccbf.robot import plant as robot_plant
from drake_mpccbf.robot.clock import PLANT_TICK_S, tick_offsets
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.plant_config import PlantConfig


class DifferentialDriveRobot(LeafSystem):
    """The robot stepped every dt under the command held since the last sample.

    Input ports:
      command: [v, omega], shape (2,) [m/s, rad/s].
    Output ports:
      pose: [x, y, theta], shape (3,) [m, m, rad], theta wrapped to [-pi, pi): where the robot is (ground truth).
      odometry: [x, y, theta], shape (3,): where it says it is (/odom); the pose, but for a turtlebot3 plant
        with wheel slip or a gyro bias (``plant.odometry_of``).
      velocity: [v, omega], shape (2,) [m/s, rad/s]: the body velocity now (/odom's twist). ``turtlebot3``: of
        the wheels' speeds. ``ideal``: the command held at the last sample as the step applies it
        (``plant.ideal_velocity``: saturated to the box |v| <= v_max, |omega| <= omega_max, not cut by a wheel
        limit; NaN as 0); zero before the first sample.

    State: ``ideal``, the pose and that velocity, updated by a periodic discrete update at dt; the update at t_k
    applies the command held at t_k, z_{k+1} = step(z_k, u_k) with u_k saturated to the input box.
    ``turtlebot3``, the plant's state vector (``plant.initial_state``: the pose, the wheels' speeds and goals, the
    odometry, the commands in flight), updated every PLANT_TICK_S by a tick of the firmware, motors and latency,
    and the command latched at the last sample: from t_k on, dt / PLANT_TICK_S ticks send the command held at t_k
    (the outputs move between the samples, as the robot does, for the LiDAR's sweep).
    """

    def __init__(
        self,
        limits: RobotLimits,
        dt: float,
        *,
        initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        plant: PlantConfig | None = None,
    ) -> None:
        """``limits``: the input box (ideal); ``dt`` [s]: the update period; ``plant``: default ideal."""
        super().__init__()
        self._limits = limits
        self._dt = dt
        self._plant = plant or PlantConfig()
        self._command_port = self.DeclareVectorInputPort("command", 2)
        pose = np.asarray(initial_pose, dtype=float)
        if self._plant.model == "ideal":
            self._state_index = self.DeclareDiscreteState(BasicVector(pose))
            self._velocity_index = self.DeclareDiscreteState(2)
            self.DeclareStateOutputPort("pose", self._state_index)
            self.DeclareStateOutputPort("odometry", self._state_index)
            self.DeclareStateOutputPort("velocity", self._velocity_index)
            self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self.UpdatePose)
        else:
            self._state_index = self.DeclareDiscreteState(BasicVector(robot_plant.initial_state(self._plant, pose)))
            self._latched_index = self.DeclareDiscreteState(2)
            state = {self.discrete_state_ticket(self._state_index)}
            self.DeclareVectorOutputPort("pose", 3, self.CalcPose, state)
            self.DeclareVectorOutputPort("odometry", 3, self.CalcOdometry, state)
            self.DeclareVectorOutputPort("velocity", 2, self.CalcVelocity, state)
            # One event per tick of a sample, all with period dt: a tick falls at the very time of the controller's
            # sample (k dt is not always 10 k x 0.01 in floating point), and the LiDAR's ticks use the same times.
            self._ticks_per_sample = round(dt / PLANT_TICK_S)
            for offset in tick_offsets(dt):
                self.DeclarePeriodicDiscreteUpdateEvent(dt, offset, self.UpdatePlant)

    def UpdatePose(self, context: Context, next_state: DiscreteValues) -> None:
        """ideal: one step of eq. (1) under the command held at t_k, and the velocity it moves with until t_k+1."""
        z = context.get_discrete_state(self._state_index).value()
        command = self._command_port.Eval(context)
        next_state.set_value(self._state_index, robot_plant.ideal_step(z, command, self._limits, self._dt))
        next_state.set_value(self._velocity_index, robot_plant.ideal_velocity(command, self._limits))

    def UpdatePlant(self, context: Context, next_state: DiscreteValues) -> None:
        """turtlebot3: one tick of the plant, sending the command latched at the last sample t_k."""
        command = context.get_discrete_state(self._latched_index).value()
        if round(context.get_time() / PLANT_TICK_S) % self._ticks_per_sample == 0:  # this tick is at t_k
            command = self._command_port.Eval(context).copy()
            next_state.set_value(self._latched_index, command)
        state = context.get_discrete_state(self._state_index).value()
        next_state.set_value(self._state_index, robot_plant.turtlebot3_tick(state, command, self._plant))

    def CalcPose(self, context: Context, output: BasicVector) -> None:
        """turtlebot3: the pose out of the plant's state vector."""
        output.SetFromVector(robot_plant.pose_of(context.get_discrete_state(self._state_index).value()))

    def CalcOdometry(self, context: Context, output: BasicVector) -> None:
        """turtlebot3: the odometry out of the plant's state vector."""
        output.SetFromVector(robot_plant.odometry_of(context.get_discrete_state(self._state_index).value()))

    def CalcVelocity(self, context: Context, output: BasicVector) -> None:
        """turtlebot3: the body velocity of the wheels' speeds in the plant's state vector."""
        output.SetFromVector(robot_plant.body_velocity_of(context.get_discrete_state(self._state_index).value()))
