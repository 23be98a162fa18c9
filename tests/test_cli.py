import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

import drake_mpccbf.hardware.dds  # noqa: F401  (imported before the no_work fixture patches them)
import drake_mpccbf.hardware.emulator  # noqa: F401
import drake_mpccbf.hardware.hil  # noqa: F401
import drake_mpccbf.simulation  # noqa: F401
import drake_mpccbf.verification.campaign  # noqa: F401
import drake_mpccbf.verification.invariance  # noqa: F401
from drake_mpccbf.cli import check_arguments, main
from drake_mpccbf.controller_values import Mode
from drake_mpccbf.runs.folder import (
    COMPARE_ARTEFACTS,
    HIL_ARTEFACTS,
    KERNEL_ARTEFACTS,
    RUN_ARTEFACTS,
    VERIFY_ARTEFACTS,
    to_strict_json,
)


def test_simulate_writes_the_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "paper-static", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "reached",
        "time_to_goal_s",
        "final_error",
        "min_h",
        "min_clearance_m",
        "fallback_steps",
        "solve_time_ms",
    ):
        assert key in summary
    assert set(summary["final_error"]) == {"x", "y", "theta"}
    assert set(summary["solve_time_ms"]) == {"median", "p95", "max"}
    assert summary["reached"] and summary["min_h"] >= 0
    for key in ("position_rmse_m", "radius_error_m", "velocity_rmse_mps", "time_per_scan_ms"):
        assert key in summary["estimator"]
    signals = np.load(out / "signals.npz")
    K = len(signals["t"])
    assert signals["pose"].shape == (K, 3) and signals["command"].shape == (K, 2)
    assert signals["obstacles_true"].shape == (K, 1, 3)
    np.testing.assert_allclose(signals["obstacles_true"][:, 0], np.tile([1.5, 1.5, 0.45], (K, 1)))
    np.testing.assert_allclose(np.diff(signals["t"]), 0.1, atol=1e-9)
    for figure in ("trajectory.png", "errors.png", "inputs.png", "barrier.png", "estimator.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
    assert yaml.safe_load((out / "scenario.yaml").read_text())["controller"]["horizon"] == 8
    assert (out / "animation.gif").read_bytes()[:6] == b"GIF89a"
    assert "MeshCat" in (out / "replay.html").read_text()
    report = (out / "report.html").read_text()
    assert "reached the goal" in report and "replay.html" in report and "animation.gif" in report
    assert all(f"src='{figure}'" in report for figure in ("trajectory.png", "barrier.png"))
    assert "run folder" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} <= set(RUN_ARTEFACTS)  # what --force deletes covers every output


def test_simulate_without_figures_writes_data_only(tmp_path):
    out = tmp_path / "run"
    args = ["simulate", "--scenario", "paper-static", "--out", str(out), "--quiet", "--no-figures"]
    assert main(args + ["--set", "time_limit_s=3"]) == 1  # not reached in 3 s
    assert sorted(p.name for p in out.iterdir()) == ["scenario.yaml", "signals.npz", "summary.json"]


def test_scenarios_and_show_scenario(capsys):
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    assert "paper-static" in listing and "paper-dynamic" in listing
    assert main(["show-scenario", "paper-dynamic", "--set", "controller.horizon=20"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["controller"]["horizon"] == 20 and shown["obstacles"][0]["position"] == [3.0, 3.0]


def test_bad_override_is_a_clear_error(tmp_path, capsys):
    code = main(["simulate", "--scenario", "paper-static", "--out", str(tmp_path), "--set", "controller.horizon=0"])
    assert code == 2
    assert "'controller.horizon' (N) must be >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()


# ------------------------------------------------------------------ checks before the work starts


WORK = [  # what each command's work starts with: none of it may run when a check fails
    "drake_mpccbf.simulation.simulate",
    "drake_mpccbf.verification.invariance.verify_configuration",
    "drake_mpccbf.verification.invariance.replay",
    "drake_mpccbf.verification.campaign.run_campaign",
    "drake_mpccbf.hardware.hil.run_hil",
    "drake_mpccbf.hardware.emulator.TurtleBot3Emulator",
    "drake_mpccbf.hardware.dds.Ros2Participant",
    "drake_mpccbf.viability.build.build_tables",
]


@pytest.fixture
def no_work(monkeypatch):
    """Every command's work raises: a test using this passes only if the checks stop the command first."""

    def started(*args, **kwargs):
        raise AssertionError("the work started before the checks failed")

    for target in WORK:
        monkeypatch.setattr(target, started)


def strict_loads(text: str):
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def exit_code(argv) -> int:
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


def assert_refused(capsys, argv, *needles) -> str:
    """``main(argv)`` exits 2 with one line on stderr holding every needle, and no traceback."""
    code = exit_code(argv)
    captured = capsys.readouterr()
    assert code == 2, (code, captured.err)
    assert captured.err.endswith("\n") and len(captured.err.splitlines()) == 1, captured.err
    assert captured.err.startswith("drake-mpccbf"), captured.err
    assert "Traceback" not in captured.err + captured.out and "usage:" not in captured.err
    for needle in needles:
        assert needle in captured.err, captured.err
    return captured.err


def _out_of_kind(tmp_path, kind: str) -> str:
    (tmp_path / "a-file").write_text("not a folder\n")
    return {"file": str(tmp_path / "a-file"), "under-file": str(tmp_path / "a-file" / "run"), "empty": ""}[kind]


COMMANDS_WITH_OUT = {
    "simulate": ["simulate", "--scenario", "paper-static"],
    "verify": ["verify", "--scenario", "paper-static"],
    "compare": ["compare", "--family", "static"],
    "hil": ["hil", "--scenario", "paper-static"],
}


@pytest.mark.parametrize("kind", ["file", "under-file", "empty"])
@pytest.mark.parametrize("command", list(COMMANDS_WITH_OUT))
def test_out_that_cannot_be_a_folder_is_refused_before_the_work(tmp_path, capsys, no_work, command, kind):
    out = _out_of_kind(tmp_path, kind)
    err = assert_refused(capsys, COMMANDS_WITH_OUT[command] + ["--out", out], "--out")
    assert {"file": "existing file", "under-file": "Not a directory", "empty": "empty"}[kind] in err
    assert (tmp_path / "a-file").read_text() == "not a folder\n"


def test_out_folder_that_cannot_be_written_is_refused(tmp_path, capsys, no_work, monkeypatch):
    import drake_mpccbf.runs.folder

    def read_only(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(drake_mpccbf.runs.folder.tempfile, "mkstemp", read_only)
    err = assert_refused(capsys, ["simulate", "--scenario", "paper-static", "--out", str(tmp_path / "run")])
    assert "--out" in err and "not writable" in err and "Permission denied" in err


def _previous_run(folder, names) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_text("from the previous run\n")
    (folder / "notes.txt").write_text("mine\n")


def test_rerun_into_a_previous_run_folder_is_refused_without_force(tmp_path, capsys, no_work):
    out = tmp_path / "run"
    _previous_run(out, ["summary.json", "report.html", "trajectory.png"])
    args = ["simulate", "--scenario", "paper-static", "--out", str(out), "--quiet", "--no-figures"]
    assert_refused(capsys, args, "holds a previous run", "summary.json", "report.html", "--force")
    assert (out / "summary.json").read_text() == "from the previous run\n"


def test_force_replaces_every_artefact_of_the_previous_run(tmp_path, capsys):
    out = tmp_path / "run"
    _previous_run(out, RUN_ARTEFACTS)
    args = ["simulate", "--scenario", "paper-static", "--out", str(out), "--quiet", "--no-figures", "--force"]
    assert main(args + ["--set", "time_limit_s=1"]) == 1
    names = sorted(p.name for p in out.iterdir())
    assert names == ["notes.txt", "scenario.yaml", "signals.npz", "summary.json"]  # no old report or figure
    assert (out / "notes.txt").read_text() == "mine\n"
    assert strict_loads((out / "summary.json").read_text())["steps"] >= 1


@pytest.mark.parametrize(
    "command, artefacts",
    [
        (["verify", "--scenario", "paper-static"], VERIFY_ARTEFACTS),
        (["compare", "--family", "static"], COMPARE_ARTEFACTS),
        (["hil", "--scenario", "paper-static"], HIL_ARTEFACTS),
        (["kernels"], KERNEL_ARTEFACTS),
    ],
)
def test_other_commands_refuse_a_previous_run_and_force_deletes_only_their_outputs(
    tmp_path, capsys, no_work, command, artefacts
):
    out = tmp_path / "out"
    _previous_run(out, artefacts)
    assert_refused(capsys, command + ["--out", str(out)], "holds a previous run", artefacts[0], "--force")
    assert all((out / name).exists() for name in artefacts)
    assert check_arguments(command + ["--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_artefact_lists_name_what_the_commands_write():
    assert {"summary.json", "signals.npz", "scenario.yaml", "report.html", "animation.gif", "run.mcap"} <= set(
        RUN_ARTEFACTS
    )
    assert {"trajectory.png", "errors.png", "inputs.png", "barrier.png", "estimator.png"} <= set(RUN_ARTEFACTS)
    assert set(HIL_ARTEFACTS) == {"run.mcap", "summary.json", "signals.npz", "scenario.yaml"}
    assert set(VERIFY_ARTEFACTS) == {"invariance.json", "counterexamples.json", "certificate.json"}


# ------------------------------------------------------------------ strict JSON


def test_to_strict_json_writes_null_for_non_finite_numbers():
    data = {
        "inf": float("inf"),
        "nan": float("nan"),
        "np": np.float32("nan"),
        "array": np.array([1.0, np.inf, -np.inf]),
        "nested": [{"x": (np.float64(2.5), np.int64(3), np.bool_(True))}],
        "ok": None,
    }
    parsed = strict_loads(to_strict_json(data, indent=2))
    assert parsed == {
        "inf": None,
        "nan": None,
        "np": None,
        "array": [1.0, None, None],
        "nested": [{"x": [2.5, 3, True]}],
        "ok": None,
    }


def test_summary_json_and_stdout_are_strict_json_without_obstacles(tmp_path, capsys):
    # No obstacle: min over none is infinite, which json.dumps writes as Infinity (rejected by strict parsers).
    out = tmp_path / "run"
    args = ["simulate", "--scenario", "paper-static", "--out", str(out), "--quiet", "--no-figures"]
    main(args + ["--set", "time_limit_s=1", "--set", "obstacles=[]"])
    summary = strict_loads((out / "summary.json").read_text())
    assert summary["min_dcbf_margin"] is None
    printed = capsys.readouterr().out
    strict_loads(printed[printed.index("{") : printed.rindex("}") + 1])


def test_invariance_report_is_strict_json(tmp_path):
    from drake_mpccbf.robot.model import ResponseConfig
    from drake_mpccbf.verification.invariance import write_invariance_report
    from drake_mpccbf.verification.invariance_report import (
        ClosedLoopReport,
        InvarianceReport,
        KernelUnavailable,
        OneStepResult,
        PlantReport,
    )

    worst = OneStepResult(state=[0.0, 0.0, 0.0], mode=Mode.MPC, margin=math.inf, h_next=math.nan)
    report = InvarianceReport(
        scenario="paper-static",
        overrides=(),
        seed=0,
        plant=PlantReport(
            robot_profile="ideal",
            mismatch_study=False,
            one_step="ideal",
            rollouts="ideal",
            hidden_state="none",
            controller_response=ResponseConfig(),
        ),
        samples=1,
        near_boundary_samples=0,
        feasible=1,
        fallbacks=0,
        violations=0,
        violations_when_feasible=0,
        distance_violations=0,
        violation_upper_bound_95=0.95,
        min_margin=np.float64("inf"),
        closed_loop=ClosedLoopReport(
            rollouts=0,
            duration_s=1.0,
            violations=0,
            violation_upper_bound_95=None,
            min_h=None,
            fallback_steps=0,
            blind_steps=0,
        ),
        stability=None,
        kernel=KernelUnavailable("no tables"),
        worst=(worst,),
    )
    write_invariance_report([report], tmp_path)
    written = strict_loads((tmp_path / "invariance.json").read_text())["paper-static"]
    assert written["min_margin"] is None and written["kernel"] == {"unavailable": "no tables"}
    (counterexample,) = strict_loads((tmp_path / "counterexamples.json").read_text())
    assert counterexample["margin"] is None and counterexample["h_next"] is None and counterexample["v_margin"] is None
    assert counterexample["scenario"] == "paper-static" and counterexample["violation"] is False


def test_emulator_report_is_strict_json_and_drop_beams_reaches_the_emulator(tmp_path, capsys, monkeypatch):
    seen = {}

    class Participant:
        domain_id = 0

        def __init__(self, config):
            pass

        def close(self):
            seen["closed"] = True

    class Emulator:
        def __init__(self, scenario, participant, stamped, scan_drop, nan_odometry_after_s, **kwargs):
            seen.update(kwargs, scan_drop=scan_drop)

        def run(self, duration_s):
            seen["duration"] = duration_s

        def report(self):
            return {"commands_received": 0, "last_command": None, "final_pose": [math.nan, 0.0, math.inf]}

    monkeypatch.setattr("drake_mpccbf.hardware.dds.Ros2Participant", Participant)
    monkeypatch.setattr("drake_mpccbf.hardware.emulator.TurtleBot3Emulator", Emulator)
    report = tmp_path / "reports" / "emulator.json"
    args = ["turtlebot3-emulator", "--scenario", "paper-static", "--duration", "1", "--report", str(report)]
    assert main(args + ["--drop-beams", "0.25", "--drop-scans", "0.5"]) == 0
    assert seen == {"beam_drop": 0.25, "scan_drop": 0.5, "duration": 1.0, "closed": True}
    assert strict_loads(report.read_text())["final_pose"] == [None, 0.0, None]


def test_hil_prints_strict_json(tmp_path, capsys, monkeypatch):
    summary = SimpleNamespace(
        run=SimpleNamespace(reached=True, min_h=math.inf),
        to_json=lambda: {"reached": True, "min_h_static": math.inf, "loop_jitter_ms": {"median": math.nan}},
    )
    monkeypatch.setattr("drake_mpccbf.hardware.hil.run_hil", lambda scenario, out, options: summary)
    assert main(["hil", "--scenario", "paper-static", "--out", str(tmp_path / "hil")]) == 0
    assert strict_loads(capsys.readouterr().out) == {
        "reached": True,
        "min_h_static": None,
        "loop_jitter_ms": {"median": None},
    }


# ------------------------------------------------------------------ bad inputs: one line, exit 2


def test_binary_scenario_file_is_one_line(tmp_path, capsys, no_work):
    path = tmp_path / "scenario.yaml"
    path.write_bytes(b"\x00\xff\xfe\x80binary")
    err = assert_refused(capsys, ["simulate", "--scenario", str(path), "--out", str(tmp_path / "run")], "--scenario")
    assert "cannot be read as text" in err
    assert not (tmp_path / "run").exists()


def test_bad_override_yaml_is_one_line(tmp_path, capsys, no_work):
    args = ["simulate", "--scenario", "paper-static", "--out", str(tmp_path / "run"), "--set", "controller.dt=["]
    assert_refused(capsys, args, "--set", "controller.dt")


def _counterexamples(tmp_path, content) -> str:
    path = tmp_path / "counterexamples.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return str(path)


GOOD = {"scenario": "paper-static", "overrides": [], "state": [0.0, 0.0, 0.0], "margin": 1.0}


@pytest.mark.parametrize(
    "content, extra, needle",
    [
        (None, [], "not found"),
        ("[{", [], "not valid JSON"),
        (b"\xff\xfe\x00", [], "cannot be read as text"),
        ("", [], "is empty"),
        ("[]", [], "no counterexamples"),
        ('{"scenario": "paper-static"}', [], "must hold a list"),
        ("[1, 2]", [], "entry 0 must be a mapping"),
        (json.dumps([{"scenario": "paper-static", "overrides": []}]), [], "key 'state' missing"),
        (json.dumps([{**GOOD, "state": [0.0, 0.0]}]), [], "key 'state'"),
        (json.dumps([{**GOOD, "state": ["a", 0, 0]}]), [], "key 'state'"),
        (json.dumps([{**GOOD, "overrides": "x=1"}]), [], "key 'overrides'"),
        (json.dumps([{**GOOD, "scenario": "no-such-scenario"}]), [], "key 'scenario'"),
        (json.dumps([{**GOOD, "overrides": ["controller.horizon=0"]}]), [], "key 'overrides'"),
        (json.dumps([GOOD]), ["--index", "999"], "--index 999 is out of range"),
        (json.dumps([GOOD, GOOD]), ["--index", "-1"], "--index"),
    ],
)
def test_replay_bad_inputs_are_one_line(tmp_path, capsys, no_work, content, extra, needle):
    path = str(tmp_path / "missing.json") if content is None else _counterexamples(tmp_path, content)
    assert_refused(capsys, ["replay", path, *extra], needle)


def test_replay_of_a_counterexample_with_non_finite_saved_values_prints_strict_json(tmp_path, capsys):
    path = _counterexamples(
        tmp_path,
        '[{"scenario": "paper-static", "overrides": [], "state": [0, 0, 0], "margin": Infinity, "h_next": NaN}]',
    )
    assert main(["replay", path]) == 0
    printed = strict_loads(capsys.readouterr().out)
    assert printed["saved"]["margin"] is None and printed["replayed"]["mode"]


@pytest.mark.parametrize(
    "option, value",
    [
        ("--samples", "0"),
        ("--samples", "-5"),
        ("--samples", "many"),
        ("--rollouts", "-1"),
        ("--rollout-s", "0"),
        ("--rollout-s", "-2"),
        ("--rollout-s", "nan"),
        ("--rollout-s", "inf"),
        ("--stability-samples", "-1"),
        ("--workers", "0"),
        ("--seed", "-1"),
        # sizes that would run for days or exhaust the memory
        ("--samples", "100000000"),
        ("--stability-samples", "100000000"),
        ("--rollouts", "1000000"),
        ("--rollout-s", "1e300"),
        ("--workers", "100000"),
    ],
)
def test_verify_argument_ranges(tmp_path, capsys, no_work, option, value):
    out = tmp_path / "out"
    assert_refused(capsys, ["verify", "--out", str(out), f"{option}={value}"], f"argument {option}")
    assert not out.exists()


@pytest.mark.parametrize(
    "option, value",
    [
        ("--scenarios-per-family", "0"),
        ("--scenarios-per-family", "-3"),
        ("--scenarios-per-family", "1000000"),  # 44 million runs, listed before the first starts
        ("--workers", "0"),
        ("--workers", "100000"),  # as many processes, each with its own copy of the controller
        ("--seed", "-1"),
    ],
)
def test_compare_bad_arguments_write_nothing(tmp_path, capsys, no_work, option, value):
    out = tmp_path / "out"
    assert_refused(capsys, ["compare", "--out", str(out), f"{option}={value}"], f"argument {option}")
    assert not out.exists()  # no empty comparison.csv


def test_compare_unknown_family_and_empty_scheduler(tmp_path, capsys, no_work):
    assert_refused(capsys, ["compare", "--out", str(tmp_path / "c"), "--family", "diagonal"], "--family", "diagonal")
    assert_refused(capsys, ["compare", "--out", str(tmp_path / "c"), "--scheduler", ""], "--scheduler")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize(
    "option, value",
    [
        ("--drop-scans", "1.5"),
        ("--drop-scans", "-0.5"),
        ("--drop-scans", "nan"),
        ("--drop-beams", "1.5"),
        ("--drop-beams", "-0.1"),
        ("--duration", "0"),
        ("--duration", "-1"),
        ("--duration", "nan"),
        ("--nan-odometry-after", "-1"),
        ("--nan-odometry-after", "nan"),
    ],
)
def test_emulator_argument_ranges(capsys, no_work, option, value):
    assert_refused(capsys, ["turtlebot3-emulator", "--scenario", "paper-static", f"{option}={value}"], option)


def test_emulator_report_that_cannot_be_written_is_refused_before_the_run(tmp_path, capsys, no_work):
    (tmp_path / "a-file").write_text("x")
    args = ["turtlebot3-emulator", "--scenario", "paper-static", "--report"]
    assert_refused(capsys, args + [str(tmp_path / "a-file" / "report.json")], "--report", "under a file")
    assert_refused(capsys, args + [str(tmp_path)], "--report", "is a folder")
    assert_refused(capsys, args + [""], "--report", "empty")


@pytest.mark.parametrize(
    "option, value",
    [
        ("--discovery-timeout", "0"),
        ("--discovery-timeout", "-1"),
        ("--discovery-timeout", "inf"),
        ("--discovery-timeout", "nan"),
        ("--meshcat-port", "0"),
        ("--meshcat-port", "65536"),
        ("--meshcat-port", "-1"),
        ("--meshcat-port", "80"),  # Meshcat refuses the privileged ports
        ("--interface", ""),
        ("--peer", '1.2.3.4"/><x'),
    ],
)
def test_hil_argument_ranges(tmp_path, capsys, no_work, option, value):
    out = tmp_path / "out"
    assert_refused(capsys, ["hil", "--scenario", "paper-static", "--out", str(out), f"{option}={value}"], option)
    assert not out.exists()


def test_bad_ros_domain_id_is_refused_before_the_run(tmp_path, capsys, no_work, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "999")
    assert_refused(capsys, ["hil", "--scenario", "paper-static", "--out", str(tmp_path / "h")], "ROS_DOMAIN_ID")


def test_argparse_errors_are_one_line_without_usage(capsys):
    assert_refused(capsys, ["simulate", "--out", "x"], "drake-mpccbf simulate: error:", "--scenario")
    assert_refused(capsys, ["no-such-command"], "drake-mpccbf: error:")
    assert_refused(capsys, ["compare", "--out", "x", "--perception", "sonar"], "--perception")


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (["controller.response.latency_s=0.2"], "'controller.response.latency_s' must be in [0, controller.dt"),
        (
            ["robot_profile=burger", "robot.wheel_speed_max=.inf"],  # the Burger planned in the ideal box
            "'robot.wheel_speed_max' must be at most the motors' 0.2097 m/s",
        ),
    ],
)
def test_a_response_model_the_controller_cannot_keep_is_refused(tmp_path, capsys, overrides, needle):
    argv = ["simulate", "--scenario", "paper-static", "--out", str(tmp_path / "run")]
    for override in overrides:
        argv += ["--set", override]
    assert_refused(capsys, argv, needle)
    assert not (tmp_path / "run").exists()


def test_compare_checks_its_overrides_with_every_controller_it_runs(tmp_path, capsys):
    # No kernel tables for a 0.3 m/s robot: valid for the distance barrier the overrides name, not for the
    # viability controller's runs, refused before any run starts rather than failing in the workers after the
    # distance runs have taken their time.
    argv = ["compare", "--out", str(tmp_path / "c"), "--controller", "mpc_cbf", "--controller", "mpc_cbf_viability"]
    argv += ["--set", "controller.barrier=distance", "--set", "robot.v_max=0.3"]
    assert_refused(capsys, argv, "--controller mpc_cbf_viability", "no viability kernel tables")
    assert not (tmp_path / "c").exists()


# ------------------------------------------------------------------ what a command will reach: checked first


def _free_loopback_port() -> int:
    """A loopback port nothing listens on (bound once, then closed)."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_compare_refuses_a_scheduler_nothing_listens_at_within_seconds(tmp_path, capsys, no_work):
    import time

    address = f"tcp://127.0.0.1:{_free_loopback_port()}"
    out = tmp_path / "c"
    started = time.monotonic()
    argv = ["compare", "--out", str(out), "--scenarios-per-family", "1", "--scheduler", address]
    assert_refused(capsys, argv, "--scheduler", address, "Connection refused")
    assert time.monotonic() - started < 5.0  # the Dask client waited 30 s, then raised a traceback
    assert not out.exists()


def test_compare_refuses_a_port_where_no_dask_scheduler_answers(tmp_path, capsys, no_work):
    import socket
    import time

    with socket.create_server(("127.0.0.1", 0)) as silent:  # accepts (the kernel's backlog), never answers
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        started = time.monotonic()
        argv = ["compare", "--out", str(tmp_path / "c"), "--scheduler", address]
        assert_refused(capsys, argv, "--scheduler", address, "no Dask scheduler answered")
        assert time.monotonic() - started < 8.0  # a Dask client waits for ever here
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("address, needle", [("tcp://h", "tcp://HOST:PORT"), ("ucx://1.2.3.4:5", "protocol 'ucx'")])
def test_compare_refuses_what_is_no_scheduler_address(tmp_path, capsys, no_work, address, needle):
    assert_refused(capsys, ["compare", "--out", str(tmp_path / "c"), "--scheduler", address], "--scheduler", needle)


ROBOT_LINKS = {
    "hil": ["hil", "--scenario", "paper-static", "--discovery-timeout", "1"],
    "turtlebot3-emulator": ["turtlebot3-emulator", "--scenario", "paper-static", "--duration", "1"],
}


@pytest.mark.parametrize("command", list(ROBOT_LINKS))
@pytest.mark.parametrize(
    "network, needles",
    [
        (["--interface", "nosuch0", "--peer", "127.0.0.2"], ["--interface 'nosuch0'", "no such network interface"]),
        (["--peer", "127.0.0.2"], ["--peer needs --interface"]),  # not silently dropped
        (["--interface", "lo", "--peer", "no-such-robot"], ["--peer 'no-such-robot'", "resolves"]),
        (["--interface", "lo", "--peer", "192.168.1.300"], ["--peer '192.168.1.300'"]),
        (["--interface", "lo", "--peer", "127.0.0.1:0"], ["--peer", "port"]),
        (["--interface", "lo", "--peer", "[::1]:7400"], ["--peer", "IPv6"]),  # Cyclone aborted the process
    ],
)
def test_robot_links_check_the_interface_and_peers_before_any_dds(
    loopback_names_only, tmp_path, capsys, no_work, monkeypatch, command, network, needles
):
    extra = ["--out", str(tmp_path / "h")] if command == "hil" else []
    assert_refused(capsys, ROBOT_LINKS[command] + extra + network, *needles)
    assert not (tmp_path / "h").exists()


def test_robot_links_accept_an_interface_and_peers_that_exist(tmp_path, monkeypatch, loopback_names_only):
    hil = ROBOT_LINKS["hil"] + ["--out", str(tmp_path / "h"), "--interface", "lo"]
    assert check_arguments(hil + ["--peer", "127.0.0.1", "--peer", "localhost", "--peer", "127.0.0.1:7400"]) == 0
    assert check_arguments(ROBOT_LINKS["turtlebot3-emulator"] + ["--interface", "lo"]) == 0


def test_hil_with_rclpy_checks_that_it_can_be_imported(tmp_path, capsys, no_work, monkeypatch):
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rclpy" else find_spec(name, *a))
    argv = ["hil", "--scenario", "paper-static", "--out", str(tmp_path / "h"), "--transport", "rclpy"]
    assert_refused(capsys, argv, "--transport rclpy", "not importable")
    assert_refused(capsys, argv + ["--interface", "lo"], "--interface", "--transport rclpy")
    assert not (tmp_path / "h").exists()


@pytest.mark.parametrize("command", ["simulate", "hil"])
def test_a_meshcat_port_in_use_is_refused_before_the_run(tmp_path, capsys, no_work, command):
    import socket

    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = str(taken.getsockname()[1])
        argv = [command, "--scenario", "paper-static", "--out", str(tmp_path / "r"), "--meshcat"]
        argv += ["--meshcat-port", port]
        assert_refused(capsys, argv, f"--meshcat-port {port}", "in use")
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------ fit-plant: the bag is read before the fit


def _bag(path, stamped: bool = False, seconds: float = 3.0):
    """A ROS 2 bag of a turtlebot3 run (simulated): /cmd_vel (TwistStamped if ``stamped``) and /odom."""
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.hardware.bag import BagRecorder
    from drake_mpccbf.hardware.ros2_conversions import odometry_message, twist_message
    from drake_mpccbf.simulation import simulate

    run = simulate(load_scenario("paper-static", overrides=["robot_profile=burger", f"time_limit_s={seconds}"]))
    s, recorder = run.signals, BagRecorder(path, stamped=stamped)
    for k, t in enumerate(s["t"]):
        recorder.write("/odom", odometry_message(s["pose"][k], s["velocity"][k], t), log_time_s=t)
        recorder.write("/cmd_vel", twist_message(s["command"][k], stamped, t), log_time_s=t)
    recorder.close()
    return path


@pytest.fixture(scope="module")
def bag_bytes(tmp_path_factory) -> bytes:
    return _bag(tmp_path_factory.mktemp("bag") / "run.mcap").read_bytes()


def _damaged(data: bytes) -> bytes:
    """``data`` with 16 bytes flipped in the middle of its first chunk of messages."""
    import io

    from mcap.reader import make_reader

    chunk = make_reader(io.BytesIO(data)).get_summary().chunk_indexes[0]
    middle, damaged = chunk.chunk_start_offset + chunk.chunk_length // 2, bytearray(data)
    damaged[middle : middle + 16] = bytes(b ^ 0xFF for b in data[middle : middle + 16])
    return bytes(damaged)


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda data: b"", "is empty"),
        (lambda data: b"hello, not a bag\n", "is not an MCAP file"),
        (lambda data: data[: len(data) // 2], "is truncated"),  # a recording killed before its footer
        (lambda data: data[:-1], "is truncated"),
        (lambda data: data[:8], "is truncated"),  # the magic bytes alone
        (_damaged, "cannot be read as a ROS 2 bag"),  # a chunk that fails its CRC
    ],
)
def test_fit_plant_refuses_a_bag_that_is_no_whole_mcap_file(tmp_path, capsys, bag_bytes, make, needle):
    path = tmp_path / "run.mcap"
    path.write_bytes(make(bag_bytes))
    assert_refused(capsys, ["fit-plant", str(path)], "fit-plant: error: bag", str(path), needle)
    assert check_arguments(["fit-plant", str(path)]) == 2  # found by the checks, before the fit
    capsys.readouterr()


def test_fit_plant_refuses_a_folder_and_a_bag_without_the_topics(tmp_path, capsys):
    from drake_mpccbf.hardware.bag import BagRecorder

    assert_refused(capsys, ["fit-plant", str(tmp_path)], "is a folder", ".mcap")
    BagRecorder(tmp_path / "nothing.mcap").close()
    assert_refused(capsys, ["fit-plant", str(tmp_path / "nothing.mcap")], "no /cmd_vel messages")


def test_fit_plant_reads_a_jazzy_bag(tmp_path, capsys, bag_bytes):
    # A TwistStamped /cmd_vel (hil --jazzy) decodes as the bag reader's own class: the fit read .linear of it.
    assert main(["fit-plant", str(_bag(tmp_path / "jazzy.mcap", stamped=True))]) == 0
    jazzy = strict_loads(capsys.readouterr().out)
    (tmp_path / "humble.mcap").write_bytes(bag_bytes)
    assert main(["fit-plant", str(tmp_path / "humble.mcap")]) == 0
    assert jazzy == strict_loads(capsys.readouterr().out)


# ------------------------------------------------------------------ what a run says about itself


@pytest.mark.parametrize("scenario", ["paper-dynamic", "crowded"])
def test_summary_names_the_scenario_that_ran(tmp_path, scenario):
    out = tmp_path / "run"
    args = ["simulate", "--scenario", scenario, "--out", str(out), "--quiet", "--no-figures"]
    main(args + ["--set", "time_limit_s=0.5", "--robot", "burger"])  # odometry, velocity recorded
    assert strict_loads((out / "summary.json").read_text())["scenario"] == scenario  # its name, not a signal


FAST_OBSTACLE = ["--set", "perception=oracle", "--set", "obstacles.0.velocity=[-0.6,-0.6]"]  # tables: to 0.5 m/s


def test_an_obstacle_beyond_the_kernel_tables_is_counted_and_said_once(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["simulate", "--scenario", "paper-dynamic", "--out", str(out), "--quiet", "--no-figures"]
    main(args + FAST_OBSTACLE + ["--set", "time_limit_s=1"])
    summary = strict_loads((out / "summary.json").read_text())
    assert summary["beyond_tables_steps"] == 10 == summary["steps"]  # every decision met it
    lines = [line for line in capsys.readouterr().err.splitlines() if "kernel tables" in line]
    assert len(lines) == 1, lines  # once, not once per place that queries the kernel
    assert lines[0].startswith("drake-mpccbf simulate: warning: paper-dynamic: ") and "at 10 of 10 steps" in lines[0]
    assert ".py" not in lines[0] and "/" not in lines[0].split("m/s")[0]  # no file of the package named


def test_the_warning_hook_takes_showwarnings_arguments(capsys):
    """The warnings module calls ``showwarning`` with six positional arguments, a caller may give four; the
    package's warnings become one line, others pass to the hook that was there before, unchanged."""
    import warnings

    from drake_mpccbf.cli.messages import warnings_as_lines
    from drake_mpccbf.viability.kernel import BeyondTablesWarning

    seen = []
    with warnings.catch_warnings():
        warnings.showwarning = lambda *arguments: seen.append(arguments)
        with warnings_as_lines("simulate"):
            warnings.showwarning("fast\nobstacle", BeyondTablesWarning, "kernel.py", 1, None, None)
            warnings.showwarning("fast obstacle", BeyondTablesWarning, "kernel.py", 1)
            warnings.showwarning("other", UserWarning, "elsewhere.py", 2, None, "source")
    assert capsys.readouterr().err == "drake-mpccbf simulate: warning: fast obstacle\n" * 2
    assert seen == [("other", UserWarning, "elsewhere.py", 2, None, "source")]


def test_a_run_within_the_kernel_tables_counts_none(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["simulate", "--scenario", "paper-dynamic", "--out", str(out), "--quiet", "--no-figures"]
    main(argv + ["--set", "perception=oracle", "--set", "time_limit_s=1"])
    assert strict_loads((out / "summary.json").read_text())["beyond_tables_steps"] == 0
    assert "warning" not in capsys.readouterr().err


def test_a_reader_that_leaves_early_is_no_error():
    # `drake-mpccbf scenarios | head -1`: the reader closes the pipe after one line.
    import subprocess
    import sys

    process = subprocess.Popen(
        [sys.executable, "-m", "drake_mpccbf.cli", "scenarios"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        bufsize=0,
    )
    process.stdout.read(1)
    process.stdout.close()
    error = process.stderr.read().decode()
    assert process.wait(timeout=60) == 0 and "Traceback" not in error, error


def test_compare_resumes_an_interrupted_campaign_and_refuses_what_it_cannot_resume(tmp_path, capsys):
    import json

    from drake_mpccbf.verification.campaign import run_campaign
    from drake_mpccbf.verification.campaign_results import RunSpec

    out = tmp_path / "c"
    argv = ["compare", "--out", str(out), "--family", "static", "--perception", "oracle", "--controller", "cbf_qp"]
    argv += ["--scenarios-per-family", "2", "--quiet"]
    assert_refused(capsys, argv + ["--resume"], "--resume", "holds no runs.jsonl")
    out.mkdir(exist_ok=True)
    assert_refused(capsys, argv + ["--resume", "--force"], "--resume", "--force")
    other = run_campaign([RunSpec("static", 7, "oracle", "cbf_qp")], workers=1, progress=False)[0]
    (out / "runs.jsonl").write_text(json.dumps(other.to_json()) + "\n")
    assert_refused(capsys, argv + ["--resume"], "holds 1 runs this campaign does not have")
    assert_refused(capsys, argv, "holds a previous run", "runs.jsonl", "--force")  # not resumed unless asked
    first = run_campaign([RunSpec("static", 0, "oracle", "cbf_qp")], workers=1, progress=False)[0]
    (out / "runs.jsonl").write_text(json.dumps({**first.to_json(), "fallback_steps": 999}) + "\n")
    assert main(argv + ["--resume"]) == 0
    assert "2 runs (cbf_qp) on 2 local processes, 1 of them done already (runs.jsonl)" in capsys.readouterr().out
    rows = (out / "comparison.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[1].split(",")[rows[0].split(",").index("fallback_steps")] == "999"
