"""The first-rows certificate (mpc/first_step.py): a solve it skips is one IPOPT could not have passed."""

import numpy as np
import pytest
from references import reference_at

from drake_mpccbf.config import load_scenario
from drake_mpccbf.control.policy import make_mpc_problem, model_error
from drake_mpccbf.mpc.first_step import FirstRowsCertificate
from drake_mpccbf.port_values import Obstacle, ObstacleList


def _scenario(robot: str):
    return load_scenario("paper-static", robot=robot, overrides=["controller.accept_feasible_reference=false"])


def _solve(problem, scenario, z, obstacles, in_flight):
    """One step from pose z (3,) with ``in_flight`` (2,) the command in flight (the Burger: also the velocity)."""
    reference, radii = reference_at(scenario, z, obstacles)
    error = model_error(scenario)
    misses = None if error is None else error.first_step(in_flight, in_flight)
    velocity = in_flight if scenario.controller.response.lag_s > 0 else None
    return problem.solve(z, reference, obstacles, radii, velocity=velocity, misses=misses)


class Verdicts:
    """The certificate's verdicts, in call order; ``off()`` makes it prove nothing from then on (IPOPT alone)."""

    def __init__(self, monkeypatch):
        self.calls: list[bool] = []
        self._monkeypatch = monkeypatch
        proven = FirstRowsCertificate.excludes_every_command

        def spy(certificate, *args):
            self.calls.append(proven(certificate, *args))
            return self.calls[-1]

        monkeypatch.setattr(FirstRowsCertificate, "excludes_every_command", spy)

    def off(self) -> None:
        self._monkeypatch.setattr(FirstRowsCertificate, "excludes_every_command", lambda *args: False)


@pytest.fixture
def verdicts(monkeypatch):
    return Verdicts(monkeypatch)


@pytest.mark.parametrize("robot", ["ideal", "burger"])
def test_a_robot_charging_a_mover_is_proven_infeasible_without_a_solve(robot, verdicts):
    """0.3 m from a mover that closes at 0.3 m/s, inside its keep-out: V must rise by a fifth of its deficit in
    one step, which no command does. Both linearisations (the plan's and standing still) are proven, no IPOPT
    solve runs, and IPOPT alone agrees: infeasible."""
    scenario = _scenario(robot)
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.3, 0.0]), 0.15, np.array([-0.3, 0.0])),))
    z, in_flight = np.zeros(3), np.array([0.1, 0.0])
    solution = _solve(make_mpc_problem(scenario), scenario, z, obstacles, in_flight)
    assert verdicts.calls == [True, True]
    assert solution.status == "kInfeasibleConstraints" and not solution.success
    assert solution.solve_time_s < 0.05  # no IPOPT solve: 0.04-0.26 s each (a bound on the skip, not a benchmark)
    verdicts.off()
    alone = _solve(make_mpc_problem(scenario), scenario, z, obstacles, in_flight)
    assert alone.status == "kInfeasibleConstraints"


@pytest.mark.parametrize("robot", ["ideal", "burger"])
def test_a_proven_step_ends_as_ipopt_alone_ends_it(robot, verdicts):
    """Poses round a static and a moving obstacle, from well clear to inside the keep-out: wherever the
    certificate proves a linearisation's first rows exclude every command, the step ends as with IPOPT alone (the
    same success, the same command). Some steps are proven (the test could fail)."""
    scenario = _scenario(robot)
    problem = make_mpc_problem(scenario)
    rng = np.random.default_rng(3)
    proven = []
    for _ in range(24):
        bearing, distance = rng.uniform(-np.pi, np.pi), rng.uniform(0.15, 0.7)
        centre = distance * np.array([np.cos(bearing), np.sin(bearing)])
        mover = Obstacle(centre, 0.15, -rng.uniform(0.0, 0.4) * centre / distance)  # toward the robot
        obstacles = ObstacleList(0.0, (mover, Obstacle(np.array([-0.6, 0.5]), 0.2, np.zeros(2))))
        z = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        in_flight = np.array([rng.uniform(0.0, 0.2), rng.uniform(-1.0, 1.0)])
        before = len(verdicts.calls)
        solution = _solve(problem, scenario, z, obstacles, in_flight)
        if any(verdicts.calls[before:]):
            proven.append((z, obstacles, in_flight, solution))
    assert len(proven) >= 3
    verdicts.off()
    alone_problem = make_mpc_problem(scenario)
    for z, obstacles, in_flight, solution in proven:
        alone = _solve(alone_problem, scenario, z, obstacles, in_flight)
        assert alone.success == solution.success, (z, alone.status)
        if solution.success:
            np.testing.assert_allclose(solution.inputs[0], alone.inputs[0], atol=1e-6)


def test_a_clear_step_is_not_proven_anything(verdicts):
    scenario = _scenario("burger")
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.2, 0.6]), 0.15, np.zeros(2)),))
    solution = _solve(make_mpc_problem(scenario), scenario, np.zeros(3), obstacles, np.zeros(2))
    assert solution.success and verdicts.calls == [False]
