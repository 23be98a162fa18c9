import dataclasses as dc

import numpy as np
import pytest

from drake_mpccbf.config.loading import load_scenario
from drake_mpccbf.config.schema import ObstacleConfig, Pose
from drake_mpccbf.verification.campaign import aggregate
from drake_mpccbf.verification.campaign_results import CampaignRow, RunSpec
from drake_mpccbf.verification.way_through import COARSE, FINE, search_way_through, way_through


def _corridor(obstacles, *, time_limit_s=20.0, y=1.0, robot="ideal"):
    """From (0, 0, 0) to (2, 0, 0) in the box x in [-0.5, 2.5], y in [-y, y] [m]."""
    base = load_scenario("paper-static", robot=robot)
    return dc.replace(
        base,
        obstacles=obstacles,
        start=Pose(0.0, 0.0, 0.0),
        goal=Pose(2.0, 0.0, 0.0),
        workspace=dc.replace(base.workspace, x_min=-0.5, x_max=2.5, y_min=-y, y_max=y),
        time_limit_s=time_limit_s,
    )


@pytest.mark.fast
def test_a_way_past_a_static_obstacle_is_found_and_takes_at_least_the_straight_line_to_the_tolerance():
    scenario = _corridor([ObstacleConfig([1.0, 0.45], 0.1)])  # keep-out 0.4 m: the straight line passes 5 cm off it
    found = way_through(scenario)
    assert found.found and found.ended == "reached" and found.settings == COARSE
    assert (2.0 - scenario.goal_tolerance) / scenario.robot.v_max <= found.arrival_s <= scenario.time_limit_s


def test_a_wall_across_the_workspace_leaves_no_way_even_to_the_fine_search():
    wall = [ObstacleConfig([1.0, y], 0.1) for y in (-0.75, -0.25, 0.25, 0.75)]  # keep-outs overlap, y in ±1.15 m
    found = way_through(_corridor(wall, time_limit_s=12.0))
    assert not found.found and found.ended == "out of time" and found.settings == FINE
    assert found.arrival_s is None and found.peak_states > 100  # it searched the whole side it was shut in


def test_no_way_when_the_time_limit_is_shorter_than_the_trip():
    trip = (2.0 - 0.15) / 0.22  # [s] to the goal's tolerance at top speed
    assert not way_through(_corridor([], time_limit_s=trip - 0.2)).found
    assert way_through(_corridor([], time_limit_s=trip + 0.2)).found


@pytest.mark.fast
def test_a_robot_in_a_corridor_with_a_faster_obstacle_coming_at_it_is_boxed_in():
    oncoming = [ObstacleConfig([2.4, 0.0], 0.1, [-0.5, 0.0])]  # fills the corridor, twice the robot's speed
    found = search_way_through(_corridor(oncoming, y=0.3), settings=COARSE)
    assert not found.found and found.ended == "boxed in"


def test_following_a_slower_obstacle_down_a_corridor_it_fills_is_a_way_through():
    # 0.1 m/s ahead of the robot, its keep-out (0.4 m) as wide as the corridor: the robot follows it, and is within
    # the goal's tolerance only once the keep-out has passed (1.85, 0): at 15.5 s, not the free run's 8.4 s
    ahead = [ObstacleConfig([0.7, 0.0], 0.1, [0.1, 0.0])]
    found = way_through(_corridor(ahead, y=0.4, time_limit_s=30.0))
    assert found.found and 15.5 <= found.arrival_s <= 20.0
    assert not way_through(_corridor(ahead, y=0.4, time_limit_s=15.0)).found


@pytest.mark.fast
def test_the_burger_is_searched_in_its_wheel_limit_polygon():
    # straight on at 0.2097 m/s, the top speed in the polygon: 1.85 m to the tolerance takes 8.9 s, not 8.4 s
    found = way_through(_corridor([], robot="burger"))
    assert found.found and found.arrival_s >= (2.0 - 0.15) / 0.2097


def _row(**outcome) -> CampaignRow:
    defaults = dict(
        plant="ideal", robot_profile="ideal", mismatch_study=False, obstacles=1, max_obstacle_speed=0.0,
        start_in_kernel=True, moving_obstacles=0, reached=False, success=False, violation=False, collision=False,
        timeout=True, deadlock=False, min_h=1.0, min_clearance_m=1.0, time_to_goal_s=None, final_distance_m=0.5,
        path_length_m=1.0,
        control_effort=1.0, fallback_steps=0, beyond_tables_steps=0, time_capped_steps=0, escape_found=None,
        way_through=None, steps=400,
        solve_time_median_ms=1.0, solve_time_p95_ms=1.0,
    )  # fmt: skip
    return CampaignRow(spec=RunSpec("static", 0, "oracle", "mpc_cbf"), **{**defaults, **outcome})


@pytest.mark.fast
def test_the_table_counts_controller_failures_and_success_among_passable_runs():
    rows = [
        _row(success=True, reached=True, timeout=False),
        _row(way_through=True, deadlock=True),  # a controller failure
        _row(way_through=False, deadlock=True),  # no way through: not counted against the controller
        _row(way_through=True),
    ]
    (group,) = aggregate(rows)
    assert (group.no_way_through, group.controller_failures, group.passable_deadlocks) == (1, 2, 1)
    assert group.passable_success_rate == pytest.approx(1 / 3) and group.success_rate == 0.25
    (none_passable,) = aggregate([_row(way_through=False)])
    assert np.isnan(none_passable.passable_success_rate)
