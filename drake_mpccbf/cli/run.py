"""The verbs of one run and its scenario: ``simulate``, ``scenarios`` and ``show-scenario``."""

from __future__ import annotations

import argparse
import sys

from drake_mpccbf.cli.arguments import add_force_option, add_scenario_overrides, single_line
from drake_mpccbf.cli.checks import Work, load_checked_scenario, require_extra
from drake_mpccbf.cli.live_view import add_live_view_options, check_meshcat_port, start_meshcat
from drake_mpccbf.config.loading import load_scenario, shipped_scenarios
from drake_mpccbf.config.parameters import commented_scenario
from drake_mpccbf.runs.folder import RUN_ARTEFACTS, prepare_output_folder, to_strict_json


def add_simulate(verbs: argparse._SubParsersAction) -> None:
    """``simulate``: a scenario's run, written to a run folder."""
    run = verbs.add_parser("simulate", help="simulate a scenario and write a run folder")
    run.add_argument("--scenario", required=True, type=single_line, help="a shipped scenario name or a YAML path")
    run.add_argument("--out", required=True, help="run folder to write")
    add_scenario_overrides(run)
    run.add_argument(
        "--no-figures", action="store_true", help="skip the figures, animation, replay and report (data only)"
    )
    run.add_argument("--bag", action="store_true", help="also write run.mcap, a ROS 2 bag on the simulated clock")
    add_force_option(run)
    add_live_view_options(run)
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.set_defaults(prepare=prepare_simulate)


def prepare_simulate(args: argparse.Namespace) -> Work:
    """Checks ``simulate``'s arguments and prepares its run folder; returns the run."""
    scenario = load_checked_scenario(args.scenario, args.set)
    if args.bag:
        require_extra("hardware", "--bag")
    check_meshcat_port(args)
    out = prepare_output_folder(args.out, RUN_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.runs.folder import write_run_folder
        from drake_mpccbf.simulation import simulate

        name = args.scenario
        print(
            f"simulating {name} (N = {scenario.controller.horizon}, solver {scenario.controller.solver}) ...",
            flush=True,
        )
        meshcat = start_meshcat(args)
        result = simulate(scenario, name=name, progress=not args.quiet, meshcat=meshcat)
        write_run_folder(result, out, figures=not args.no_figures)
        if args.bag:
            from drake_mpccbf.hardware.bag import write_run_bag

            write_run_bag(result, out / "run.mcap")
        s = result.summary
        print(to_strict_json(s.to_json(), indent=2))
        print(f"run folder: {out}")
        return 0 if s.arrived and (s.min_h is None or s.min_h >= 0) else 1

    return work


def add_scenarios(verbs: argparse._SubParsersAction) -> None:
    """``scenarios``: the shipped scenarios, one a line."""
    listing = verbs.add_parser("scenarios", help="list the shipped scenarios")
    listing.set_defaults(prepare=prepare_scenarios)


def prepare_scenarios(args: argparse.Namespace) -> Work:
    """``scenarios`` has nothing to check; returns the listing."""

    def work() -> int:
        for name in shipped_scenarios():
            print(f"{name:24s} {load_scenario(name).description}")
        return 0

    return work


def add_show_scenario(verbs: argparse._SubParsersAction) -> None:
    """``show-scenario``: a scenario's full YAML, each key explained."""
    show = verbs.add_parser("show-scenario", help="print the full YAML of a scenario, each key explained")
    show.add_argument("scenario", type=single_line, help="a shipped scenario name or a YAML path")
    add_scenario_overrides(show)
    show.set_defaults(prepare=prepare_show_scenario)


def prepare_show_scenario(args: argparse.Namespace) -> Work:
    """Loads and checks ``show-scenario``'s scenario; returns its printing."""
    scenario = load_checked_scenario(args.scenario, args.set, label="scenario")

    def work() -> int:
        sys.stdout.write(commented_scenario(scenario))
        return 0

    return work
