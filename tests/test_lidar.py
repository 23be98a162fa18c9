import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_mpccbf.config import LidarConfig, WallConfig
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import ray_circle_distances, ray_segment_distances, wall_segments
from drake_mpccbf.port_values import LaserScan, Obstacle, ObstacleList
from drake_mpccbf.systems import Lidar2d

NO_WALLS = (np.zeros((0, 2)), np.zeros((0, 2)))
EXACT = LidarConfig(noise_std=0.0, vary_beam_count=False)


def one_circle(x, y, r, vx=0.0):
    return ObstacleList(0.0, (Obstacle(np.array([x, y]), r, np.array([vx, 0.0])),))


def test_ray_hits_the_near_side_of_a_circle():
    d = ray_circle_distances(
        np.zeros(2), np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]), np.array([[2.0, 0.0]]), np.array([0.5])
    )
    np.testing.assert_allclose(d, [1.5, np.inf, np.inf])


def test_ray_hits_a_segment():
    starts, ends = wall_segments([WallConfig(points=[[1.0, -1.0], [1.0, 1.0]])])
    d = ray_segment_distances(
        np.zeros(2), np.array([[1.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5)], [-1.0, 0.0]]), starts, ends
    )
    np.testing.assert_allclose(d, [1.0, np.sqrt(2.0), np.inf])


def test_closed_polygon_has_all_edges():
    starts, _ = wall_segments([WallConfig(points=[[0, 0], [1, 0], [1, 1]], closed=True)])
    assert len(starts) == 3


def test_scan_geometry_in_the_sensor_frame():
    scan = simulate_scan(np.array([0.0, 0.0, np.pi / 2]), one_circle(0.0, 2.0, 0.25), NO_WALLS, config=EXACT, stamp=0.0)
    assert isinstance(scan, LaserScan) and len(scan.ranges) == 360
    assert scan.angle_increment == pytest.approx(2 * np.pi / 360)
    # The obstacle is straight ahead of a robot facing +y: beam 0.
    assert scan.ranges[0] == pytest.approx(1.75)
    assert np.isnan(scan.ranges[180])  # nothing behind: NaN, not "free"
    assert scan.angle_max == pytest.approx(2 * np.pi * 359 / 360)


def test_nearest_hit_occludes():
    both = ObstacleList(
        0.0, (Obstacle(np.array([1.0, 0.0]), 0.2, np.zeros(2)), Obstacle(np.array([3.0, 0.0]), 0.5, np.zeros(2)))
    )
    scan = simulate_scan(np.zeros(3), both, NO_WALLS, config=EXACT, stamp=0.0)
    assert scan.ranges[0] == pytest.approx(0.8)


def test_range_limits_read_nan():
    near = simulate_scan(np.zeros(3), one_circle(0.25, 0.0, 0.15), NO_WALLS, config=EXACT, stamp=0.0)
    assert np.isnan(near.ranges[0])  # 0.10 m < range_min
    far = simulate_scan(np.zeros(3), one_circle(9.0, 0.0, 0.5), NO_WALLS, config=EXACT, stamp=0.0)
    assert np.isnan(far.ranges[0])  # 8.5 m > range_max


def test_walls_return_and_noise_statistics():
    walls = wall_segments([WallConfig(points=[[2.0, -5.0], [2.0, 5.0]])])
    config = LidarConfig(noise_std=0.01, vary_beam_count=False)
    errors = [
        simulate_scan(np.zeros(3), ObstacleList(0.0), walls, config=config, stamp=0.2 * k).ranges[0] - 2.0
        for k in range(200)
    ]
    assert abs(np.mean(errors)) < 0.003 and np.std(errors) == pytest.approx(0.01, rel=0.15)


def test_beam_count_varies_between_sweeps_and_repeats_per_seed():
    config = LidarConfig(vary_beam_count=True, beam_count_spread=10)
    counts = {
        len(simulate_scan(np.zeros(3), ObstacleList(0.0), NO_WALLS, config=config, stamp=0.2 * k).ranges)
        for k in range(30)
    }
    assert len(counts) > 3 and min(counts) >= 350 and max(counts) <= 360
    a = simulate_scan(np.zeros(3), one_circle(1, 0, 0.2), NO_WALLS, config=config, stamp=0.4)
    b = simulate_scan(np.zeros(3), one_circle(1, 0, 0.2), NO_WALLS, config=config, stamp=0.4)
    np.testing.assert_array_equal(a.ranges, b.ranges)


def test_lidar_system_ports_and_period():
    lidar = Lidar2d(LidarConfig(period=0.2, noise_std=0.0, vary_beam_count=False))
    context = lidar.CreateDefaultContext()
    lidar.GetInputPort("pose").FixValue(context, [0.0, 0.0, 0.0])
    lidar.GetInputPort("obstacles_W").FixValue(context, one_circle(2.0, 0.0, 0.5))
    assert np.isnan(lidar.GetOutputPort("scan").Eval(context).stamp)  # no sweep yet
    simulator = Simulator(lidar, context)
    simulator.AdvanceTo(0.3)
    scan = lidar.GetOutputPort("scan").Eval(context)
    assert scan.stamp == pytest.approx(0.2) and scan.ranges[0] == pytest.approx(1.5)
