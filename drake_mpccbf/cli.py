"""The ``drake-mpccbf`` command line.

Each command runs in two steps. Its ``prepare`` step checks the arguments, loads the inputs (scenarios, a
counterexamples file, a bag), checks what the work will reach (a Dask scheduler, a network interface and peers,
a port) and prepares the output folder (see ``runs.folder.prepare_output_folder``), and returns the work; only
then does the work start. A problem found by argument parsing or by ``prepare`` exits 2 with
one line on stderr that names the option (``drake-mpccbf COMMAND: error: ...``), never a traceback.
``check_arguments`` (``main(argv, dry_run=True)``) stops after the prepare step.

Over 500 lines: the parser of the twelve verbs and each verb's prepare step sit in one module so that every
refusal a verb can give reads beside the option it names.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses as dc
import importlib.util
import ipaddress
import math
import os
import socket
import sys
import warnings
from collections.abc import Callable, Iterator

import numpy as np
import yaml

from drake_mpccbf.config.loading import load_scenario, parse_scenario, scenario_text, shipped_scenarios
from drake_mpccbf.config.parameters import commented_scenario
from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.config.validation import validate_scenario
from drake_mpccbf.errors import ScenarioError
from drake_mpccbf.runs.folder import (
    COMPARE_ARTEFACTS,
    HIL_ARTEFACTS,
    KERNEL_ARTEFACTS,
    RUN_ARTEFACTS,
    VERIFY_ARTEFACTS,
    OutputFolderError,
    prepare_output_file,
    prepare_output_folder,
    to_strict_json,
    write_json,
)

PROG = "drake-mpccbf"
Work = Callable[[], int]
# Bounds on the sizes a command is asked for: past them a run would take days or exhaust the machine's memory
# (verify keeps every sample's result: ~1 KB each; a campaign's list of runs is made before the first starts).
MAX_SAMPLES = 10_000_000
MAX_ROLLOUTS = 100_000
MAX_ROLLOUT_S = 3600.0  # [s] of simulated time per rollout
MAX_SCENARIOS_PER_FAMILY = 10_000
WORKERS_PER_CPU = 4  # local processes beyond this many per CPU only share the CPUs, each with its own memory

# What loading a user's scenario text and overrides can raise besides ScenarioError (YAML the schema check
# does not catch, pydrake's typed loader): all of it is a problem of that input.
# The optional extras (pyproject.toml) and the modules each brings; a verb that needs one checks for it first.
EXTRAS = {
    "hardware": ("cyclonedds", "mcap", "mcap_ros2"),  # hil, turtlebot3-emulator, fit-plant, simulate --bag
    "cluster": ("distributed",),  # compare --scheduler (Dask)
    "kernels": ("hj_reachability", "jax"),  # kernels (the JAX level-set solve)
}
_SCENARIO_PROBLEMS = (ScenarioError, yaml.YAMLError, ValueError, TypeError, RuntimeError, RecursionError)


class UsageError(ValueError):
    """A bad argument or input found before the work starts; the message names the option or key."""


def one_line(text: str) -> str:
    """``text`` on one line (line breaks of every kind, as str.splitlines sees them, become spaces)."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


class _Parser(argparse.ArgumentParser):
    """Errors as one line, ``PROG COMMAND: error: MESSAGE``, and exit code 2 (no usage block)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")


# ---------------------------------------------------------------- argument types (range checks)


def _int_at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    def parse(text: str) -> int:
        span = f">= {low}" if high is None else f"in {low}..{high}"
        try:
            value = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be {span}, got {value}")
        return value

    return parse


def _float(text: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if math.isnan(value):
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}")
    return value


def _positive_float(finite: bool = True, high: float | None = None) -> Callable[[str], float]:
    def parse(text: str) -> float:
        value = _float(text)
        if not value > 0 or (finite and math.isinf(value)):
            raise argparse.ArgumentTypeError(f"must be {'finite and ' if finite else ''}> 0, got {text!r}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be at most {high:g}, got {text!r}")
        return value

    return parse


def _non_negative_float(finite: bool = True) -> Callable[[str], float]:
    def parse(text: str) -> float:
        value = _float(text)
        if not value >= 0 or (finite and math.isinf(value)):
            raise argparse.ArgumentTypeError(f"must be {'finite and ' if finite else ''}>= 0, got {text!r}")
        return value

    return parse


def _workers(text: str) -> int:
    """Local worker processes: 1 to WORKERS_PER_CPU per CPU this process may use."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    value = _int_at_least(1)(text)
    if value > WORKERS_PER_CPU * cpus:
        raise argparse.ArgumentTypeError(
            f"must be in 1..{WORKERS_PER_CPU * cpus} ({WORKERS_PER_CPU} per CPU; this machine has {cpus}), got {value}"
        )
    return value


def _probability(text: str) -> float:
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text!r}")
    return value


def _text(text: str) -> str:
    """A non-empty string without line breaks or NUL."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    if "\0" in text or len(text.splitlines()) > 1:
        raise argparse.ArgumentTypeError(f"must be one line of text, got {text!r}")
    return text


def _dds_name(text: str) -> str:
    """A network interface name or a peer address, as written into Cyclone's XML configuration."""
    text = _text(text)
    bad = sorted({c for c in text if c in "<>&\"'" or c.isspace()})
    if bad:
        raise argparse.ArgumentTypeError(f"must be an interface name or an address, got {text!r}")
    return text


# ---------------------------------------------------------------- inputs


def _load_scenario(
    name: str, overrides: list[str], label: str = "--scenario", overrides_label: str = "--set", tables: bool = True
):
    """The scenario, or UsageError naming ``label`` (the scenario itself) or ``overrides_label`` (its overrides);
    ``tables``: also checked to have the viability kernel's tables where its barrier needs them."""
    try:
        text = scenario_text(name)
    except (ScenarioError, OSError, ValueError) as error:
        raise UsageError(f"{label}: {error}") from error
    try:
        base = parse_scenario(text)
    except _SCENARIO_PROBLEMS as error:
        raise UsageError(f"{label} {name!r}: {_problem(error)}") from error
    if not overrides:
        return _with_kernel_tables(base, label) if tables else base
    try:
        scenario = parse_scenario(text, overrides=overrides)
    except _SCENARIO_PROBLEMS as error:
        raise UsageError(f"{overrides_label}: {_problem(error)}") from error
    return _with_kernel_tables(scenario, overrides_label) if tables else scenario


def _with_kernel_tables(scenario: Scenario, label: str) -> Scenario:
    """The scenario, checked to have kernel tables if its barrier is the viability kernel's, and a model the
    error bound covers if ``controller.response.bound_error`` asks for one."""
    from drake_mpccbf.control.policy import model_error
    from drake_mpccbf.viability.kernel import KernelTablesMissing, barrier_tables

    try:
        barrier_tables(scenario.controller, scenario.robot)
    except KernelTablesMissing as error:
        raise UsageError(f"{label}: controller.barrier: viability: {error}") from error
    try:
        model_error(scenario)
    except ScenarioError as error:
        raise UsageError(f"{label}: {error}") from error
    return scenario


def _problem(error: BaseException) -> str:
    if isinstance(error, ScenarioError):
        return str(error)
    if isinstance(error, yaml.YAMLError):
        return f"not valid YAML: {error}"
    return f"{type(error).__name__}: {error}"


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
    return None  # CYCLONEDDS_URI, or Cyclone's default


def _check_meshcat_port(args: argparse.Namespace) -> None:
    """UsageError naming --meshcat-port when ``--meshcat`` is to serve on a port that is already taken."""
    if not args.meshcat or args.meshcat_port is None:
        return
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", args.meshcat_port))
        except OSError as error:
            raise UsageError(
                f"--meshcat-port {args.meshcat_port}: cannot serve on it ({error.strerror or error}); "
                "choose another port, or leave it out for the first free one from 7000"
            ) from None


def _meshcat(args: argparse.Namespace):
    """A Meshcat server on localhost when ``--meshcat`` is given (else None)."""
    if not args.meshcat:
        return None
    from pydrake.geometry import Meshcat, MeshcatParams

    meshcat = Meshcat(MeshcatParams(host="localhost", port=args.meshcat_port))
    print(f"live view: open {meshcat.web_url()} (the run is paced to wall-clock time)", flush=True)
    return meshcat


# ---------------------------------------------------------------- commands: prepare (checks), then work


def _require_extra(extra: str, what: str) -> None:
    """Refuse ``what`` before any work when a module of the optional ``extra`` is not installed."""
    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise UsageError(
            f"{what} needs the '{extra}' extra ({missing[0]} is not installed): pip install '.[{extra}]' in a "
            "checkout of drake_mpccbf (the test command's '.[test]' installs every extra)"
        )


def _simulate(args: argparse.Namespace) -> Work:
    scenario = _load_scenario(args.scenario, args.set)
    if args.bag:
        _require_extra("hardware", "--bag")
    _check_meshcat_port(args)
    out = prepare_output_folder(args.out, RUN_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.runs.result import write_run_folder
        from drake_mpccbf.simulation import simulate

        name = args.scenario
        print(
            f"simulating {name} (N = {scenario.controller.horizon}, solver {scenario.controller.solver}) ...",
            flush=True,
        )
        meshcat = _meshcat(args)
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


def _verify(args: argparse.Namespace) -> Work:
    names = args.scenario or ["paper-static", "paper-dynamic"]
    for name in names:
        _load_scenario(name, args.set)
    out = prepare_output_folder(args.out, VERIFY_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.verification.invariance import verify_configuration, write_invariance_report

        reports = []
        for name in names:
            c = verify_configuration(
                name,
                args.set,
                samples=args.samples,
                rollouts=args.rollouts,
                rollout_s=args.rollout_s,
                seed=args.seed,
                workers=args.workers,
                progress=not args.quiet,
                stability_samples=args.stability_samples,
            )
            reports.append(c)
            print(
                f"{name}: {c.samples} samples, {c.feasible} feasible, {c.fallbacks} fallbacks, "
                f"{c.violations} violations ({c.violations_when_feasible} when feasible), "
                f"95% upper bound {c.violation_upper_bound_95:.2e}; closed loop: {c.closed_loop.rollouts} "
                f"rollouts, {c.closed_loop.violations} violations",
                flush=True,
            )
        write_invariance_report(reports, out)
        print(f"report: {out / 'invariance.json'}")
        print(f"replay a counterexample: drake-mpccbf replay {out / 'counterexamples.json'} --index 0")
        return 0 if all(c.violations_when_feasible == 0 for c in reports) else 1

    return work


def _kernels(args: argparse.Namespace) -> Work:
    _require_extra("kernels", "kernels")
    from drake_mpccbf.cache import ENVIRONMENT, why_unwritable
    from drake_mpccbf.viability.build import MEMORY_FRACTION, machine_memory, memory_estimate
    from drake_mpccbf.viability.kernel import SHIPPED, cache_folder, spec_for

    scenario = _load_scenario(args.scenario, args.set, tables=False)  # building them is the point
    spec = spec_for(scenario.robot, scenario.controller.dt)
    if args.shape:
        spec = dc.replace(spec, shape=tuple(args.shape))
    need, memory = memory_estimate(spec), machine_memory()
    if memory is not None and need > MEMORY_FRACTION * memory:
        raise UsageError(
            f"--shape {' '.join(map(str, spec.shape))}: the build would need about {need / 2**30:.3g} GiB (the "
            f"JAX solve on the finer grid eps is measured on, and {len(spec.speeds)} tables), more than "
            f"{MEMORY_FRACTION:.0%} of this machine's {memory / 2**30:.3g} GiB; choose a coarser grid"
        )
    try:
        folder = SHIPPED if args.package else cache_folder()
    except OSError as error:
        raise UsageError(f"the kernel cache: {error}") from error
    reason = why_unwritable(folder=folder)
    if reason is not None:
        how = "install the package where you can write" if args.package else f"set {ENVIRONMENT} to a writable folder"
        raise UsageError(f"the tables' folder {folder} cannot be written ({reason}): {how}")
    target = folder / f"{spec.key()}.npz"
    out = prepare_output_folder(args.out, KERNEL_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.viability.build import build_tables
        from drake_mpccbf.visualization.kernel_slices import plot_kernel_slices

        print(
            f"building {len(spec.speeds)} kernel tables {spec.shape} for inputs {spec.input_vertices} ...", flush=True
        )
        tables, report = build_tables(spec, progress=not args.quiet, rollouts=args.rollouts)
        report["tables"] = str(tables.save(target))
        write_json(out / "kernels.json", report)
        plot_kernel_slices(tables, out / "kernel_slices.png")
        print(
            f"eps {tables.interpolation_error:.4f} m, delta {tables.discrete_margin:.4f} m: inside the kernel "
            f"means V >= {tables.inside_margin:.4f} m; tables: {target}; report: {out / 'kernels.json'}"
        )
        return 0 if np.isfinite(tables.discrete_margin) else 1

    return work


def _emulator(args: argparse.Namespace) -> Work:
    _require_extra("hardware", "turtlebot3-emulator")
    scenario = _load_scenario(args.scenario, args.set)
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


def _hil(args: argparse.Namespace) -> Work:
    _require_extra("hardware", "hil")
    scenario = _load_scenario(args.scenario, args.set)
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
    _check_meshcat_port(args)
    out = prepare_output_folder(args.out, HIL_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.hardware.hil import HilError, HilOptions, run_hil

        options = HilOptions(
            stamped=args.jazzy,
            dds_config=config,
            discovery_timeout_s=args.discovery_timeout,
            meshcat=_meshcat(args),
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


def _replay(args: argparse.Namespace) -> Work:
    from drake_mpccbf.verification.invariance import CounterexampleError, read_counterexamples, replay

    path = args.counterexamples
    try:
        entries = read_counterexamples(path)
    except CounterexampleError as error:
        raise UsageError(f"counterexamples {error}") from error
    if args.index >= len(entries):
        raise UsageError(
            f"--index {args.index} is out of range: {path!r} holds {len(entries)} counterexamples "
            f"(--index 0..{len(entries) - 1})"
        )
    counterexample = entries[args.index]
    where = f"counterexamples {path!r} entry {args.index}"
    _load_scenario(
        counterexample["scenario"],
        counterexample["overrides"],
        label=f"{where}, key 'scenario'",
        overrides_label=f"{where}, key 'overrides'",
    )

    def work() -> int:
        result = replay(counterexample)
        replayed = {**result.__dict__, "violation": result.violation}
        print(to_strict_json({"saved": counterexample, "replayed": replayed}, indent=2))
        return 0

    return work


def _compare(args: argparse.Namespace) -> Work:
    from drake_mpccbf.verification.campaign import (
        CONTROLLERS,
        FAMILIES,
        SchedulerError,
        check_scheduler,
        with_controller,
    )

    families = args.family or list(FAMILIES)
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        raise UsageError(f"--family {unknown[0]!r} is unknown; families: {', '.join(FAMILIES)}")
    controllers = args.controller or list(CONTROLLERS)
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise UsageError(f"--controller {unknown[0]!r} is unknown; controllers: {', '.join(CONTROLLERS)}")
    base = _load_scenario("paper-static", args.set)  # the base of every campaign scenario: checked now
    for controller in controllers:  # with each controller's kind, barrier and horizon too
        label = f"--set with --controller {controller}"
        try:
            validate_scenario(with_controller(base, controller))
        except ScenarioError as error:
            raise UsageError(f"{label}: {error}") from error
        _with_kernel_tables(with_controller(base, controller), label)
    if args.scheduler is not None:
        _require_extra("cluster", "--scheduler")
        try:
            check_scheduler(args.scheduler)
        except SchedulerError as error:
            raise UsageError(f"--scheduler: {error}") from error
    out = prepare_output_folder(args.out, COMPARE_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.verification.campaign import campaign_specs, run_campaign, write_comparison

        specs = campaign_specs(
            args.scenarios_per_family,
            families=families,
            perceptions=args.perception,
            controllers=controllers,
            seed=args.seed,
            overrides=args.set,
        )
        print(
            f"{len(specs)} runs ({', '.join(controllers)}) on {args.scheduler or f'{args.workers} local processes'}",
            flush=True,
        )
        try:
            rows = run_campaign(specs, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
        except SchedulerError as error:  # it answered the checks' probe, then not the client
            return _fail("compare", f"--scheduler: {error}")
        write_comparison(rows, out, argv=args.command_line)
        print((out / "comparison.md").read_text())
        return 0

    return work


def _scenarios(args: argparse.Namespace) -> Work:
    def work() -> int:
        for name in shipped_scenarios():
            print(f"{name:24s} {load_scenario(name).description}")
        return 0

    return work


def _fit_plant(args: argparse.Namespace) -> Work:
    _require_extra("hardware", "fit-plant")
    from drake_mpccbf.hardware.bag import BagError
    from drake_mpccbf.hardware.plant_fit import PlantFitError, fit_recorded_run, read_recorded_run

    scenario = _load_scenario(args.scenario, args.set)
    try:
        recorded = read_recorded_run(args.bag)
    except (BagError, PlantFitError) as error:
        raise UsageError(f"bag {error}") from error

    def work() -> int:
        try:
            fit = fit_recorded_run(recorded, scenario.plant)
        except PlantFitError as error:
            return _fail("fit-plant", f"bag {args.bag!r}: {error}")
        print(to_strict_json({**dc.asdict(fit), "set": " ".join(f"--set {o}" for o in fit.overrides())}, indent=2))
        return 0

    return work


def _show_scenario(args: argparse.Namespace) -> Work:
    scenario: Scenario = _load_scenario(args.scenario, args.set, label="scenario")

    def work() -> int:
        sys.stdout.write(commented_scenario(scenario))
        return 0

    return work


# ---------------------------------------------------------------- the parser and the entry point


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every command; each sets ``prepare`` (checks, returns the work)."""
    parser = _Parser(prog=PROG, description="MPC-CBF navigation of a TurtleBot3 in Drake.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def force(command: argparse.ArgumentParser) -> None:
        command.add_argument(
            "--force",
            action="store_true",
            help="--out holds a previous run: delete its outputs first (only the files this command writes)",
        )

    run = commands.add_parser("simulate", help="simulate a scenario and write a run folder")
    run.add_argument("--scenario", required=True, type=_text, help="a shipped scenario name or a YAML path")
    run.add_argument("--out", required=True, help="run folder to write")
    run.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. controller.horizon=20"
    )
    run.add_argument(
        "--no-figures", action="store_true", help="skip the figures, animation, replay and report (data only)"
    )
    run.add_argument("--bag", action="store_true", help="also write run.mcap, a ROS 2 bag on the simulated clock")
    force(run)

    def live_view(command: argparse.ArgumentParser) -> None:
        command.add_argument("--meshcat", action="store_true", help="draw the run live in Meshcat on localhost")
        command.add_argument(
            "--meshcat-port",
            type=_int_at_least(1024, 65535),  # Meshcat refuses the privileged ports
            default=None,
            help="Meshcat's port (default: first free from 7000)",
        )

    live_view(run)
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.set_defaults(prepare=_simulate)

    verify = commands.add_parser("verify", help="sample-check forward invariance; writes invariance.json")
    verify.add_argument(
        "--scenario", action="append", type=_text, help="obstacle configurations (default: both paper scenarios)"
    )
    verify.add_argument("--out", required=True, help="output folder")
    verify.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    verify.add_argument(
        "--samples", type=_int_at_least(1, MAX_SAMPLES), default=10_000, help="one-step samples per configuration"
    )
    verify.add_argument(
        "--rollouts", type=_int_at_least(0, MAX_ROLLOUTS), default=200, help="closed-loop rollouts per configuration"
    )
    verify.add_argument(
        "--rollout-s", type=_positive_float(high=MAX_ROLLOUT_S), default=10.0, help="duration of each rollout [s]"
    )
    verify.add_argument(
        "--stability-samples",
        type=_int_at_least(0, MAX_SAMPLES),
        default=1000,
        help="samples of the cost-decrease check",
    )
    verify.add_argument("--seed", type=_int_at_least(0), default=0)
    verify.add_argument("--workers", type=_workers, default=2, help="local processes (at most 4 per CPU)")
    verify.add_argument("--quiet", action="store_true")
    force(verify)
    verify.set_defaults(prepare=_verify)

    compare = commands.add_parser("compare", help="MPC-CBF vs CBF-QP on random scenario families")
    compare.add_argument("--out", required=True, help="output folder (comparison.csv, comparison.md, figures)")
    compare.add_argument(
        "--scenarios-per-family",
        type=_int_at_least(1, MAX_SCENARIOS_PER_FAMILY),
        default=125,
        help="per family and perception mode",
    )
    compare.add_argument("--family", action="append", help="static, crossing, head_on, fast, mixed (default: all)")
    compare.add_argument(
        "--controller",
        action="append",
        help="mpc_cbf, mpc_cbf_viability, cbf_qp, cbvf_qp, mpc_cbf_viability_n20 (default: all)",
    )
    compare.add_argument(
        "--perception", nargs="+", default=["oracle", "lidar"], choices=["oracle", "lidar"], help="perception modes"
    )
    compare.add_argument("--seed", type=_int_at_least(0), default=0)
    compare.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override the paper-static scenario every campaign scenario is built on (e.g. plant.model=turtlebot3)",
    )
    compare.add_argument("--workers", type=_workers, default=2, help="local processes (at most 4 per CPU)")
    compare.add_argument(
        "--scheduler", type=_text, help="a Dask scheduler address (tcp://host:port); runs there instead"
    )
    compare.add_argument("--quiet", action="store_true")
    force(compare)
    compare.set_defaults(prepare=_compare)

    kernels = commands.add_parser(
        "kernels", help="build the viability-kernel tables (JAX), measure eps and delta; writes kernels.json"
    )
    kernels.add_argument("--scenario", default="paper-static", type=_text, help="its robot limits and dt")
    kernels.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    kernels.add_argument("--out", required=True, help="folder for kernels.json and kernel_slices.png")
    kernels.add_argument(
        "--shape",
        nargs=3,
        type=_int_at_least(5),
        metavar=("NX", "NY", "NTHETA"),
        help="grid (default 61 61 41); refused where the build would need over half the machine's memory",
    )
    kernels.add_argument(
        "--rollouts", type=_int_at_least(10), default=3000, help="sampled rollouts of the discrete check (delta)"
    )
    kernels.add_argument(
        "--package", action="store_true", help="write the tables into the package (maintainers), not the cache"
    )
    kernels.add_argument("--quiet", action="store_true", help="no progress bar")
    force(kernels)
    kernels.set_defaults(prepare=_kernels)

    again = commands.add_parser("replay", help="re-run the one-step check of a saved counterexample")
    again.add_argument("counterexamples", help="a counterexamples.json written by verify")
    again.add_argument("--index", type=_int_at_least(0), default=0, help="which entry (0: the first)")
    again.set_defaults(prepare=_replay)

    fit = commands.add_parser(
        "fit-plant", help="fit plant.command_latency_s and plant.wheel_lag_s to a recorded run (/cmd_vel, /odom)"
    )
    fit.add_argument("bag", help="a run.mcap (hil, or a real robot's ros2 bag in MCAP)")
    fit.add_argument(
        "--scenario", type=_text, default="paper-static", help="whose plant.over_limit and velocity_limit apply"
    )
    fit.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    fit.set_defaults(prepare=_fit_plant)

    listing = commands.add_parser("scenarios", help="list the shipped scenarios")
    listing.set_defaults(prepare=_scenarios)

    show = commands.add_parser("show-scenario", help="print the full YAML of a scenario, each key explained")
    show.add_argument("scenario", type=_text, help="a shipped scenario name or a YAML path")
    show.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    show.set_defaults(prepare=_show_scenario)

    def robot_link(command: argparse.ArgumentParser) -> None:
        command.add_argument("--scenario", required=True, type=_text, help="a shipped scenario name or a YAML path")
        command.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
        command.add_argument("--jazzy", action="store_true", help="/cmd_vel is TwistStamped (ROS 2 Jazzy)")
        command.add_argument(
            "--interface", type=_dds_name, help="network interface for DDS (lo: loopback only); default: Cyclone's"
        )
        command.add_argument(
            "--peer", action="append", default=[], type=_dds_name, help="unicast DDS peer address (repeatable)"
        )

    hil = commands.add_parser("hil", help="run the controller against a TurtleBot3 (real or emulated) over ROS 2")
    robot_link(hil)
    hil.add_argument("--out", required=True, help="run folder (run.mcap, summary.json)")
    hil.add_argument("--discovery-timeout", type=_positive_float(), default=15.0, help="[s] to wait for the robot")
    hil.add_argument(
        "--transport",
        choices=["cyclonedds", "rclpy"],
        default="cyclonedds",
        help="rclpy: a ROS 2 install's (untested here)",
    )
    live_view(hil)
    force(hil)
    hil.set_defaults(prepare=_hil)

    emulator = commands.add_parser("turtlebot3-emulator", help="a TurtleBot3 Burger on ROS 2 DDS, for HIL runs")
    robot_link(emulator)
    emulator.add_argument(
        "--duration", type=_positive_float(finite=False), default=float("inf"), help="[s] (default: until SIGTERM)"
    )
    emulator.add_argument("--drop-scans", type=_probability, default=0.0, help="probability that a sweep is not sent")
    emulator.add_argument(
        "--drop-beams",
        type=_probability,
        default=0.0,
        help="probability that a beam with a hit reads NaN (per-beam dropout)",
    )
    emulator.add_argument(
        "--nan-odometry-after",
        type=_non_negative_float(finite=False),
        default=float("inf"),
        help="[s] then /odom is NaN",
    )
    emulator.add_argument("--report", help="write what the robot received to this JSON file at exit")
    emulator.set_defaults(prepare=_emulator)
    return parser


def _fail(command: str, error: BaseException | str) -> int:
    print(f"{PROG} {command}: error: {one_line(str(error))}", file=sys.stderr)
    return 2


@contextlib.contextmanager
def _warnings_as_lines(command: str) -> Iterator[None]:
    """Within: this package's warnings show as one line, ``PROG COMMAND: warning: ...``, without the file and line
    of the code that raised them (they say nothing to a user); other warnings as usual."""
    with warnings.catch_warnings():
        show = warnings.showwarning

        def line(message, category, *where):  # where: showwarning's filename, lineno and (optional) file, line
            if category.__module__.split(".")[0] != "drake_mpccbf":
                return show(message, category, *where)
            file = where[2] if len(where) > 2 else None
            print(f"{PROG} {command}: warning: {one_line(str(message))}", file=file or sys.stderr, flush=True)

        warnings.showwarning = line
        yield


def main(argv: list[str] | None = None, *, dry_run: bool = False) -> int:
    """Entry point; returns the process exit code.

    ``dry_run``: stop after the checks (argument parsing and the command's prepare step, which loads the
    inputs and prepares the output folder, deleting a previous run's outputs with ``--force``); 0 if they pass.
    """
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    args.command_line = [PROG, *argv]  # as typed: the header of the results pages a command writes
    with _warnings_as_lines(args.command):
        try:
            work = args.prepare(args)
        except (UsageError, ScenarioError, OutputFolderError, OSError) as error:
            return _fail(args.command, error)
        if dry_run:
            return 0
        try:
            return work()
        except (ScenarioError, OutputFolderError) as error:
            return _fail(args.command, error)


def check_arguments(argv: list[str]) -> int:
    """Run only the checks of ``main(argv)``: 0 if they pass; 2 (stderr: one line) or SystemExit(2) if not."""
    return main(argv, dry_run=True)


if __name__ == "__main__":
    sys.exit(main())
