"""The ``drake-mpccbf`` command line."""

from __future__ import annotations

import argparse
import json
import sys

from drake_mpccbf.scenario import ScenarioError, dump_scenario, load_scenario, shipped_scenarios


def _simulate(args: argparse.Namespace) -> int:
    from drake_mpccbf.simulation import simulate, write_run_folder

    scenario = load_scenario(args.scenario, args.set)
    name = args.scenario
    print(f"simulating {name} (N = {scenario.controller.horizon}, solver {scenario.controller.solver}) ...", flush=True)
    result = simulate(scenario, name=name, progress=not args.quiet)
    out = write_run_folder(result, args.out, figures=not args.no_figures)
    s = result.summary
    print(json.dumps(s, indent=2))
    print(f"run folder: {out}")
    return 0 if s["reached"] and (s["min_h"] is None or s["min_h"] >= 0) else 1


def _scenarios(args: argparse.Namespace) -> int:
    for name in shipped_scenarios():
        print(f"{name:24s} {load_scenario(name).description}")
    return 0


def _show_scenario(args: argparse.Namespace) -> int:
    sys.stdout.write(dump_scenario(load_scenario(args.scenario, args.set)))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    parser = argparse.ArgumentParser(prog="drake-mpccbf", description="MPC-CBF navigation of a TurtleBot3 in Drake.")
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("simulate", help="simulate a scenario and write a run folder")
    run.add_argument("--scenario", required=True, help="a shipped scenario name or a YAML path")
    run.add_argument("--out", required=True, help="run folder to write")
    run.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. controller.horizon=20"
    )
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.set_defaults(func=_simulate)

    listing = commands.add_parser("scenarios", help="list the shipped scenarios")
    listing.set_defaults(func=_scenarios)

    show = commands.add_parser("show-scenario", help="print the full YAML of a scenario")
    show.add_argument("scenario", help="a shipped scenario name or a YAML path")
    show.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    show.set_defaults(func=_show_scenario)

    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as error:
        print(f"drake-mpccbf: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
