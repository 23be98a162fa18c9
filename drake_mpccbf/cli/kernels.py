"""``kernels``: building the viability kernel's tables (the discrete plant's fixed point) and certifying them."""

from __future__ import annotations

import argparse
import dataclasses as dc

from drake_mpccbf.cli.arguments import add_force_option, add_scenario_overrides, int_at_least, single_line
from drake_mpccbf.cli.checks import Work, load_checked_scenario
from drake_mpccbf.cli.messages import UsageError
from drake_mpccbf.runs.folder import KERNEL_ARTEFACTS, prepare_output_folder, write_json


def add_kernels(verbs: argparse._SubParsersAction) -> None:
    """``kernels``: the tables of a scenario's robot limits and dt, and their report kernels.json."""
    kernels = verbs.add_parser(
        "kernels", help="build the viability-kernel tables and certify them; writes kernels.json, certificate.json"
    )
    kernels.add_argument("--scenario", default="paper-static", type=single_line, help="its robot limits and dt")
    add_scenario_overrides(kernels)
    kernels.add_argument("--out", required=True, help="folder for kernels.json and kernel_slices.png")
    kernels.add_argument(
        "--shape",
        nargs=3,
        type=int_at_least(5),
        metavar=("NX", "NY", "NTHETA"),
        help="grid nodes (default 121 121 72); refused where the build would need over half the machine's memory",
    )
    kernels.add_argument(
        "--package", action="store_true", help="write the tables into the package (maintainers), not the cache"
    )
    kernels.add_argument("--quiet", action="store_true", help="no progress bar")
    add_force_option(kernels)
    kernels.set_defaults(prepare=prepare_kernels)


def prepare_kernels(args: argparse.Namespace) -> Work:
    """Checks the grid against the machine's memory and the tables' folder; returns the build."""
    from drake_mpccbf.cache import ENVIRONMENT, why_unwritable
    from drake_mpccbf.viability.kernel import SHIPPED, cache_folder, spec_for

    scenario = load_checked_scenario(args.scenario, args.set, tables=False)  # building them is the point
    spec = spec_for(scenario.robot, scenario.controller.dt)
    if args.shape:
        spec = dc.replace(spec, shape=tuple(args.shape))
    try:
        folder = SHIPPED if args.package else cache_folder()
    except OSError as error:
        raise UsageError(f"the kernel cache: {error}") from error
    reason = why_unwritable(folder=folder)
    if reason is not None:
        how = "install the package where you can write" if args.package else f"set {ENVIRONMENT} to a writable folder"
        raise UsageError(f"the tables' folder {folder} cannot be written ({reason}): {how}")
    from drake_mpccbf.viability.build import MEMORY_FRACTION, machine_memory, memory_estimate  # compiled code: after

    need, memory = memory_estimate(spec), machine_memory()
    if memory is not None and need > MEMORY_FRACTION * memory:
        raise UsageError(
            f"--shape {' '.join(map(str, spec.shape))}: the build would need about {need / 2**30:.3g} GiB (its "
            f"{len(spec.speeds)} tables), more than "
            f"{MEMORY_FRACTION:.0%} of this machine's {memory / 2**30:.3g} GiB; choose a coarser grid"
        )
    target = folder / f"{spec.key()}.npz"
    out = prepare_output_folder(args.out, KERNEL_ARTEFACTS, args.force)

    def work() -> int:
        from drake_mpccbf.verification.certificate import certify
        from drake_mpccbf.viability.build import build_tables
        from drake_mpccbf.viability.kernel import KernelTables
        from drake_mpccbf.visualization.kernel_slices import plot_kernel_slices

        print(
            f"building {len(spec.speeds)} kernel tables {spec.shape} for inputs {spec.input_vertices} ...", flush=True
        )
        tables, report = build_tables(spec, progress=not args.quiet)
        report["file"] = str(tables.save(target))
        write_json(out / "kernels.json", report)
        plot_kernel_slices(tables, out / "kernel_slices.png")
        print("certifying the stored tables ...", flush=True)
        certificate = certify(KernelTables.load(target, spec=spec), progress=not args.quiet)
        write_json(out / "certificate.json", certificate.to_json())
        print(
            f"tables: {target}; {certificate.unproven_count} of {sum(t.cells for t in certificate.tables)} cells "
            f"unproven; report: {out / 'kernels.json'}, certificate: {out / 'certificate.json'}"
        )
        return 0 if certificate.unproven_count == 0 else 1

    return work
