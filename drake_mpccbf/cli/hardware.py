"""The verbs of the ROS 2 link to a TurtleBot3: ``hil``, ``turtlebot3-emulator`` and ``fit-plant``, with the
checks of what the link reaches (the DDS domain, the network interface, the peers)."""

from __future__ import annotations

import argparse
import dataclasses as dc
import importlib.util
import ipaddress
import socket
import sys

from drake_mpccbf.cli.arguments import (
    add_force_option,
    add_scenario_overrides,
    dds_name,
    non_negative_float,
    positive_float,
    probability,
    single_line,
)
from drake_mpccbf.cli.checks import Work, load_checked_scenario, require_extra
from drake_mpccbf.cli.live_view import add_live_view_options, check_meshcat_port, start_meshcat
from drake_mpccbf.cli.messages import UsageError, fail
from drake_mpccbf.runs.folder import (
    HIL_ARTEFACTS,
    prepare_output_file,
    prepare_output_folder,
    to_strict_json,
    write_json,
)

# ---------------------------------------------------------------- the ROS 2 link: options and what they reach


def _add_robot_link_options(command: argparse.ArgumentParser) -> None:
    command.add_argument("--scenario", required=True, type=single_line, help="a shipped scenario name or a YAML path")
    add_scenario_overrides(command, robot="burger")  # a robot on the wire: the Burger unless told
    command.add_argument("--jazzy", action="store_true", help="/cmd_vel is TwistStamped (ROS 2 Jazzy)")
    command.add_argument(
        "--interface", type=dds_name, help="network interface for DDS (lo: loopback only); default: Cyclone's"
    )
    command.add_argument(
        "--peer", action="append", default=[], type=dds_name, help="unicast DDS peer address (repeatable)"
    )


def _check_domain_id() -> None:
    from drake_mpccbf.hardware.dds import domain_id

    try:
        domain_id()
    except ValueError as error:
        raise UsageError(f"environment: {error}") from error


def _check_interface(name: str) -> None:
    """UsageError naming --interface unless ``name`` is a network interface of this machine."""
    try:
        socket.if_nametoindex(name)
    except (OSError, ValueError, UnicodeError):
        names = ", ".join(sorted(n for _, n in socket.if_nameindex()))
        raise UsageError(f"--interface {name!r}: no such network interface on this machine ({names})") from None


def _check_peer(text: str) -> None:
    """UsageError naming --peer unless ``text`` is an IPv4 address or a name this machine resolves to one, with
    an optional :PORT, as Cyclone's Peer address takes it. The configuration ``--interface`` writes is IPv4 (udp):
    Cyclone aborts the process on an IPv6 peer there."""
    host, _, port = text.partition(":") if text.count(":") == 1 else (text, "", "")
    if ":" in host or host.startswith("["):
        raise UsageError(f"--peer {text!r}: an IPv6 address; DDS over --interface runs on IPv4: give an IPv4 address")
    if text.endswith(":") or (port and not (port.isdigit() and 0 < int(port) < 65536)):
        raise UsageError(f"--peer {text!r}: the port must be in 1..65535")
    try:
        ipaddress.IPv4Address(host)
        return
    except ValueError:
        pass
    try:
        socket.getaddrinfo(host, None, socket.AF_INET)
    except (OSError, UnicodeError, ValueError) as error:
        reason = getattr(error, "strerror", None) or str(error)
        raise UsageError(f"--peer {text!r}: not an IPv4 address, nor a name this machine resolves ({reason})") from None


def _dds_config(args: argparse.Namespace) -> str | None:
    """Cyclone's XML configuration for ``--interface`` and ``--peer``, checked; None: CYCLONEDDS_URI or Cyclone's
    default."""
    from drake_mpccbf.hardware.dds import loopback_config, network_config

    if args.peer and not args.interface:
        raise UsageError("--peer needs --interface: the network interface to reach the peers on")
    if args.interface:
        _check_interface(args.interface)
    for peer in args.peer:
        _check_peer(peer)
    if args.interface == "lo" and not args.peer:
        return loopback_config()
    if args.interface:
        return network_config(args.interface, args.peer)
    return None


# ---------------------------------------------------------------- the verbs


def add_fit_plant(verbs: argparse._SubParsersAction) -> None:
    """``fit-plant``: the plant's latency and wheel lag, fitted to a recorded run."""
    fit = verbs.add_parser(
        "fit-plant", help="fit plant.command_latency_s and plant.wheel_lag_s to a recorded run (/cmd_vel, /odom)"
    )
    fit.add_argument("bag", help="a run.mcap (hil, or a real robot's ros2 bag in MCAP)")
    fit.add_argument(
        "--scenario", type=single_line, default="paper-static", help="whose plant.over_limit and velocity_limit apply"
    )
    add_scenario_overrides(fit, robot="burger")
    fit.set_defaults(prepare=prepare_fit_plant)


def prepare_fit_plant(args: argparse.Namespace) -> Work:
    """Checks the scenario and reads the bag; returns the fit."""
    require_extra("hardware", "fit-plant")
    from drake_mpccbf.hardware.bag import BagError
    from drake_mpccbf.hardware.plant_fit import PlantFitError, fit_recorded_run, read_recorded_run

    scenario = load_checked_scenario(args.scenario, args.set)
    try:
        recorded = read_recorded_run(args.bag)
    except (BagError, PlantFitError) as error:
        raise UsageError(f"bag {error}") from error

    def work() -> int:
        try:
            fit = fit_recorded_run(recorded, scenario.plant)
        except PlantFitError as error:
            return fail("fit-plant", f"bag {args.bag!r}: {error}")
        print(to_strict_json({**dc.asdict(fit), "set": " ".join(f"--set {o}" for o in fit.overrides())}, indent=2))
        return 0

    return work


def add_hil(verbs: argparse._SubParsersAction) -> None:
    """``hil``: the controller in the loop with a TurtleBot3 over ROS 2."""
    hil = verbs.add_parser("hil", help="run the controller against a TurtleBot3 (real or emulated) over ROS 2")
    _add_robot_link_options(hil)
    hil.add_argument("--out", required=True, help="run folder (run.mcap, summary.json)")
    hil.add_argument("--discovery-timeout", type=positive_float(), default=15.0, help="[s] to wait for the robot")
    hil.add_argument(
        "--transport",
        choices=["cyclonedds", "rclpy"],
        default="cyclonedds",
        help="rclpy: a ROS 2 install's (untested here)",
    )
    add_live_view_options(hil)
    add_force_option(hil)
    hil.set_defaults(prepare=prepare_hil)


def prepare_hil(args: argparse.Namespace) -> Work:
    """Checks the scenario, the transport and what the link reaches; prepares the run folder; returns the run."""
    require_extra("hardware", "hil")
    scenario = load_checked_scenario(args.scenario, args.set)
    _check_domain_id()
    if args.transport == "rclpy":
        if args.interface or args.peer:
            raise UsageError("--interface and --peer set up Cyclone DDS: with --transport rclpy, ROS 2's RMW does")
        if importlib.util.find_spec("rclpy") is None:
            raise UsageError(
                "--transport rclpy: rclpy is not importable: source ROS 2 (e.g. /opt/ros/jazzy/setup.bash) or use "
                "the default transport, cyclonedds"
            )
    config = _dds_config(args)
    check_meshcat_port(args)
    out = prepare_output_folder(args.out, HIL_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.hardware.hil import HilError, HilOptions, run_hil

        options = HilOptions(
            stamped=args.jazzy,
            dds_config=config,
            discovery_timeout_s=args.discovery_timeout,
            meshcat=start_meshcat(args),
            transport=args.transport,
        )
        try:
            s = run_hil(scenario, out, options=options)
        except HilError as error:
            print(f"drake-mpccbf hil: {error}", file=sys.stderr)
            return 3
        except KeyboardInterrupt as stop:
            print(f"drake-mpccbf hil: {stop}", file=sys.stderr)
            return 130
        print(to_strict_json(s.to_json(), indent=2))
        return 0 if s.run.reached and (s.run.min_h is None or s.run.min_h >= 0) else 1

    return work


def add_emulator(verbs: argparse._SubParsersAction) -> None:
    """``turtlebot3-emulator``: a simulated TurtleBot3 Burger on ROS 2 DDS, for ``hil``."""
    emulator = verbs.add_parser("turtlebot3-emulator", help="a TurtleBot3 Burger on ROS 2 DDS, for HIL runs")
    _add_robot_link_options(emulator)
    emulator.add_argument(
        "--duration", type=positive_float(finite=False), default=float("inf"), help="[s] (default: until SIGTERM)"
    )
    emulator.add_argument("--drop-scans", type=probability, default=0.0, help="probability that a sweep is not sent")
    emulator.add_argument(
        "--drop-beams",
        type=probability,
        default=0.0,
        help="probability that a beam with a hit reads NaN (per-beam dropout)",
    )
    emulator.add_argument(
        "--nan-odometry-after",
        type=non_negative_float(finite=False),
        default=float("inf"),
        help="[s] then /odom is NaN",
    )
    emulator.add_argument("--report", help="write what the robot received to this JSON file at exit")
    emulator.set_defaults(prepare=prepare_emulator)


def prepare_emulator(args: argparse.Namespace) -> Work:
    """Checks the scenario, what the link reaches and the ``--report`` path; returns the emulator's run."""
    require_extra("hardware", "turtlebot3-emulator")
    scenario = load_checked_scenario(args.scenario, args.set)
    _check_domain_id()
    config = _dds_config(args)
    report_path = prepare_output_file(args.report, "--report") if args.report is not None else None

    def work() -> int:
        from drake_mpccbf.hardware.dds import Ros2Participant
        from drake_mpccbf.hardware.emulator import TurtleBot3Emulator

        participant = Ros2Participant(config=config)
        robot = TurtleBot3Emulator(
            scenario,
            participant,
            stamped=args.jazzy,
            scan_drop=args.drop_scans,
            nan_odometry_after_s=args.nan_odometry_after,
            beam_drop=args.drop_beams,
        )
        kind = "TwistStamped (Jazzy)" if args.jazzy else "Twist (Humble)"
        print(
            f"TurtleBot3 emulator on ROS_DOMAIN_ID {participant.domain_id}: /cmd_vel {kind}, /odom, /scan", flush=True
        )
        try:
            robot.run(duration_s=args.duration)
        finally:
            participant.close()
        report = robot.report()
        if report_path is not None:
            write_json(report_path, report)
        print(f"emulator stopped: {report['commands_received']} commands received, last {report['last_command']}")
        return 0

    return work
