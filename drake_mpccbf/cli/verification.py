"""The verbs that check the controller: ``verify`` (forward invariance), ``replay`` (one of its
counterexamples) and ``compare`` (the campaign of MPC-CBF against CBF-QP)."""

from __future__ import annotations

import argparse

from drake_mpccbf.cli.arguments import (
    add_force_option,
    add_scenario_overrides,
    int_at_least,
    positive_float,
    single_line,
    worker_count,
)
from drake_mpccbf.cli.checks import Work, load_checked_scenario, require_extra, with_kernel_tables
from drake_mpccbf.cli.messages import UsageError, fail
from drake_mpccbf.config.validation import validate_scenario
from drake_mpccbf.errors import ScenarioError
from drake_mpccbf.runs.folder import COMPARE_ARTEFACTS, VERIFY_ARTEFACTS, prepare_output_folder, to_strict_json

# Bounds on the sizes a command is asked for: past them a run would take days or exhaust the machine's memory
# (verify keeps every sample's result: ~1 KB each; a campaign's list of runs is made before the first starts).
MAX_SAMPLES = 10_000_000
MAX_ROLLOUTS = 100_000
MAX_ROLLOUT_S = 3600.0  # [s] of simulated time per rollout
MAX_SCENARIOS_PER_FAMILY = 10_000


def add_verify(verbs: argparse._SubParsersAction) -> None:
    """``verify``: sampled checks of forward invariance, written to invariance.json."""
    verify = verbs.add_parser("verify", help="sample-check forward invariance; writes invariance.json")
    verify.add_argument(
        "--scenario", action="append", type=single_line, help="obstacle configurations (default: both paper scenarios)"
    )
    verify.add_argument("--out", required=True, help="output folder")
    add_scenario_overrides(verify)
    verify.add_argument(
        "--samples", type=int_at_least(1, MAX_SAMPLES), default=10_000, help="one-step samples per configuration"
    )
    verify.add_argument(
        "--rollouts", type=int_at_least(0, MAX_ROLLOUTS), default=200, help="closed-loop rollouts per configuration"
    )
    verify.add_argument(
        "--rollout-s", type=positive_float(high=MAX_ROLLOUT_S), default=10.0, help="duration of each rollout [s]"
    )
    verify.add_argument(
        "--stability-samples",
        type=int_at_least(0, MAX_SAMPLES),
        default=1000,
        help="samples of the cost-decrease check",
    )
    verify.add_argument("--seed", type=int_at_least(0), default=0)
    verify.add_argument("--workers", type=worker_count, default=2, help="local processes (at most 4 per CPU)")
    verify.add_argument(
        "--certify",
        action="store_true",
        help="also check every cell of the robot's kernel tables (certificate.json; its counts in invariance.json)",
    )
    verify.add_argument("--quiet", action="store_true")
    add_force_option(verify)
    verify.set_defaults(prepare=prepare_verify)


def prepare_verify(args: argparse.Namespace) -> Work:
    """Checks ``verify``'s scenarios and prepares its output folder; returns the verification."""
    names = args.scenario or ["paper-static", "paper-dynamic"]
    for name in names:
        load_checked_scenario(name, args.set)
    out = prepare_output_folder(args.out, VERIFY_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.verification.invariance import verify_configuration, write_invariance_report

        certificate = _certificate(names[0], args, out) if args.certify else None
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
                certificate=certificate,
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


def _certificate(name: str, args: argparse.Namespace, out):
    """The certificate of the kernel tables scenario ``name``'s robot uses, written to certificate.json."""
    from drake_mpccbf.config.loading import load_scenario
    from drake_mpccbf.runs.folder import write_json
    from drake_mpccbf.verification.certificate import certify
    from drake_mpccbf.viability.kernel import load_tables, spec_for

    scenario = load_scenario(name, overrides=args.set)
    tables = load_tables(spec_for(scenario.robot, scenario.controller.dt))
    print(f"certifying the kernel tables {tables.spec.key()} ...", flush=True)
    certificate = certify(tables, progress=not args.quiet)
    write_json(out / "certificate.json", certificate.to_json())
    print(f"certificate: {certificate.unproven_count} cells unproven; {out / 'certificate.json'}", flush=True)
    return certificate


def add_replay(verbs: argparse._SubParsersAction) -> None:
    """``replay``: the one-step check of a counterexample ``verify`` saved, run again."""
    again = verbs.add_parser("replay", help="re-run the one-step check of a saved counterexample")
    again.add_argument("counterexamples", help="a counterexamples.json written by verify")
    again.add_argument("--index", type=int_at_least(0), default=0, help="which entry (0: the first)")
    again.set_defaults(prepare=prepare_replay)


def prepare_replay(args: argparse.Namespace) -> Work:
    """Reads the counterexample and checks its scenario; returns its replay."""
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
    load_checked_scenario(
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


def add_compare(verbs: argparse._SubParsersAction) -> None:
    """``compare``: the controllers' campaign on random scenario families."""
    compare = verbs.add_parser("compare", help="MPC-CBF vs CBF-QP on random scenario families")
    compare.add_argument("--out", required=True, help="output folder (comparison.csv, comparison.md, figures)")
    compare.add_argument(
        "--scenarios-per-family",
        type=int_at_least(1, MAX_SCENARIOS_PER_FAMILY),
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
    compare.add_argument("--seed", type=int_at_least(0), default=0)
    add_scenario_overrides(compare, set_help="override the paper-static scenario every campaign scenario is built on")
    compare.add_argument("--workers", type=worker_count, default=2, help="local processes (at most 4 per CPU)")
    compare.add_argument(
        "--scheduler", type=single_line, help="a Dask scheduler address (tcp://host:port); runs there instead"
    )
    compare.add_argument("--quiet", action="store_true")
    add_force_option(compare)
    compare.add_argument(
        "--resume",
        action="store_true",
        help="--out holds an interrupted campaign (runs.jsonl, a line per finished run): run only the rest",
    )
    compare.set_defaults(prepare=prepare_compare)


def prepare_compare(args: argparse.Namespace) -> Work:
    """Checks the families, the controllers with the overrides, and the scheduler; returns the campaign."""
    from drake_mpccbf.verification.campaign import (
        CONTROLLERS,
        FAMILIES,
        JOURNAL,
        SchedulerError,
        campaign_specs,
        check_scheduler,
        read_journal,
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
    base = load_checked_scenario("paper-static", args.set)  # the base of every campaign scenario: checked now
    for controller in controllers:  # with each controller's kind, barrier and horizon too
        label = f"--set with --controller {controller}"
        try:
            validate_scenario(with_controller(base, controller))
        except ScenarioError as error:
            raise UsageError(f"{label}: {error}") from error
        with_kernel_tables(with_controller(base, controller), label)
    if args.scheduler is not None:
        require_extra("cluster", "--scheduler")
        try:
            check_scheduler(args.scheduler)
        except SchedulerError as error:
            raise UsageError(f"--scheduler: {error}") from error
    if args.resume and args.force:
        raise UsageError("--resume keeps the runs in --out and --force deletes them: give one of them")
    specs = campaign_specs(
        args.scenarios_per_family,
        families=families,
        perceptions=args.perception,
        controllers=controllers,
        seed=args.seed,
        overrides=args.set,
    )
    kept = (JOURNAL,) if args.resume else ()
    out = prepare_output_folder(args.out, [name for name in COMPARE_ARTEFACTS if name not in kept], args.force)
    journal, resumed = out / JOURNAL, 0
    if args.resume:
        if not journal.exists():
            raise UsageError(f"--resume: --out {args.out!r} holds no {JOURNAL} to resume")
        finished = set(read_journal(journal))
        resumed, foreign = len(finished), finished - set(specs)
        if foreign:
            raise UsageError(
                f"--resume: {journal} holds {len(foreign)} runs this campaign does not have (another --family, "
                "--controller, --perception, --scenarios-per-family, --seed or --set?)"
            )

    def work() -> int:
        from drake_mpccbf.verification.campaign import run_campaign, write_comparison

        where = args.scheduler or f"{args.workers} local processes"
        kept = f", {resumed} of them done already ({JOURNAL})" if resumed else ""
        print(f"{len(specs)} runs ({', '.join(controllers)}) on {where}{kept}", flush=True)
        try:
            rows = run_campaign(
                specs, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet, journal=journal
            )
        except SchedulerError as error:  # it answered the checks' probe, then not the client
            return fail("compare", f"--scheduler: {error}")
        write_comparison(rows, out, argv=args.command_line)
        print((out / "comparison.md").read_text())
        return 0

    return work
