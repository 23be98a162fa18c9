"""Every solver mode (ipopt, snopt, sqp) gives the same closed-loop outcome, and dropping obstacles changes nothing."""

import dataclasses as dc

import numpy as np
import pytest
from references import reference_at

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier, robust_dcbf_margin
from drake_mpccbf.config import ScenarioError, load_scenario, validate_scenario
from drake_mpccbf.control.policy import keep_out_radii, make_mpc_problem, model_error
from drake_mpccbf.control.safety_check import DCBF_TOLERANCE
from drake_mpccbf.mpc.nlp import MpcCbfProblem
from drake_mpccbf.mpc.problem import dcbf_can_bind
from drake_mpccbf.mpc.sqp import MpcCbfSqpProblem, _raise_eigenvalues
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.kinematics import rollout, unicycle_step
from drake_mpccbf.robot.model import CommandResponse, FirstStepMisses, ModelError, rollout_with_response
from drake_mpccbf.simulation import simulate
from drake_mpccbf.verification.solver_sweep import sweep_obstacles, sweep_scenario
from drake_mpccbf.verification.target_matrix import target_failures

MODES = ("ipopt", "snopt", "sqp")


def _with_solver(scenario, solver):
    return dc.replace(scenario, controller=dc.replace(scenario.controller, solver=solver))


def _true_dcbf_residuals(result):
    """DCBF residual of every step of the run against the true obstacles (keep-out r_obs + r_s), (K - 1, M)."""
    s = result.scenario
    centres = result.signals["obstacles_true"][..., :2]
    radii = np.array([o.radius for o in s.obstacles]) + s.controller.safety_margin
    h = keep_out_barrier(result.signals["pose"][:, None, :2], centres, radii[None])
    return dcbf_residual(h[:-1], h[1:], s.controller.gamma)


@pytest.mark.parametrize("accept", ["true", "false"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ["paper-static", "paper-dynamic"])
def test_every_mode_meets_the_paper_targets_with_lidar(name, mode, accept):
    overrides = ["goal_tolerance=0.05", f"controller.solver={mode}", f"controller.accept_feasible_reference={accept}"]
    scenario = load_scenario(name, overrides=overrides)
    summary = simulate(scenario).summary
    assert target_failures(summary, name, scenario.robot.v_max, scenario.robot.omega_max, tight=True) == []
    assert summary.fallback_steps == 0
    assert summary.min_dcbf_margin >= -DCBF_TOLERANCE


@pytest.mark.parametrize("horizon,count", [(8, 1), (20, 5), (8, 20)])
def test_every_mode_gives_the_same_outcome_on_the_sweep(horizon, count):
    outcomes = {}
    for mode in MODES:
        result = simulate(sweep_scenario(horizon, count, solver=mode))
        s = result.summary
        assert s.reached and s.min_h >= 0 and s.fallback_steps == 0, (mode, s)
        assert np.min(_true_dcbf_residuals(result)) >= -DCBF_TOLERANCE, mode
        outcomes[mode] = s
    times = [s.time_to_goal_s for s in outcomes.values()]
    assert max(times) - min(times) <= 0.5, outcomes  # [s]
    for s in outcomes.values():
        assert s.final_error_norm < s.goal_tolerance


@pytest.mark.slow
@pytest.mark.parametrize("horizon", [8, 20, 50])
@pytest.mark.parametrize("count", [1, 5, 20])
def test_every_mode_is_safe_on_the_whole_sweep(horizon, count):
    for mode in MODES:
        result = simulate(sweep_scenario(horizon, count, solver=mode))
        s = result.summary
        assert s.reached and s.min_h >= 0 and s.fallback_steps == 0, (mode, s)
        assert np.min(_true_dcbf_residuals(result)) >= -DCBF_TOLERANCE, mode


def _radii(scenario, obstacles):
    return keep_out_radii(obstacles, scenario.controller, obstacles.stamp)


def _step(scenario, z, obstacles, t=0.0):
    return reference_at(scenario, z, obstacles, t=t)[0]


@pytest.mark.parametrize("qp_solver", ["osqp", "clarabel"])  # a persistent OSQP workspace; Clarabel via Drake
def test_cold_sqp_converges_to_the_ipopt_solution(qp_solver):
    overrides = ["controller.max_obstacles=2", f"controller.sqp.qp_solver={qp_solver}", "controller.barrier=distance"]
    # the same program: V's rows differ by linearisation point
    scenario = load_scenario("paper-dynamic", overrides=overrides)
    z = np.array([0.8, 0.8, np.pi / 4])
    obstacles = ObstacleList(
        1.0,
        (
            Obstacle(np.array([1.3, 1.3]), 0.15, np.array([-0.1, -0.1])),
            Obstacle(np.array([0.9, 1.4]), 0.1, np.zeros(2)),
        ),
    )
    reference = _step(scenario, z, obstacles, t=1.0)
    radii = _radii(scenario, obstacles)
    c, limits, workspace = scenario.controller, scenario.robot, scenario.workspace
    nlp = MpcCbfProblem(c, limits, workspace).solve(z, reference, obstacles, radii)
    sqp = MpcCbfSqpProblem(c, limits, workspace).solve(z, reference, obstacles, radii)
    assert nlp.success and sqp.success
    assert len(sqp.obstacle_slots) == 2  # both constrain this step
    np.testing.assert_allclose(sqp.inputs, nlp.inputs, atol=5e-3)  # IPOPT stops at dual error 1e-3
    np.testing.assert_allclose(sqp.states, nlp.states, atol=1e-3)
    assert sqp.cost == pytest.approx(nlp.cost, rel=1e-3, abs=1e-6)


SQP_ON_THE_KERNEL = (
    "on the proven kernel's interpolant (kinks at its 5 cm cells) the cold sqp mode stops at a plan of twice "
    "IPOPT's cost (0.685 against 0.338) here: known, docs/design/viability.md"
)


@pytest.mark.parametrize(
    "barrier", ["distance", pytest.param("viability", marks=pytest.mark.xfail(strict=True, reason=SQP_ON_THE_KERNEL))]
)
def test_cold_sqp_converges_to_the_ipopt_solution_with_the_burgers_lag_and_error_bound(barrier):
    """The same program with the response lag's velocities S and the first rows' margins: the sqp mode took
    neither before (validate_scenario refused them)."""
    overrides = ["robot_profile=burger", "controller.max_obstacles=2", f"controller.barrier={barrier}"]
    # The reference the program tracks stays the one round the mover where it is: the solvers are compared here.
    scenario = load_scenario("paper-dynamic", overrides=[*overrides, "planner.pass_behind_movers=false"])
    z, velocity = np.array([0.8, 0.8, np.pi / 4]), np.array([0.12, -0.6])  # moving and turning as u_0 arrives
    obstacles = ObstacleList(
        1.0,
        (
            Obstacle(np.array([1.3, 1.3]), 0.15, np.array([-0.1, -0.1])),
            Obstacle(np.array([0.9, 1.4]), 0.1, np.zeros(2)),
        ),
    )
    reference = _step(scenario, z, obstacles, t=1.0)
    radii = _radii(scenario, obstacles)
    error = ModelError(0.004, 0.01, 0.006, 0.02)
    c, limits, workspace = scenario.controller, scenario.robot, scenario.workspace
    nlp = MpcCbfProblem(c, limits, workspace, bound_error=True).solve(
        z, reference, obstacles, radii, velocity=velocity, misses=FirstStepMisses.fixed(error)
    )
    sqp = MpcCbfSqpProblem(c, limits, workspace).solve(
        z, reference, obstacles, radii, velocity=velocity, misses=FirstStepMisses.fixed(error)
    )
    assert nlp.success and sqp.success, (nlp.status, sqp.status)
    tolerance = 5e-3 if barrier == "distance" else 2e-2  # V's rows are linearised about different plans
    np.testing.assert_allclose(sqp.inputs, nlp.inputs, atol=tolerance)
    np.testing.assert_allclose(sqp.states, nlp.states, atol=tolerance / 5)
    # The plan's states follow the lag: they are the response's rollout of its own inputs, not eq. (1)'s.
    lagged = rollout_with_response(z, CommandResponse(velocity, c.response.lag_s), sqp.inputs, c.dt)[0]
    np.testing.assert_allclose(sqp.states, lagged, atol=1e-4)
    assert np.max(np.abs(rollout(z, sqp.inputs, c.dt) - lagged)) > 1e-2


@pytest.mark.parametrize(
    ("solver", "misses"),
    [
        ("sqp", FirstStepMisses.fixed(ModelError(0.01, 0.02, 0.01, 0.03))),
        ("ipopt", FirstStepMisses.fixed(ModelError(0.01, 0.02, 0.01, 0.03))),
        # The Burger's own misses, growing with u_0's change from the command in flight (0.2, 0): the NLP takes
        # the change as a variable and keeps the margin of the change it makes.
        ("ipopt", model_error(load_scenario("paper-static", robot="burger")).first_step(np.zeros(2), [0.2, 0.0])),
    ],
)
def test_the_first_row_keeps_its_model_error_margin(solver, misses):
    """With a model error the first command keeps (19) by the margin ``robust_dcbf_margin`` asks for its own
    change (the lag's rollout from the arrival velocity), in both solver modes."""
    scenario = load_scenario(
        "paper-static", overrides=["robot_profile=burger", f"controller.solver={solver}", "controller.barrier=distance"]
    )
    c = scenario.controller
    obstacle = Obstacle(np.array([0.55, 0.02]), 0.15, np.zeros(2))
    obstacles = ObstacleList(0.0, (obstacle,))
    z, velocity = np.zeros(3), np.array([0.2, 0.0])
    solution = make_mpc_problem(scenario).solve(
        z, _step(scenario, z, obstacles), obstacles, _radii(scenario, obstacles), velocity=velocity, misses=misses
    )
    assert solution.success, solution.status
    error = misses.at(solution.inputs[0] - misses.in_flight)
    r = float(_radii(scenario, obstacles)[0])
    z1 = rollout_with_response(z, CommandResponse(velocity, c.response.lag_s), solution.inputs[:1], c.dt)[0][1]
    distance, later = np.linalg.norm(obstacle.p_WO - z[:2]), np.linalg.norm(obstacle.p_WO - z1[:2])
    margin = robust_dcbf_margin(
        distance,
        np.linalg.norm(z1[:2] - z[:2]),
        later,
        c.gamma,
        arrival_error=error.arrival_position,
        step_error=error.step_position,
    )
    residual = dcbf_residual(
        keep_out_barrier(z[:2], obstacle.p_WO, r), keep_out_barrier(z1[:2], obstacle.p_WO, r), c.gamma
    )
    assert residual >= margin - 1e-6 and margin > 1e-3
    free = make_mpc_problem(scenario).solve(
        z, _step(scenario, z, obstacles), obstacles, _radii(scenario, obstacles), velocity=velocity
    )
    z1_free = rollout_with_response(z, CommandResponse(velocity, c.response.lag_s), free.inputs[:1], c.dt)[0][1]
    assert np.linalg.norm(obstacle.p_WO - z1_free[:2]) < later  # without the margin it goes nearer


def test_sqp_first_input_satisfies_the_exact_dcbf():
    """The linearised first row is conservative: the first input meets eq. (19) exactly, even after one QP."""
    scenario = load_scenario("paper-static", overrides=["controller.solver=sqp", "controller.sqp.cold_iterations=1"])
    problem = make_mpc_problem(scenario)
    assert isinstance(problem, MpcCbfSqpProblem)
    obstacle = Obstacle(np.array([0.5, 0.02]), 0.15, np.zeros(2))
    obstacles = ObstacleList(0.0, (obstacle,))
    z = np.array([0.0, 0.0, 0.0])
    solution = problem.solve(z, _step(scenario, z, obstacles), obstacles, _radii(scenario, obstacles))
    r = 0.15 + scenario.controller.safety_margin
    z1 = unicycle_step(z, solution.inputs[0], scenario.controller.dt)
    h0, h1 = keep_out_barrier(z[:2], obstacle.p_WO, r), keep_out_barrier(z1[:2], obstacle.p_WO, r)
    assert dcbf_residual(h0, h1, scenario.controller.gamma) >= -1e-9
    straight = keep_out_barrier(unicycle_step(z, [0.22, 0.0], 0.1)[:2], obstacle.p_WO, r)
    assert dcbf_residual(h0, straight, scenario.controller.gamma) < -1e-3  # full speed ahead would violate it


def test_raised_eigenvalues_are_at_least_the_floor_and_keep_convex_blocks():
    rng = np.random.default_rng(1)
    blocks = rng.normal(size=(50, 2, 2))
    blocks = blocks + blocks.transpose(0, 2, 1)
    raised = _raise_eigenvalues(blocks, 1e-3)
    assert np.all(np.linalg.eigvalsh(raised) >= 1e-3 - 1e-12)
    convex = np.einsum("kij,klj->kil", blocks, blocks) + np.eye(2)
    np.testing.assert_allclose(_raise_eigenvalues(convex, 1e-3), convex, atol=1e-9)


def test_dcbf_cannot_bind_where_the_check_says_so():
    """Brute force: random reachable plans never make a dropped obstacle's DCBF row active or violated."""
    rng = np.random.default_rng(0)
    dt, v_max, gamma, N = 0.1, 0.22, 0.2, 20
    p0 = np.zeros(2)
    for _ in range(200):
        centre = rng.uniform(-2.0, 2.0, size=2)
        radius, velocity = rng.uniform(0.3, 0.6), rng.uniform(-0.3, 0.3, size=2)
        centres = centre + np.arange(N + 1)[:, None] * dt * velocity  # (N + 1, 2)
        speed = np.linalg.norm(velocity)
        if np.linalg.norm(centre - p0) <= radius:
            continue
        (binds,) = dcbf_can_bind(
            p0, centres[:, None], np.array([radius]), np.array([speed]), dt=dt, v_max=v_max, gamma=gamma
        )
        if binds:
            continue
        for _ in range(20):  # plans at full speed toward the obstacle, and random ones
            headings = rng.uniform(-np.pi, np.pi, size=N)
            steps = dt * v_max * rng.uniform(0.0, 1.0, size=(N, 1)) * np.stack([np.cos(headings), np.sin(headings)], 1)
            p = np.vstack([p0, p0 + np.cumsum(steps, axis=0)])
            h = keep_out_barrier(p, centres, radius)
            assert np.all(dcbf_residual(h[:-1], h[1:], gamma) > 0)
        toward = (centres - p0) / np.linalg.norm(centres - p0, axis=1, keepdims=True)
        p = np.vstack([p0, p0 + np.cumsum(dt * v_max * toward[:-1], axis=0)])
        h = keep_out_barrier(p, centres, radius)
        assert np.all(dcbf_residual(h[:-1], h[1:], gamma) > 0)


def test_a_nearby_obstacle_can_bind():
    centres = np.tile([[0.45, 0.0]], (9, 1))[:, None]
    assert dcbf_can_bind(np.zeros(2), centres, np.array([0.4]), np.array([0.0]), dt=0.1, v_max=0.22, gamma=0.2)[0]


@pytest.mark.parametrize("mode", ["ipopt", "sqp"])
def test_dropping_inactive_obstacles_leaves_the_solution_unchanged(mode):
    base = sweep_scenario(20, 20, solver=mode)
    z = np.array([1.2, 0.3, 0.3])
    obstacles = ObstacleList(
        0.0, tuple(Obstacle(np.asarray(o.position), o.radius, np.zeros(2)) for o in sweep_obstacles(20))
    )
    reference = _step(base, z, obstacles)
    kept = make_mpc_problem(base).solve(z, reference, obstacles, _radii(base, obstacles))
    every = dc.replace(base, controller=dc.replace(base.controller, drop_inactive_obstacles=False))
    full = make_mpc_problem(every).solve(z, reference, obstacles, _radii(every, obstacles))
    assert kept.success and full.success
    assert 1 <= len(kept.obstacle_slots) < 20 == len(full.obstacle_slots)
    # IPOPT stops at its acceptable point (dual error 1e-3), reached along a different path without the rows.
    np.testing.assert_allclose(kept.inputs, full.inputs, atol=2e-3 if mode == "ipopt" else 1e-4)


def test_bad_solver_settings_are_named():
    scenario = load_scenario("paper-static")
    for key, value, message in [
        ("solver", "cplex", "controller.solver"),
        ("sqp", dc.replace(scenario.controller.sqp, qp_solver="gurobi"), "controller.sqp.qp_solver"),
        ("sqp", dc.replace(scenario.controller.sqp, iterations=0), "controller.sqp.iterations"),
        ("sqp", dc.replace(scenario.controller.sqp, cold_iterations=0, iterations=1), "controller.sqp.cold_iterations"),
    ]:
        bad = dc.replace(scenario, controller=dc.replace(scenario.controller, **{key: value}))
        with pytest.raises(ScenarioError, match=message.replace(".", r"\.")):
            validate_scenario(bad)


def test_sqp_keeps_a_safe_first_input_when_a_later_linearisation_fails():
    # A reference driven straight into an obstacle: the first QPs solve, a later one does not. The last solved
    # QP's solution is kept rather than the step discarded (a fallback), and its first input keeps eq. (19).
    from drake_mpccbf.barriers import dcbf_residual
    from drake_mpccbf.mpc.sqp import MpcCbfSqpProblem
    from drake_mpccbf.port_values import ReferenceTrajectory
    from drake_mpccbf.robot.kinematics import unicycle_step

    scenario = load_scenario("paper-static", overrides=["controller.solver=sqp"])
    c, N = scenario.controller, scenario.controller.horizon
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.4, 0.0]), 0.05, np.zeros(2)),))
    states = np.zeros((N + 1, 3))
    states[:, 0] = 0.2 * np.arange(N + 1)
    reference = ReferenceTrajectory(0.1 * np.arange(N + 1), states, np.tile([0.22, 0.0], (N, 1)))
    problem = MpcCbfSqpProblem(c, scenario.robot, scenario.workspace)
    solution = problem.solve(np.zeros(3), reference, obstacles, _radii(scenario, obstacles))
    assert solution.success
    z1 = unicycle_step(np.zeros(3), solution.inputs[0], c.dt)
    radius = 0.05 + c.safety_margin
    h0, h1 = keep_out_barrier(np.zeros(2), [0.4, 0.0], radius), keep_out_barrier(z1[:2], [0.4, 0.0], radius)
    assert dcbf_residual(h0, h1, c.gamma) >= 0.0


@pytest.mark.parametrize("solver", ["ipopt", "sqp"])
def test_a_robot_outside_the_workspace_box_is_brought_back_not_left_infeasible(solver):
    """Campaign mixed #62: fallback commands can take the robot 0.45 m past the box's edge. The box grows to hold
    the robot's position, and the plan heads back; a box that bounded p_1 would leave every solve from there
    infeasible, and the robot standing until time ran out."""
    scenario = _with_solver(load_scenario("paper-static"), solver)
    w = scenario.workspace
    z0 = np.array([1.0, w.y_min - 0.45, np.pi / 2])
    obstacles = ObstacleList(0.0)  # seen at t = 0: no obstacle
    reference, radii = reference_at(scenario, z0, obstacles)
    solution = make_mpc_problem(scenario).solve(z0, reference, obstacles, radii)
    assert solution.success, solution.status
    assert np.all(solution.states[:, 1] >= z0[1] - 1e-6) and solution.states[-1, 1] > z0[1]


def test_the_sqp_mode_drives_the_compensated_burger_as_ipopt_does():
    """The full compensation in the sqp mode (it refused the lag and the bound before): paper-dynamic on the
    turtlebot3 plant is reached within 0.05 by ground truth, clear, every command within the wheel limits, on
    ipopt's path."""
    runs = {
        solver: simulate(
            load_scenario(
                "paper-dynamic",
                overrides=["robot_profile=burger", "goal_tolerance=0.05", f"controller.solver={solver}"],
            )
        )
        for solver in ("ipopt", "sqp")
    }
    for run in runs.values():
        s = run.summary
        assert s.reached and s.min_h > 0 and s.commands_outside_wheel_limits == 0
        assert max(s.final_error.x, s.final_error.y, s.final_error.theta) <= 0.05
    ipopt, sqp = (runs[m].signals["pose"][:, :2] for m in ("ipopt", "sqp"))
    steps = min(len(ipopt), len(sqp))
    assert np.max(np.linalg.norm(ipopt[:steps] - sqp[:steps], axis=1)) < 0.01
