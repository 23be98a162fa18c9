"""Hardware in the loop over real DDS: the emulator and the controller as two processes on loopback, inside a
private network namespace that has only `lo`, so nothing can leave it. Each test runs a shell script there."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import drake_mpccbf.hardware
from drake_mpccbf.config import load_scenario
from drake_mpccbf.hardware.bag import odometry_track, read_bag
from drake_mpccbf.runs.folder import HIL_ARTEFACTS
from drake_mpccbf.runs.metrics import path_deviation
from drake_mpccbf.simulation import simulate

LOOPBACK = Path(drake_mpccbf.hardware.__file__).with_name("cyclonedds-loopback.xml")
CLI = [sys.executable, "-m", "drake_mpccbf.cli"]


def _netns_available() -> bool:
    if not shutil.which("unshare"):
        return False
    return subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


pytestmark = pytest.mark.skipif(
    not _netns_available(), reason="needs `unshare -n` (root) for a private network namespace"
)


def run_in_netns(
    tmp_path: Path, emulator_args: str, hil_args: str | None, between: str = "wait $HIL", hil_after_s: float = 0.0
) -> dict:
    """Start the emulator, then (``hil_after_s`` later) the HIL run (none for ``hil_args`` None: ``between`` alone),
    in one private network namespace; return exit codes and logs."""
    cli = " ".join(CLI)
    hil = (
        ""
        if hil_args is None
        else f"""sleep {hil_after_s}
{cli} hil --out {tmp_path}/run {hil_args} > {tmp_path}/hil.log 2> {tmp_path}/hil.err &
HIL=$!
"""
    )
    script = tmp_path / "run.sh"
    script.write_text(
        f"""ip link set lo up
export CYCLONEDDS_URI=file://{LOOPBACK}
{cli} turtlebot3-emulator --report {tmp_path}/emulator.json {emulator_args} > {tmp_path}/emulator.log 2>&1 &
EMU=$!
{hil}{between}
{"" if hil_args is None else f"wait $HIL; echo $? > {tmp_path}/hil.code"}
kill -TERM $EMU 2>/dev/null; wait $EMU; echo $? > {tmp_path}/emulator.code
"""
    )
    try:
        subprocess.run(["unshare", "-n", "sh", str(script)], timeout=150, check=True)
    except subprocess.TimeoutExpired as error:  # say where it hung: the logs' last lines
        logs = {name: _tail(tmp_path / name) for name in ("hil.log", "hil.err", "emulator.log")}
        raise AssertionError(f"the HIL script hung: {logs}") from error
    out = {}
    if hil_args is not None:
        out = {"hil_code": int((tmp_path / "hil.code").read_text()), "hil_err": (tmp_path / "hil.err").read_text()}
    report = tmp_path / "emulator.json"
    out["emulator"] = json.loads(report.read_text()) if report.exists() else None
    summary = tmp_path / "run" / "summary.json"
    out["summary"] = json.loads(summary.read_text()) if summary.exists() else None
    return out


def _tail(path: Path, lines: int = 15) -> str:
    return "\n".join(path.read_text().splitlines()[-lines:]) if path.exists() else "(none)"


def test_paper_static_scenario_over_dds_reaches_the_goal_safely_and_is_bagged(tmp_path):
    """The emulator and hil on their defaults, the LiDAR and the Burger profile, with no setting given."""
    result = run_in_netns(tmp_path, "--scenario paper-static", "--scenario paper-static")
    s = result["summary"]
    assert result["hil_code"] == 0, result["hil_err"]
    assert (s["robot_profile"], s["plant"], s["perception"]) == ("burger", "turtlebot3", "lidar")
    assert s["commands_outside_wheel_limits"] == 0
    assert s["reached"] and s["min_h_static"] > 0 and s["fallback_steps"] == 0
    # The same recorder as simulate: its ground-truth metrics and signals (the emulator moves the obstacles).
    assert s["stop_reason"] == "goal reached" and not s["collided"] and s["keep_out_entries_by_own_motion"] == 0
    assert s["min_h"] == s["min_h_static"] and s["sensor"]["healthy_scans"] > 0
    assert {p.name for p in (tmp_path / "run").iterdir()} <= set(HIL_ARTEFACTS)  # --force can clear them all
    signals = np.load(tmp_path / "run" / "signals.npz")
    assert signals["pose"].shape == (s["steps"] + 1, 3) and len(signals["scan_stamp"]) > 4 * s["time_s"]
    assert s["round_trip_ms"]["samples"] > 5 and s["round_trip_ms"]["median"] < 20
    assert s["loop_interval_ms"]["median"] == pytest.approx(100, abs=5)
    assert result["emulator"]["last_command"] == [0.0, 0.0]  # stopped at the goal
    bag = read_bag(tmp_path / "run" / "run.mcap")
    assert {k: len(v) for k, v in bag.items()} == s["bag"]["messages"]
    assert len(bag["/odom"]) > 15 * s["time_s"] and len(bag["/scan"]) > 4 * s["time_s"]  # 20 Hz, 5 Hz
    _, odom = bag["/odom"][-1]
    assert odom.header.frame_id == "odom" and odom.child_frame_id == "base_footprint"
    _, scan = bag["/scan"][len(bag["/scan"]) // 2]
    assert scan.header.frame_id == "base_scan" and 350 <= len(scan.ranges) <= 360
    assert np.isnan(np.asarray(scan.ranges)).any()  # LDS-02: no return reads NaN
    _, cmd = bag["/cmd_vel"][len(bag["/cmd_vel"]) // 2]
    assert abs(cmd.linear.x) <= 0.22 and abs(round(cmd.linear.x * 100) - cmd.linear.x * 100) < 1e-6  # 0.01 steps
    modes = {json.loads(d.data)["mode"] for _, d in bag["/drake_mpccbf/diagnostics"]}
    assert "mpc" in modes


def test_emulator_killed_mid_run_zero_is_sent_and_the_run_ends_with_a_message(tmp_path):
    between = "sleep 8; kill -KILL $EMU"
    result = run_in_netns(tmp_path, "--scenario paper-static", "--scenario paper-static", between)
    assert result["hil_code"] == 3 and "robot lost" in result["hil_err"]
    bag = read_bag(tmp_path / "run" / "run.mcap")
    stale_at = min(bag["/odom"][-1][0], bag["/scan"][-1][0]) + 0.5  # the first stream to go stale
    before = [m for t, m in bag["/cmd_vel"] if t < stale_at - 0.05]
    assert any(m.linear.x != 0.0 for m in before)  # it was driving
    zeros = [t for t, m in bag["/cmd_vel"] if t >= stale_at - 0.05 and m.linear.x == 0.0 and m.angular.z == 0.0]
    assert zeros and zeros[0] - stale_at <= 0.5  # zero no later than 0.5 s after the data went stale


def test_controller_sigterm_leaves_the_robot_with_a_zero_twist(tmp_path):
    between = "sleep 12; kill -TERM $HIL"  # driving by then even on a loaded machine (at 8 s: 5-10 commands sent)
    result = run_in_netns(tmp_path, "--scenario paper-static", "--scenario paper-static", between)
    assert result["hil_code"] == 130 and "SIGTERM" in result["hil_err"]
    assert result["emulator"]["commands_received"] > 10
    assert result["emulator"]["last_command"] == [0.0, 0.0]


def test_sigterm_before_the_first_sample_exits_130_with_a_summary_and_a_zero_twist(tmp_path):
    # The signal comes while the controller warms up, before the Diagram takes its first sample.
    between = f"until grep -q 'warming up' {tmp_path}/hil.log 2>/dev/null; do sleep 0.02; done; kill -TERM $HIL"
    result = run_in_netns(tmp_path, "--scenario paper-static", "--scenario paper-static", between)
    assert result["hil_code"] == 130 and "SIGTERM" in result["hil_err"]
    assert "Traceback" not in result["hil_err"]
    assert result["summary"]["steps"] == 0 and not result["summary"]["reached"]
    assert result["emulator"]["last_command"] == [0.0, 0.0]


def test_sigterm_during_discovery_exits_130_before_the_run(tmp_path):
    # A Jazzy reader never matches the Humble emulator: the signal comes while hil waits for /cmd_vel's reader.
    between = (
        f"until grep -q 'waiting for a subscriber' {tmp_path}/hil.log 2>/dev/null; do sleep 0.02; done; kill -TERM $HIL"
    )
    result = run_in_netns(tmp_path, "--scenario paper-static", "--scenario paper-static --jazzy", between)
    assert result["hil_code"] == 130 and "SIGTERM before the run started" in result["hil_err"]
    assert "Traceback" not in result["hil_err"] and result["summary"] is None


def test_twenty_percent_of_scans_dropped_still_reaches_the_goal_safely(tmp_path):
    result = run_in_netns(tmp_path, "--scenario paper-static --drop-scans 0.2", "--scenario paper-static")
    s = result["summary"]
    assert result["hil_code"] == 0, result["hil_err"]
    assert s["reached"] and s["min_h_static"] > 0
    assert s["bag"]["messages"]["/scan"] < 0.9 * 5 * s["time_s"]  # scans really were dropped


def test_jazzy_twist_stamped_does_not_match_a_twist_reader(tmp_path):
    result = run_in_netns(tmp_path, "--scenario paper-static", "--scenario paper-static --jazzy --discovery-timeout 3")
    assert result["hil_code"] == 3
    assert "TwistStamped" in result["hil_err"] and "type mismatch never matches" in result["hil_err"]
    assert result["emulator"]["commands_received"] == 0


def test_jazzy_mode_drives_a_jazzy_robot_with_the_live_view(tmp_path):
    hil = "--scenario paper-static --jazzy --set time_limit_s=4 --meshcat"
    result = run_in_netns(tmp_path, "--scenario paper-static --jazzy", hil)
    assert result["hil_code"] == 1  # not reached in 4 s, but driven
    assert result["emulator"]["commands_received"] > 10 and result["summary"]["stamped"]
    assert "live view: open http://localhost" in (tmp_path / "hil.log").read_text()
    bag = read_bag(tmp_path / "run" / "run.mcap")
    assert type(bag["/cmd_vel"][0][1]).__name__ == "TwistStamped"


def test_nan_odometry_is_rejected_and_stops_the_robot_without_a_crash(tmp_path):
    result = run_in_netns(tmp_path, "--scenario paper-static --nan-odometry-after 6", "--scenario paper-static")
    assert result["hil_code"] == 3 and "no valid odometry" in result["hil_err"]
    assert "Traceback" not in result["hil_err"]
    assert result["summary"]["odometry_rejected"] > 10
    assert result["emulator"]["last_command"] == [0.0, 0.0]


def test_per_beam_dropout_in_a_room_stops_the_robot_and_names_the_reason(tmp_path):
    emulator = "--scenario paper-static-walled --drop-beams 0.9"
    result = run_in_netns(tmp_path, emulator, "--scenario paper-static-walled --set time_limit_s=4")
    s = result["summary"]
    assert result["hil_code"] == 1, result["hil_err"]  # not reached: it stood still
    assert s["blind_steps"] > 30 and s["blind_reasons"] == {"LiDAR unhealthy": s["blind_steps"]}
    assert "beams that should return did" in s["last_blind_reason"] and s["min_h_static"] > 0
    assert np.allclose(result["emulator"]["final_pose"], [0.0, 0.0, 0.0])  # no motion, so no keep-out entry
    bag = read_bag(tmp_path / "run" / "run.mcap")
    reasons = {json.loads(d.data)["fallback_reason"] for _, d in bag["/drake_mpccbf/diagnostics"]}
    assert any(r.startswith("LiDAR unhealthy") for r in reasons)


BURGER = ["robot_profile=burger"]  # the turtlebot3 plant at its defaults, with the full compensation


def test_hil_on_the_burger_follows_the_simulated_path_on_one_clock(tmp_path):
    """The emulator and `simulate` run one plant, and the HIL run's clock starts the emulator's: the HIL path
    (the emulator's /odom by its stamps) stays near the simulated one at the same times. Without the warm-up the
    first sample would come 0.5 s late (the process's first solve), 10 cm behind; without /drake_mpccbf/start the
    obstacles would move on a clock started seconds earlier. The 5 cm target is measured in
    benchmarks/hil_vs_sim.py."""
    overrides = [*BURGER, "perception=oracle", "time_limit_s=8"]
    sets = "--scenario paper-dynamic " + " ".join(f"--set {o}" for o in overrides)
    result = run_in_netns(tmp_path, sets, sets)
    assert result["hil_code"] == 1, result["hil_err"]  # not reached in 8 s: timed out, nothing else
    assert result["summary"]["stop_reason"].startswith("time limit") and result["summary"]["warm_up_s"] > 0
    start = result["emulator"]["run_start_s"] or 0.0
    t, poses = odometry_track(tmp_path / "run" / "run.mcap", clock_start_s=result["emulator"]["clock_zero_s"] + start)
    sim = simulate(load_scenario("paper-dynamic", overrides=overrides))
    keep = (t >= 0) & (t <= sim.signals["t"][-1])
    deviation = path_deviation(t[keep], poses[keep], sim.signals["t"], sim.signals["pose"])
    assert keep.sum() > 150 and np.linalg.norm(poses[-1, :2]) > 1.0  # 20 Hz over 8 s, and it drove
    assert deviation.max() < 0.07, (deviation.max(), t[keep][np.argmax(deviation)])
    assert start > 0 and result["summary"]["start_acknowledged"]  # the emulator heard the run start
    assert result["summary"]["scans_stamped_by_arrival"] == 0  # one clock: every header believed


def test_the_emulated_lidar_sees_the_obstacles_on_the_run_clock(tmp_path):
    """paper-dynamic's movers, seen by the emulated LiDAR, estimated where the run judges them (the scenario's
    obstacles on the Diagram's clock): the emulator's obstacles start with the run, not with the emulator, which
    is started first, as a robot is: started with the emulator, the mover would be 0.3 m (3 s at 0.1 m/s) from
    where the run judges it."""
    sets = "--scenario paper-dynamic --set time_limit_s=8"
    result = run_in_netns(tmp_path, sets, sets, hil_after_s=3.0)
    assert result["hil_code"] == 1, result["hil_err"]
    estimator = result["summary"]["estimator"]
    assert estimator["samples"] > 20 and estimator["position_rmse_m"] < 0.05, estimator
    # The run began seconds into the emulator's clock (hil starts 3 s after the emulator, less the emulator's own
    # start-up; 2.93 s on a loaded machine), so obstacles moving from the emulator's start would be far off.
    assert result["emulator"]["run_start_s"] > 1.5
    # The run is recorded at the controller's samples only: the estimator's 50 ms pose samples must not overwrite
    # every other one (t = 0.05, 0.1, 0.25, 0.3, ...).
    t = np.load(tmp_path / "run" / "signals.npz")["t"]
    np.testing.assert_allclose(t, 0.1 * np.arange(len(t)), atol=1e-9)


def test_a_failing_hil_run_ends_instead_of_hanging_at_exit(tmp_path):
    """An exception in the control loop closes Cyclone's entities before the interpreter's exit: left to the exit,
    a reader's listener blocks on the GIL while the deletion waits for it, and the process never ends."""
    script = tmp_path / "failing.py"
    script.write_text(
        f"""from drake_mpccbf.hardware import hil
from drake_mpccbf.config import load_scenario

def failing_loop(*args, **kwargs):
    raise RuntimeError("the control loop failed")

hil._run_loop = failing_loop
hil.run_hil(load_scenario("paper-static"), {str(tmp_path / "run")!r})
"""
    )
    between = f"timeout 40 {sys.executable} {script} 2> {tmp_path}/failing.err; echo $? > {tmp_path}/failing.code"
    run_in_netns(tmp_path, "--scenario paper-static", None, between)
    assert int((tmp_path / "failing.code").read_text()) == 1  # the exception's exit code, not timeout's 124
    assert "RuntimeError: the control loop failed" in (tmp_path / "failing.err").read_text()


@pytest.mark.parametrize("read_as", ["ld08", "ros"])
def test_the_lds02_drivers_scans_are_undistorted_only_when_read_as_it_sends_them(tmp_path, read_as):
    """The emulator sends /scan as ROBOTIS' ld08_driver does (stamped when published, beams listed against the
    clockwise turn); `hil` read with the same ``plant.lidar_driver`` places each beam when it was taken. Read as
    the convention, every scan seems to end 0.2 s in the future: none is ever processed, and the robot waits for
    a first estimate (it does not drive on a view it cannot place)."""
    burger = [*BURGER, "perception=lidar", "time_limit_s=8"]
    emulator = "--scenario paper-dynamic " + " ".join(f"--set {o}" for o in [*burger, "plant.lidar_driver=ld08"])
    hil = "--scenario paper-dynamic " + " ".join(f"--set {o}" for o in [*burger, f"plant.lidar_driver={read_as}"])
    result = run_in_netns(tmp_path, emulator, hil)
    assert result["hil_code"] == 1, result["hil_err"]  # not reached in 8 s: timed out, nothing else
    summary = result["summary"]
    sensor, estimator = summary["sensor"], summary["estimator"]
    assert summary["scans_stamped_by_arrival"] == 0  # every header believed, on one clock
    if read_as == "ld08":
        # at most 2: taken before the run (2 where the run's start lags the emulator's on a loaded machine)
        assert sensor["scans_judged"] > 30 and sensor["unplaced_scans"] <= 2, sensor
        assert estimator["position_rmse_m"] < 0.02, estimator  # 1.1 cm; a 30 ms stamp error gave 2.9 cm
    else:
        assert sensor["scans_judged"] == 0 and "waiting for a first obstacle estimate" in summary["stop_reason"]
