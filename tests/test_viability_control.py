"""controller.barrier: viability, where it enters: the MPC's rows (every solver mode), the safety check, the
fallback, the CBVF-QP; and the verification and campaigns that measure it."""

import dataclasses as dc

import numpy as np
import pytest
from references import reference_at

from drake_mpccbf.barriers import dcbf_residual
from drake_mpccbf.config import ScenarioError, load_scenario, parse_scenario
from drake_mpccbf.control.cbf_qp import linearised_dcbf_rows
from drake_mpccbf.control.policy import keep_out_radii, make_mpc_problem
from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.simulation import simulate
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.verification.campaign import CONTROLLERS, campaign_scenario, campaign_specs, with_controller
from drake_mpccbf.verification.escape import joint_escape_exists
from drake_mpccbf.verification.invariance import verify_configuration
from drake_mpccbf.viability.kernel import decay_from, load_tables, spec_for, viability_values

OVERLAPPING = """
description: two static obstacles whose keep-out circles overlap by 5 mm across the straight path
start: {x: 0.0, y: 0.0, theta: 0.0}
goal: {x: 2.5, y: 0.0, theta: 0.0}
obstacles:
  - {position: [1.2, 0.4475], radius: 0.15, velocity: [0.0, 0.0]}
  - {position: [1.2, -0.4475], radius: 0.15, velocity: [0.0, 0.0]}
perception: oracle
"""


def _with_barrier(scenario, barrier, **controller):
    return dc.replace(scenario, controller=dc.replace(scenario.controller, barrier=barrier, **controller))


def test_fast_crossing_the_distance_barrier_enters_and_the_viability_barrier_avoids():
    """fast #24 (oracle, a 0.3 m/s crosser): by ground truth from the logged poses, the distance barrier sees
    the danger too late and enters the keep-out circle; the viability barrier stays out."""
    scenario = campaign_scenario("fast", 24, "oracle")
    distance = simulate(_with_barrier(scenario, "distance"))
    viability = simulate(_with_barrier(scenario, "viability"))
    assert np.min(distance.signals["h_true"]) < -0.05
    assert np.min(viability.signals["h_true"]) >= 0.0 and viability.summary.reached


def test_two_overlapping_keep_out_circles_are_passed_with_the_viability_barrier():
    result = simulate(_with_barrier(parse_scenario(OVERLAPPING), "viability"))
    assert result.summary.reached and result.summary.min_h >= 0 and not result.summary.collided


@pytest.mark.parametrize("solver", ["ipopt", "sqp"])
def test_every_solver_mode_keeps_the_viability_condition_on_its_first_step(solver):
    scenario = _with_barrier(
        load_scenario("paper-static", overrides=[f"controller.solver={solver}"]),
        "viability",
        accept_feasible_reference=False,
    )
    c = scenario.controller
    z = np.array([0.6, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.0, -0.6]), 0.15, np.array([0.0, 0.3])),))  # crossing
    reference, radii = reference_at(scenario, z, obstacles)
    solution = make_mpc_problem(scenario).solve(z, reference, obstacles, radii)
    assert solution.success, solution.status
    tables = load_tables(spec_for(scenario.robot, c.dt))
    centres = obstacles.predicted_centres(np.array([0.0, c.dt]))
    z1 = unicycle_step(z, solution.inputs[0], c.dt)
    V0 = viability_values(tables, z[None], centres[0], obstacles.velocities(), radii).V[0, 0]
    V1 = viability_values(tables, z1[None], centres[1], obstacles.velocities(), radii).V[0, 0]
    assert dcbf_residual(V0, V1, c.gamma) >= -2e-3  # linearised about the guess: exact up to its curvature


def test_cbvf_qp_rows_steer_through_dV_dtheta():
    tables = load_tables(spec_for(load_scenario("paper-static").robot, 0.1))
    z = np.array([0.0, 0.0, 0.0])
    # An obstacle coming at 0.4 m/s toward the robot's side: where V depends on the heading.
    beside = Obstacle(np.array([0.0, -0.75]), 0.15, np.array([0.0, 0.4]))
    context = SafetyContext(
        obstacles=ObstacleList(0.0, (beside,)),
        radii=np.array([0.45]),
        t=0.0,
        dt=0.1,
        gamma=0.2,
        limits=load_scenario("paper-static").robot,
        kernel=tables,
    )
    A, _ = linearised_dcbf_rows(context, z)
    assert A.shape == (1, 2) and abs(A[0, 1]) > 1e-5  # omega enters without a look-ahead point


def test_an_unknown_barrier_is_refused_with_its_key():
    with pytest.raises(ScenarioError, match="controller.barrier"):
        load_scenario("paper-static", overrides=["controller.barrier=sdf"])


def test_escape_search_finds_a_free_way_and_none_inside_a_closing_pincer():
    def truth(*obstacles: Obstacle) -> SafetyContext:
        return SafetyContext(
            obstacles=ObstacleList(0.0, obstacles),
            radii=np.array([0.45, 0.45]),
            t=0.0,
            dt=0.1,
            gamma=0.2,
            limits=load_scenario("paper-static").robot,
        )

    far = truth(Obstacle(np.array([3.0, 3.0]), 0.15, np.zeros(2)), Obstacle(np.array([-3.0, -3.0]), 0.15, np.zeros(2)))
    assert joint_escape_exists(far, np.zeros(3))
    # Two obstacles closing on the robot from both sides at 0.4 m/s, faster than it: they meet on it at 1.25 s.
    pincer = truth(
        Obstacle(np.array([0.5, 0.0]), 0.15, np.array([-0.4, 0.0])),
        Obstacle(np.array([-0.5, 0.0]), 0.15, np.array([0.4, 0.0])),
    )
    assert not joint_escape_exists(pincer, np.zeros(3))


def test_mixed_family_has_touching_keep_outs_and_the_horizon_variant_only_where_asked():
    for index in range(10):
        scenario = campaign_scenario("mixed", index, "oracle")
        first, second = scenario.obstacles[:2]
        reach = first.radius + second.radius + 2 * scenario.controller.safety_margin
        assert np.linalg.norm(np.subtract(first.position, second.position)) <= reach  # keep-outs touch or overlap
        assert sum(bool(np.any(o.velocity)) for o in scenario.obstacles) == 2
    specs = campaign_specs(1, families=("static", "mixed"), perceptions=("oracle",))
    assert {s.controller for s in specs if s.family == "mixed"} == set(CONTROLLERS)
    assert "mpc_cbf_viability_n20" not in {s.controller for s in specs if s.family == "static"}


def test_verify_tells_unavoidable_violations_from_the_controllers():
    report = verify_configuration(
        "paper-dynamic", [], samples=300, rollouts=2, rollout_s=2.0, seed=0, workers=1, progress=False
    )
    kernel = report.kernel
    assert kernel.samples.inside + kernel.samples.outside + kernel.samples.undecided == 300
    assert kernel.unexplained_violations == 0 and kernel.violations.feasible.inside == 0
    # (19) on h is not implied by the kernel: where it is infeasible inside, the robot still stays out
    assert kernel.violations_inside_kernel == kernel.violations.infeasible.inside
    assert all(r.h_next >= 0.0 for r in report.worst if r.kernel == "inside")
    assert kernel.inside_then_outside == 0  # the command sent never takes a state inside the kernel out of it
    assert kernel.inside_then_not_inside <= kernel.samples.inside
    by_cause = kernel.violations
    total = sum(dc.astuple(by_cause.infeasible)) + sum(dc.astuple(by_cause.feasible))
    assert total == report.violations
    assert kernel.rollouts_oracle.rollouts == 2 and kernel.rollouts_lidar.rollouts == 2


def test_viability_without_tables_for_the_robot_is_refused_before_any_work(capsys, tmp_path):
    from drake_mpccbf.cli import main

    argv = ["simulate", "--scenario", "paper-static", "--out", str(tmp_path / "run")]
    code = main(argv + ["--set", "controller.barrier=viability", "--set", "controller.dt=0.05"])
    assert code == 2
    error = capsys.readouterr().err
    assert "controller.barrier: viability" in error and "drake-mpccbf kernels" in error
    assert not (tmp_path / "run" / "summary.json").exists()


def test_a_scenario_from_scratch_gets_the_viability_barrier_and_without_tables_is_refused(capsys, tmp_path):
    """A file that names no barrier gets the default, the viability kernel's; for a robot whose limits have no
    tables, simulate refuses before any work and names `drake-mpccbf kernels`, and so does the library."""
    from drake_mpccbf.cli import main
    from drake_mpccbf.control.policy import make_policy
    from drake_mpccbf.viability.kernel import KernelTablesMissing

    mine = tmp_path / "mine.yaml"
    mine.write_text("start: {x: 0, y: 0, theta: 0}\ngoal: {x: 2, y: 0, theta: 0}\nrobot: {v_max: 0.3}\n")
    scenario = parse_scenario(mine.read_text())
    assert scenario.controller.barrier == "viability"
    assert main(["simulate", "--scenario", str(mine), "--out", str(tmp_path / "run")]) == 2
    error = capsys.readouterr().err
    assert "controller.barrier: viability" in error and "drake-mpccbf kernels" in error, error
    assert not (tmp_path / "run" / "summary.json").exists()
    with pytest.raises(KernelTablesMissing, match="drake-mpccbf kernels"):
        make_policy(scenario)


def test_kernels_builds_the_tables_a_viability_scenario_lacks_instead_of_asking_for_them(tmp_path):
    """`kernels` builds the tables a scenario lacks: `kernels --scenario paper-static --set
    robot.wheel_speed_max=...` (the shipped scenarios use the viability barrier) must not refuse with "no viability
    kernel tables ... build them with `drake-mpccbf kernels`"; a run of that scenario still needs them."""
    from drake_mpccbf.cli import check_arguments

    argv = ["--scenario", "paper-static", "--set", "robot.wheel_speed_max=0.3", "--out", str(tmp_path / "k")]
    assert check_arguments(["kernels", *argv]) == 0
    assert check_arguments(["simulate", *argv]) == 2  # running still needs them


def test_with_the_viability_barrier_no_nearby_obstacle_is_dropped():
    """dcbf_can_bind bounds the distance rows only: an obstacle closing in at 0.5 m/s from 1.7 m, whose V
    condition already fails for standing still, must stay in the program."""
    from drake_mpccbf.mpc.problem import mpc_step_data

    scenario = load_scenario("paper-static")
    obstacles = ObstacleList(0.0, (Obstacle(np.array([-1.7, 0.0]), 0.2, np.array([0.5, 0.0])),))
    c = scenario.controller
    reference, radii = reference_at(scenario, np.zeros(3), obstacles)
    for barrier, kept in (("distance", 0), ("viability", 1)):
        config = dc.replace(c, barrier=barrier)
        data = mpc_step_data(np.zeros(3), reference, obstacles, radii, config=config, limits=scenario.robot)
        assert len(data.slots) == kept, barrier


@pytest.mark.parametrize("solver", ["ipopt", "sqp"])
def test_with_the_viability_barrier_a_kept_obstacle_whose_distance_rows_cannot_bind_has_only_its_v_rows(solver):
    """The obstacle stays for V's rows, its distance rows (which dcbf_can_bind proves inactive) leave the
    program: fewer rows, the same optimum. Keeping them would cost about 18 % of the viability program's solve time."""
    from drake_mpccbf.mpc.problem import mpc_step_data

    scenario = _with_barrier(
        load_scenario("paper-static", overrides=[f"controller.solver={solver}"]),
        "viability",
        accept_feasible_reference=False,
    )
    c = scenario.controller
    z = np.array([0.3, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.6, 0.1]), 0.2, np.array([-0.3, 0.0])),))  # 1.3 m ahead
    reference, radii = reference_at(scenario, z, obstacles)
    data = mpc_step_data(z, reference, obstacles, radii, config=c, limits=scenario.robot)
    assert data.slots.tolist() == [0] and data.distance_rows.tolist() == [False]
    dropping = make_mpc_problem(scenario)
    every = make_mpc_problem(_with_barrier(scenario, "viability", drop_inactive_obstacles=False))
    kept, full = (problem.solve(z, reference, obstacles, radii) for problem in (dropping, every))
    assert kept.success and full.success
    if solver == "ipopt":
        rows = [len(problem._prog.GetAllConstraints()) for problem in (dropping, every)]
        assert rows[1] - rows[0] == c.horizon  # the one obstacle's N distance rows
    else:  # the fixed-pattern QP keeps the rows, off (-inf) where dropped
        assert np.all(np.isneginf(dropping._lower[dropping._dcbf_rows[0]]))
        assert np.all(np.isfinite(every._lower[every._dcbf_rows[0]]))
    np.testing.assert_allclose(kept.inputs, full.inputs, atol=2e-3 if solver == "ipopt" else 1e-4)


def _paper_dynamic_truth(*, also_distance: bool = False) -> SafetyContext:
    """The true step at t = 0 of paper-dynamic, judged on the viability kernel."""
    scenario = load_scenario("paper-dynamic")
    obstacles = true_obstacles(scenario.obstacles, 0.0)
    return SafetyContext(
        obstacles=obstacles,
        radii=keep_out_radii(obstacles, scenario.controller, obstacles.stamp),
        t=0.0,
        dt=0.1,
        gamma=scenario.controller.gamma,
        limits=scenario.robot,
        kernel=load_tables(spec_for(scenario.robot, 0.1)),
        also_distance=also_distance,
    )


def test_viability_one_step_feasibility_is_decided_on_a_dense_command_grid():
    """A pose inside the kernel where no command keeps (19) on V and h together (verify found it in
    paper-dynamic: h's condition cannot be kept there), and one well clear of the obstacle where every command
    does."""
    from drake_mpccbf.verification.invariance import viability_step_feasible

    truth = _paper_dynamic_truth()

    def feasible(z):
        return viability_step_feasible(truth, np.array(z))

    assert not feasible([2.6246118382085646, 2.706943507024842, -0.9571946764186721])
    assert feasible([0.3, 0.3, 0.0])


def test_with_the_viability_barrier_the_mpc_cbf_keeps_the_distance_condition_too():
    """The check holds the MPC-CBF's commands to (19) on h as well as on V (``also_distance``): at this
    paper-dynamic pose some commands meet V's condition but not h's, and the fallback sends one meeting both."""
    from drake_mpccbf.control.safety_check import input_grid

    truth = _paper_dynamic_truth(also_distance=True)
    scenario = load_scenario("paper-dynamic")
    z = np.array([2.789820586331358, 2.560089561390481, -0.33538302021526345])
    check = truth.check(z, input_grid(scenario.robot))
    assert np.any(check.passes_barrier & ~check.passes)  # V's condition alone would let these through
    assert np.any(check.passes)
    choice = truth.fallback(z, shifted_plan=None, reference_input=np.zeros(2))
    assert truth.check(z, choice.command[None]).passes[0]


def test_the_nlp_relinearises_about_standing_still_where_the_plans_rows_exclude_every_plan():
    """Campaign mixed #105: pinched 2 mm and 11 mm from two obstacles' kernel edges, V's rows linearised about
    the reference (into the closed gap) leave IPOPT no feasible plan, though holding the pose keeps every exact
    condition; kept so, the robot would be in fallback for 336 of 400 steps."""
    scenario = _with_barrier(campaign_scenario("mixed", 105, "oracle"), "viability")
    z = np.array([0.46234938, -0.26864828, 0.39792252])
    obstacles = true_obstacles(scenario.obstacles, 39.9)
    reference, radii = reference_at(scenario, z, obstacles, t=39.9)
    solution = make_mpc_problem(scenario).solve(z, reference, obstacles, radii)
    assert solution.success, solution.status


def test_the_check_lets_the_proven_v_step_down_as_far_as_the_smooth_v_decays():
    # mixed #96 (oracle), t = 12.3 s: the MPC-CBF's command keeps (19) on the smooth V it plans with against the
    # mover, but the proven V falls a cell's step (0.124 -> 0.089 m), more than gamma = 0.2 lets it. Judged from
    # the smooth V now (0.111 m) it passes, and the robot stays inside the kernel; three runs of the family timed
    # out on such refusals.
    scenario = with_controller(campaign_scenario("mixed", 96, "oracle"), "mpc_cbf_viability")
    t, z, u = 12.3, np.array([1.5626368679441094, 1.6578865352214165, 0.9126943514096464]), np.array([[0.22, 0.47251]])
    obstacles = true_obstacles(scenario.obstacles, t)
    radii = keep_out_radii(obstacles, scenario.controller, t)
    tables = load_tables(spec_for(scenario.robot, scenario.controller.dt))
    safety = SafetyContext(
        obstacles=obstacles, radii=radii, t=t, dt=0.1, gamma=0.2, limits=scenario.robot, kernel=tables
    )
    check = safety.check(z, u)
    V_now, V_next = check.barrier[0, 0, 4], check.barrier[1, 0, 4]
    assert V_next - 0.8 * V_now < -0.005  # (19) from the proven V now fails
    assert check.passes[0] and V_next > 0.0


def test_decay_from_never_lets_a_state_inside_the_kernel_leave_it():
    proven = np.array([0.12, 0.05, 0.05, -0.02, 0.0])
    smooth = np.array([0.10, 0.08, -0.03, 0.04, -0.01])
    np.testing.assert_allclose(decay_from(proven, smooth), [0.10, 0.05, 0.0, -0.02, 0.0])
    # so (19) from it asks V_next >= 0 wherever the proven V now is >= 0
    assert np.all(dcbf_residual(decay_from(proven, smooth), np.zeros(5), 0.2)[proven >= 0] <= 0.0)
