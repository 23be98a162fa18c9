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
    meshcat = _meshcat(args)
    result = simulate(scenario, name=name, progress=not args.quiet, meshcat=meshcat)
    out = write_run_folder(result, args.out, figures=not args.no_figures)
    if args.bag:
        from drake_mpccbf.hardware.bag import write_run_bag

        write_run_bag(result, out / "run.mcap")
    s = result.summary
    print(json.dumps(s, indent=2))
    print(f"run folder: {out}")
    return 0 if s["reached"] and (s["min_h"] is None or s["min_h"] >= 0) else 1


def _meshcat(args: argparse.Namespace):
    """A Meshcat server on localhost when ``--meshcat`` is given (else None)."""
    if not args.meshcat:
        return None
    from pydrake.geometry import Meshcat, MeshcatParams

    meshcat = Meshcat(MeshcatParams(host="localhost", port=args.meshcat_port))
    print(f"live view: open {meshcat.web_url()} (the run is paced to wall-clock time)", flush=True)
    return meshcat


def _verify(args: argparse.Namespace) -> int:
    from drake_mpccbf.verification.invariance import verify_configuration, write_invariance_report

    configurations = []
    for name in args.scenario or ["paper-static", "paper-dynamic"]:
        configurations.append(
            verify_configuration(
                name, args.set, args.samples, args.rollouts, args.rollout_s, args.seed, args.workers,
                progress=not args.quiet, stability_samples=args.stability_samples,
            )
        )  # fmt: skip
        c = configurations[-1]
        print(
            f"{name}: {c['samples']} samples, {c['feasible']} feasible, {c['fallbacks']} fallbacks, "
            f"{c['violations']} violations ({c['violations_when_feasible']} when feasible), "
            f"95% upper bound {c['violation_upper_bound_95']:.2e}; closed loop: {c['closed_loop']['rollouts']} "
            f"rollouts, {c['closed_loop']['violations']} violations",
            flush=True,
        )
    out = write_invariance_report(configurations, args.out)
    print(f"report: {out / 'invariance.json'}")
    print(f"replay a counterexample: drake-mpccbf replay {out / 'counterexamples.json'} --index 0")
    return 0 if all(c["violations_when_feasible"] == 0 for c in configurations) else 1


def _dds_config(args: argparse.Namespace) -> str | None:
    from drake_mpccbf.hardware.dds import loopback_config, network_config

    if args.interface == "lo" and not args.peer:
        return loopback_config()
    if args.interface:
        return network_config(args.interface, args.peer)
    return None  # CYCLONEDDS_URI, or Cyclone's default


def _emulator(args: argparse.Namespace) -> int:
    from drake_mpccbf.hardware.dds import Ros2Participant
    from drake_mpccbf.hardware.emulator import TurtleBot3Emulator

    scenario = load_scenario(args.scenario, args.set)
    participant = Ros2Participant(_dds_config(args))
    robot = TurtleBot3Emulator(scenario, participant, args.jazzy, args.drop_scans, args.nan_odometry_after)
    kind = "TwistStamped (Jazzy)" if args.jazzy else "Twist (Humble)"
    print(f"TurtleBot3 emulator on ROS_DOMAIN_ID {participant.domain_id}: /cmd_vel {kind}, /odom, /scan", flush=True)
    robot.run(args.duration)
    report = robot.report()
    if args.report:
        open(args.report, "w").write(json.dumps(report, indent=2) + "\n")
    print(f"emulator stopped: {report['commands_received']} commands received, last {report['last_command']}")
    return 0


def _hil(args: argparse.Namespace) -> int:
    from drake_mpccbf.hardware.hil import HilError, HilOptions, run_hil

    scenario = load_scenario(args.scenario, args.set)
    options = HilOptions(
        stamped=args.jazzy,
        dds_config=_dds_config(args),
        discovery_timeout_s=args.discovery_timeout,
        meshcat=_meshcat(args),
        transport=args.transport,
    )
    try:
        s = run_hil(scenario, args.out, options)
    except HilError as error:
        print(f"drake-mpccbf hil: {error}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as stop:
        print(f"drake-mpccbf hil: {stop}", file=sys.stderr)
        return 130
    print(json.dumps(s, indent=2))
    return 0 if s["reached"] and (s["min_h_static"] is None or s["min_h_static"] >= 0) else 1


def _replay(args: argparse.Namespace) -> int:
    from drake_mpccbf.verification.invariance import replay

    counterexample = json.loads(open(args.counterexamples).read())[args.index]
    result = replay(counterexample)
    print(
        json.dumps({"saved": counterexample, "replayed": {**result.__dict__, "violation": result.violation}}, indent=2)
    )
    return 0


def _compare(args: argparse.Namespace) -> int:
    from drake_mpccbf.verification.campaign import campaign_specs, run_campaign, write_comparison

    families = args.family or _all_families()
    specs = campaign_specs(args.scenarios_per_family, families, args.perception, seed=args.seed)
    print(f"{len(specs)} runs ({len(specs) // 2} scenarios x 2 controllers) on "
          f"{args.scheduler or f'{args.workers} local processes'}", flush=True)  # fmt: skip
    rows = run_campaign(specs, args.workers, args.scheduler, progress=not args.quiet)
    out = write_comparison(rows, args.out)
    print((out / "comparison.md").read_text())
    return 0


def _all_families() -> list[str]:
    from drake_mpccbf.verification.campaign import FAMILIES

    return list(FAMILIES)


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
    run.add_argument(
        "--no-figures", action="store_true", help="skip the figures, animation, replay and report (data only)"
    )
    run.add_argument("--bag", action="store_true", help="also write run.mcap, a ROS 2 bag on the simulated clock")

    def live_view(command: argparse.ArgumentParser) -> None:
        command.add_argument("--meshcat", action="store_true", help="draw the run live in Meshcat on localhost")
        command.add_argument(
            "--meshcat-port", type=int, default=None, help="Meshcat's port (default: first free from 7000)"
        )

    live_view(run)
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.set_defaults(func=_simulate)

    verify = commands.add_parser("verify", help="sample-check forward invariance; writes invariance.json")
    verify.add_argument("--scenario", action="append", help="obstacle configurations (default: both paper scenarios)")
    verify.add_argument("--out", required=True, help="output folder")
    verify.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    verify.add_argument("--samples", type=int, default=10_000, help="one-step samples per configuration")
    verify.add_argument("--rollouts", type=int, default=200, help="closed-loop rollouts per configuration")
    verify.add_argument("--rollout-s", type=float, default=10.0, help="duration of each rollout [s]")
    verify.add_argument("--stability-samples", type=int, default=1000, help="samples of the cost-decrease check")
    verify.add_argument("--seed", type=int, default=0)
    verify.add_argument("--workers", type=int, default=2)
    verify.add_argument("--quiet", action="store_true")
    verify.set_defaults(func=_verify)

    compare = commands.add_parser("compare", help="MPC-CBF vs CBF-QP on random scenario families")
    compare.add_argument("--out", required=True, help="output folder (comparison.csv, comparison.md, figures)")
    compare.add_argument("--scenarios-per-family", type=int, default=125, help="per family and perception mode")
    compare.add_argument("--family", action="append", help="static, crossing, head_on, fast (default: all)")
    compare.add_argument(
        "--perception", nargs="+", default=["oracle", "lidar"], choices=["oracle", "lidar"], help="perception modes"
    )
    compare.add_argument("--seed", type=int, default=0)
    compare.add_argument("--workers", type=int, default=2, help="local processes")
    compare.add_argument("--scheduler", help="a Dask scheduler address (tcp://host:port); runs there instead")
    compare.add_argument("--quiet", action="store_true")
    compare.set_defaults(func=_compare)

    again = commands.add_parser("replay", help="re-run the one-step check of a saved counterexample")
    again.add_argument("counterexamples", help="a counterexamples.json written by verify")
    again.add_argument("--index", type=int, default=0)
    again.set_defaults(func=_replay)

    listing = commands.add_parser("scenarios", help="list the shipped scenarios")
    listing.set_defaults(func=_scenarios)

    show = commands.add_parser("show-scenario", help="print the full YAML of a scenario")
    show.add_argument("scenario", help="a shipped scenario name or a YAML path")
    show.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    show.set_defaults(func=_show_scenario)

    def robot_link(command: argparse.ArgumentParser) -> None:
        command.add_argument("--scenario", required=True, help="a shipped scenario name or a YAML path")
        command.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
        command.add_argument("--jazzy", action="store_true", help="/cmd_vel is TwistStamped (ROS 2 Jazzy)")
        command.add_argument("--interface", help="network interface for DDS (lo: loopback only); default: Cyclone's")
        command.add_argument("--peer", action="append", default=[], help="unicast DDS peer address (repeatable)")

    hil = commands.add_parser("hil", help="run the controller against a TurtleBot3 (real or emulated) over ROS 2")
    robot_link(hil)
    hil.add_argument("--out", required=True, help="run folder (run.mcap, summary.json)")
    hil.add_argument("--discovery-timeout", type=float, default=15.0, help="[s] to wait for the robot")
    hil.add_argument(
        "--transport",
        choices=["cyclonedds", "rclpy"],
        default="cyclonedds",
        help="rclpy: a ROS 2 install's (untested here)",
    )
    live_view(hil)
    hil.set_defaults(func=_hil)

    emulator = commands.add_parser("turtlebot3-emulator", help="a TurtleBot3 Burger on ROS 2 DDS, for HIL runs")
    robot_link(emulator)
    emulator.add_argument("--duration", type=float, default=float("inf"), help="[s] (default: until SIGTERM)")
    emulator.add_argument("--drop-scans", type=float, default=0.0, help="probability that a sweep is not sent")
    emulator.add_argument("--nan-odometry-after", type=float, default=float("inf"), help="[s] then /odom is NaN")
    emulator.add_argument("--report", help="write what the robot received to this JSON file at exit")
    emulator.set_defaults(func=_emulator)

    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as error:
        print(f"drake-mpccbf: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
