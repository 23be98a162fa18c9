import json

import numpy as np
import yaml

from drake_mpccbf.cli import main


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
