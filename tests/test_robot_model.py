"""The controller's model of the robot's answer (drake_mpccbf.robot.model) and the bound on what it leaves out."""

import dataclasses as dc

import hypothesis
import numpy as np
import pytest
from hypothesis import strategies as st
from references import reference_at

from drake_mpccbf.config import RobotLimits, ScenarioError, load_scenario
from drake_mpccbf.control.policy import make_policy
from drake_mpccbf.controller_values import ControllerMemory
from drake_mpccbf.robot import plant
from drake_mpccbf.robot.kinematics import wrap_angle
from drake_mpccbf.robot.model import CommandResponse, error_model, predict_arrival, rollout_with_response
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.verification.invariance import sample_input_set

BURGER = [  # the bound's own conditions are under test: the scenario may break them (a mismatch study)
    "mismatch_study=true",
    "plant.model=turtlebot3",
    "robot.wheel_speed_max=0.2097",
    "controller.response.lag_s=0.1",
    "controller.response.latency_s=0.055",
]


def test_the_mean_velocity_is_the_first_order_response_integrated():
    lag, duration, start, command = 0.1, 0.07, np.array([0.05, -1.0]), np.array([0.2, 0.5])
    mean, after = CommandResponse(start, lag).step(command, duration)
    t = np.linspace(0.0, duration, 200_001)
    velocity = command + (start - command) * np.exp(-t / lag)[:, None]
    np.testing.assert_allclose(after.velocity, velocity[-1], atol=1e-12)
    np.testing.assert_allclose(mean, np.trapezoid(velocity, t, axis=0) / duration, atol=1e-9)
    no_lag, _ = CommandResponse(start, 0.0).step(command, duration)
    np.testing.assert_array_equal(no_lag, command)  # eq. (1): the command at once


@hypothesis.settings(max_examples=80, deadline=None)
@hypothesis.given(
    seed=st.integers(0, 2**32 - 1),
    phase=st.integers(0, 1),
    steps=st.integers(1, 12),
    latency=st.sampled_from([0.05, 0.055, 0.06]),
    lag=st.sampled_from([0.0, 0.05, 0.1, 0.2]),
    slip=st.sampled_from([[0.0, 0.0], [0.02, 0.0], [-0.03, 0.01]]),
)
def test_the_burger_stays_within_the_derived_bound_of_the_prediction(seed, phase, steps, latency, lag, slip):
    """Any command sequence in the wheel limits, from either firmware phase, for latencies across the window the
    bound allows, with or without wheel slip: at every sample, the plant's true pose when the next command takes
    over, and one dt later, is within ``ErrorModel.bounds`` of the controller's prediction (the pending changes
    carried as the policy carries them), in position and heading."""
    scenario = load_scenario(
        "paper-static",
        overrides=[
            "robot_profile=burger",
            f"plant.wheel_lag_s={lag}",
            f"controller.response.lag_s={lag}",
            f"controller.response.latency_s={latency}",
            "controller.response.bound_error=true",
            f"plant.wheel_slip={slip}",
            "plant.gyro_bias_rad_s=0.005",
        ],
    )
    c, p = scenario.controller, scenario.plant
    model = error_model(p, c.response, scenario.robot, dt=c.dt)
    rng = np.random.default_rng(seed)
    state = plant.turtlebot3_state(p, np.zeros(3), np.zeros(2), np.zeros(2), tick=phase)
    previous, arrival_velocity, pending = np.zeros(2), np.zeros(2), np.zeros(2)
    for command in sample_input_set(rng, steps, scenario):
        z = plant.pose_of(state)
        pose, response = predict_arrival(z, previous, arrival_velocity, lag_s=lag, latency_s=latency, dt=c.dt)
        predicted_next = rollout_with_response(pose, response, command[None], c.dt)[0][1]
        bound = model.bounds(pending, command - previous)
        at_arrival = plant.turtlebot3_pose_at(state, command, p, latency)  # between ticks at 55 ms
        later = plant.turtlebot3_pose_at(state, command, p, latency + c.dt)
        assert np.linalg.norm(at_arrival[:2] - pose[:2]) <= bound.arrival_position + 1e-12
        assert abs(wrap_angle(at_arrival[2] - pose[2])) <= bound.arrival_heading + 1e-12
        assert np.linalg.norm(later[:2] - predicted_next[:2]) <= bound.next_position + 1e-12
        assert abs(wrap_angle(later[2] - predicted_next[2])) <= bound.next_heading + 1e-12
        step_miss = (later[:2] - at_arrival[:2]) - (predicted_next[:2] - pose[:2])
        assert np.linalg.norm(step_miss) <= bound.step_position + 1e-12
        pending = model.pending_next(pending, command - previous)
        previous, arrival_velocity = command, response.velocity
        state = plant.turtlebot3_hold(state, command, p, c.dt)


def test_the_bound_is_refused_where_it_does_not_hold():
    base = load_scenario("paper-static", overrides=BURGER)
    for key, value, message in (
        ("lag_s", 0.2, "must be the plant's wheel lag"),
        ("latency_s", 0.04, "must be within [0.05, 0.06] s"),
    ):
        scenario = dc.replace(
            base,
            controller=dc.replace(
                base.controller, response=dc.replace(base.controller.response, bound_error=True, **{key: value})
            ),
        )
        with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
            error_model(scenario.plant, scenario.controller.response, scenario.robot, dt=scenario.controller.dt)
    boxed = dc.replace(base, robot=RobotLimits())
    with pytest.raises(ScenarioError, match="robot.wheel_speed_max' must be at most the motors' 0.2097 m/s"):
        error_model(boxed.plant, boxed.controller.response, boxed.robot, dt=boxed.controller.dt)
    # A faster motor register, or another wheel separation: some corner of the input set is clamped or refused.
    for overrides, message in (
        (["plant.velocity_limit=337", "robot.wheel_speed_max=0.2666"], "is clamped or refused by this plant"),
        (["robot.wheel_separation=0.1"], "'robot.wheel_separation' must be the Burger's 0.16 m"),
    ):
        other = load_scenario("paper-static", overrides=[*BURGER, *overrides])
        with pytest.raises(ScenarioError, match=message):
            error_model(other.plant, other.controller.response, other.robot, dt=other.controller.dt)
    ideal = load_scenario("paper-static", overrides=["mismatch_study=true", "controller.response.lag_s=0.1"])
    with pytest.raises(ScenarioError, match="the ideal plant answers at once"):
        error_model(ideal.plant, ideal.controller.response, ideal.robot, dt=ideal.controller.dt)
    exact = load_scenario("paper-static", overrides=[])
    assert error_model(exact.plant, exact.controller.response, exact.robot, dt=exact.controller.dt) is None


def test_a_smooth_command_has_a_smaller_bound_than_a_reversal():
    scenario = load_scenario("paper-static", overrides=[*BURGER, "controller.response.bound_error=true"])
    model = error_model(scenario.plant, scenario.controller.response, scenario.robot, dt=scenario.controller.dt)
    hold, reverse = model.bounds(np.zeros(2), np.zeros(2)), model.bounds(np.zeros(2), model.span)
    assert hold.step_position < 0.6 * reverse.step_position and hold.next_heading < 0.2 * reverse.next_heading
    # A change's error is still pending at the next sample, less what the lag has let through by then.
    pending = model.pending_next(np.zeros(2), model.span)
    np.testing.assert_allclose(pending, model.fresh * model.timing * model.span)
    assert np.all(model.pending_next(pending, np.zeros(2)) < pending)


def test_the_policy_predicts_from_the_arrival_and_carries_the_robots_state():
    scenario = load_scenario(
        "paper-static", overrides=[*BURGER, "perception=oracle", "controller.response.bound_error=true"]
    )
    policy = make_policy(scenario)
    c = scenario.controller
    obstacles = true_obstacles(scenario.obstacles, 0.0)
    z = scenario.start.as_array()
    previous = ControllerMemory(command=np.array([0.15, 0.3]), arrival_velocity=np.array([0.1, 0.0]))
    reference, _ = reference_at(scenario, z, obstacles)
    decision, memory = policy.step(0.0, z, reference, obstacles, memory=previous)
    pose, response = predict_arrival(
        z, previous.command, previous.arrival_velocity, lag_s=0.1, latency_s=0.055, dt=c.dt
    )
    np.testing.assert_allclose(decision.predicted_states[0], pose, atol=1e-12)
    np.testing.assert_allclose(memory.arrival_velocity, response.velocity)
    np.testing.assert_array_equal(memory.command, decision.command)
    model = policy.error_model
    np.testing.assert_allclose(
        memory.pending_error, model.pending_next(np.zeros(2), decision.command - previous.command)
    )
    # The plan is the lagged robot's: its poses follow its inputs through the lag from the arrival velocity.
    states = rollout_with_response(pose, response, memory.planned_inputs, c.dt)[0]
    np.testing.assert_allclose(decision.predicted_states, states, atol=1e-6)
