"""The live Meshcat view, the offline replay (rendered in a real headless Chromium) and the animation."""

import shutil
import tempfile
import time

import numpy as np
import pytest
from PIL import Image
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from drake_mpccbf.config import load_scenario
from drake_mpccbf.diagram import build_closed_loop
from drake_mpccbf.simulation import simulate
from drake_mpccbf.visualization.animation import SIM_SECONDS_PER_FRAME, write_animation
from drake_mpccbf.visualization.replay import replay_frames, write_replay

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
REPLAY_NAMES = ("robot", "footprint", "heading", "obstacles", "keep_out", "prediction", "reference", "lidar")
RENDER_TIMEOUT_S = 90.0  # a loaded machine renders the first frames late: wait for them, not for a fixed time


@pytest.fixture(scope="module")
def short_run():
    return simulate(load_scenario("paper-dynamic", overrides=["time_limit_s=12"]), name="paper-dynamic")


def test_live_view_follows_the_robot():
    meshcat = Meshcat()
    loop = build_closed_loop(load_scenario("paper-dynamic"), meshcat=meshcat)
    simulator = Simulator(loop.diagram)
    simulator.AdvanceTo(3.0)
    pose = loop.robot.GetOutputPort("pose").Eval(loop.robot.GetMyContextFromRoot(simulator.get_context()))
    for path in ("robot/footprint", "obstacles/0/keep_out", "prediction/8", "reference/8", "lidar/0", "estimates/0"):
        assert meshcat.HasPath(f"/drake_mpccbf/{path}"), path
    drawn = _packed_matrix(meshcat._GetPackedTransform("/drake_mpccbf/robot"))  # Drake's own test hook
    # Drawn at the last publish (t = 3.0): the pose the robot had then.
    np.testing.assert_allclose(drawn[:2, 3], pose[:2], atol=0.03)


def _packed_matrix(packed: bytes) -> np.ndarray:
    """The 4 x 4 transform in a msgpack'd Meshcat set_transform message: its last 16 float64s (0xcb + 8 bytes)."""
    tail = np.frombuffer(packed[-16 * 9 :], dtype=np.uint8).reshape(16, 9)
    assert np.all(tail[:, 0] == 0xCB)
    return tail[:, 1:].copy().view(">f8").reshape(4, 4, order="F")


def test_replay_frames_carry_each_scan_once(short_run):
    frames = replay_frames(short_run)
    assert len(frames) == len(short_run.signals["t"])
    with_points = [k for k, f in enumerate(frames) if f.lidar_points is not None]
    assert len(with_points) == len(short_run.signals["scan_stamp"])
    assert all(f.lidar_points.shape[1] == 2 for f in frames if f.lidar_points is not None)
    assert frames[-1].predicted_states.shape == (9, 3)


def _robot_blue(shot) -> int:
    """How many pixels of a screenshot (a PNG file) have the robot's blue."""
    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    return int(((pixels[..., 2] > 150) & (pixels[..., 0] < 120)).sum())


def test_replay_renders_in_headless_chromium(short_run, tmp_path):
    from playwright.sync_api import sync_playwright

    path = write_replay(short_run, tmp_path / "replay.html")
    assert path.stat().st_size < 20e6
    errors = []
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        browser = p.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_FLAGS[1:],
            viewport={"width": 800, "height": 600},
        )
        page = browser.new_page()
        page.set_default_timeout(RENDER_TIMEOUT_S * 1e3)  # loading the page (some MB) too
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(path.as_uri())
        # The page's script fills the scene in and then loads the animation: wait for both ...
        names = page.wait_for_function(
            "names => { const root = typeof viewer !== 'undefined' && viewer.scene.getObjectByName('drake_mpccbf');"
            " if (!root || !(viewer.animator.duration > 0)) return false;"
            " const seen = new Set(); root.traverse(o => seen.add(o.name));"
            " return names.every(n => seen.has(n)) && [...seen]; }",
            arg=list(REPLAY_NAMES),
        ).json_value()
        # ... hold it at its start (it plays on by itself: the robot's shade, 0.9 opaque, changes with the floor
        # under it), and wait until a rendered frame shows the robot there.
        page.evaluate("() => { viewer.animator.pause(); viewer.animator.seek(0); }")
        shot, deadline = tmp_path / "shot.png", time.monotonic() + RENDER_TIMEOUT_S
        page.screenshot(path=str(shot))
        while _robot_blue(shot) <= 50 and time.monotonic() < deadline:
            page.wait_for_timeout(100)
            page.screenshot(path=str(shot))
        browser.close()
    assert errors == []
    for name in REPLAY_NAMES:
        assert name in names, name
    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert pixels.std() > 5.0  # not a blank page
    assert _robot_blue(shot) > 50  # the robot's footprint is on screen


def test_animation_has_one_frame_per_interval_and_moves(short_run, tmp_path):
    path = write_animation(short_run, tmp_path / "run.gif")
    gif = Image.open(path)
    samples = len(short_run.signals["t"])
    stride = round(SIM_SECONDS_PER_FRAME / short_run.scenario.controller.dt)
    assert gif.n_frames == len({*range(0, samples, stride), samples - 1})  # every stride-th sample and the last
    first = np.asarray(gif.convert("RGB"), dtype=float)
    gif.seek(gif.n_frames - 1)
    last = np.asarray(gif.convert("RGB"), dtype=float)
    assert np.abs(first - last).mean() > 0.5
