import numpy as np

from drake_mpccbf.planning.routing import _segments_miss, first_waypoint
from drake_mpccbf.verification.campaign import run_spec
from drake_mpccbf.verification.campaign_results import RunSpec


def test_free_way_goes_straight_to_the_goal():
    np.testing.assert_array_equal(first_waypoint([0, 0], [3, 0], [[1.5, 1.0]], [0.5]), [3, 0])


def test_closed_gap_is_routed_around_not_through():
    centres, radii = np.array([[1.5, 0.3], [1.5, -0.4]]), np.array([0.5, 0.5])  # overlapping: no gap between
    waypoint = first_waypoint([0, 0], [3, 0], centres, radii)
    assert waypoint[1] > 0.3 or waypoint[1] < -0.4  # beyond a centre: around the outside, not toward the gap
    assert np.all(np.linalg.norm(centres - waypoint, axis=1) >= radii)
    assert np.all(_segments_miss(np.zeros((1, 2)), waypoint[None], centres, radii))


def test_shorter_side_is_taken():
    waypoint = first_waypoint([0, 0], [3, 0], [[1.5, -0.2]], [0.5])
    assert waypoint[1] > 0.0


def test_enclosed_goal_falls_back_to_the_goal():
    ring = 1.0 * np.stack(
        [np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False))],
        axis=1,
    )
    goal = np.array([3.0, 0.0])
    np.testing.assert_array_equal(first_waypoint([0, 0], goal, goal + ring, np.full(12, 0.4)), goal)


def test_obstacle_cluster_is_passed_not_stalled_at():
    # Campaign static #0: the guidance flow alone has a saddle among these circles, where the robot would stall.
    assert run_spec(RunSpec("static", 0, "oracle", "mpc_cbf")).success


def test_a_start_inside_guard_circles_is_not_routed_through_their_closed_gap():
    """Campaign mixed #90: from inside the guard circles of two obstacles whose keep-outs overlap, a route that
    left those circles out would run through the overlap, and the robot would stand before the closed gap until
    time ran out. Such a circle blocks the start's edges by its keep-out circle."""
    centres = np.array([[0.813, -0.084], [0.229, -0.535], [0.754, 0.354]])
    keep_out, guard = np.array([0.432, 0.459, 0.447]), np.array([0.582, 0.609, 0.597])
    start = np.array([0.257, -0.104])
    assert np.all(np.linalg.norm(centres[:2] - start, axis=1) < guard[:2])  # inside two guard circles
    outside = np.linalg.norm(centres - start, axis=1) > keep_out  # (the look-ahead point is inside #1's keep-out)
    waypoint = first_waypoint(start, [2.5, 0.0], centres, guard, inner_radii=keep_out)
    assert np.all(_segments_miss(start[None], waypoint[None], centres[outside], keep_out[outside]))
    assert run_spec(RunSpec("mixed", 90, "oracle", "mpc_cbf")).reached
