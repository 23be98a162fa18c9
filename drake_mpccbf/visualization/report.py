"""One-page HTML reports: of a run folder, and of a comparison campaign."""

from __future__ import annotations

import html
from pathlib import Path

from drake_mpccbf.run_values import RunSummary

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
.figures img { max-width: 49%; margin: 0.2em 0; } .bad { color: #b00; font-weight: bold; }
.note { color: #8a5a00; }
"""


def _page(title: str, body: str) -> str:
    return (
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>\n{body}\n</body></html>\n"
    )


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return html.escape(str(value))


def _table(rows: list[dict]) -> str:
    if not rows:
        return "<p>(no rows)</p>"
    head = "".join(f"<th>{html.escape(k)}</th>" for k in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row.values()) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _flatten(summary: dict, prefix: str = "") -> list[dict]:
    rows = []
    for key, value in summary.items():
        if isinstance(value, dict):
            rows += _flatten(value, f"{prefix}{key}.")
        else:
            rows.append({"quantity": f"{prefix}{key}", "value": value})
    return rows


def write_run_report(summary: RunSummary, out_dir: Path | str) -> Path:
    """report.html in a run folder: the verdict, the summary table, the animation, the figures, the replay link."""
    out = Path(out_dir)
    safe = summary.min_h is None or summary.min_h >= 0
    reached = (
        f"reached the goal in {summary.time_to_goal_s:.1f} s"
        if summary.reached
        else f"<span class=bad>did not reach the goal: {html.escape(summary.stop_reason)}</span>"
    )
    touched = " <span class=bad>The robot's footprint touched an obstacle.</span>" if summary.collided else ""
    blind = f", {summary.blind_steps} blind" if summary.blind_steps else ""
    warning = summary.sensor.warning if summary.sensor is not None else ""
    study = (
        ", <span class=bad>a mismatch study</span> (the controller models another robot)"
        if summary.mismatch_study
        else ""
    )
    verdict = (
        f"<p>Robot: {html.escape(summary.robot_profile)} ({html.escape(summary.plant)} plant){study}.</p>"
        f"<p>{reached}; "
        f"{'h &ge; 0 throughout' if safe else '<span class=bad>entered a keep-out circle</span>'}; "
        f"{summary.fallback_steps} fallback steps{blind}.{touched}</p>"
        + (f"<p class=note>Sensor health: {html.escape(warning)}</p>" if warning else "")
    )
    parts = [verdict]
    if (out / "replay.html").exists():
        parts.append("<p><a href='replay.html'>Open the 3-D replay</a> (Meshcat, works offline).</p>")
    if (out / "animation.gif").exists():
        parts.append("<p><img src='animation.gif' alt='animation of the run'></p>")
    parts.append("<h2>Summary</h2>" + _table(_flatten(summary.to_json())))
    figures = [p.name for p in sorted(out.glob("*.png"))]
    if figures:
        parts.append(
            "<h2>Figures</h2><div class=figures>" + "".join(f"<img src='{f}' alt='{f}'>" for f in figures) + "</div>"
        )
    parts.append(
        "<p>Files: summary.json, signals.npz (every logged signal), scenario.yaml (re-run with "
        "<code>drake-mpccbf simulate --scenario scenario.yaml</code>).</p>"
    )
    path = out / "report.html"
    path.write_text(_page(f"Run {summary.scenario or out.name}", "\n".join(parts)))
    return path


def write_campaign_report(table: list[dict], runs: int, out_dir: Path | str) -> Path:
    """report.html in a compare folder: the per-family table and the figures."""
    out = Path(out_dir)
    figures = [p.name for p in sorted(out.glob("*.png"))]
    body = (
        f"<p>{runs} runs; every run's row is in <a href='comparison.csv'>comparison.csv</a>, "
        "definitions in <a href='comparison.md'>comparison.md</a>.</p>"
        + _table(table)
        + "<div class=figures>"
        + "".join(f"<img src='{f}' alt='{f}'>" for f in figures)
        + "</div>"
    )
    path = out / "report.html"
    path.write_text(_page("MPC-CBF vs CBF-QP", body))
    return path
