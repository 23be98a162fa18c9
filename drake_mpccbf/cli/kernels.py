"""``kernels``: building the viability kernel's tables (the JAX level-set solve) and measuring eps and delta."""

from __future__ import annotations

import argparse
import dataclasses as dc

import numpy as np

from drake_mpccbf.cli.arguments import add_force_option, add_scenario_overrides, int_at_least, single_line
from drake_mpccbf.cli.checks import Work, load_checked_scenario, require_extra
from drake_mpccbf.cli.messages import UsageError
from drake_mpccbf.runs.folder import KERNEL_ARTEFACTS, prepare_output_folder, write_json
from drake_mpccbf.viability.build import ROLLOUTS


def add_kernels(verbs: argparse._SubParsersAction) -> None:
    """``kernels``: the tables of a scenario's robot limits and dt, and their report kernels.json."""
    kernels = verbs.add_parser(
        "kernels", help="build the viability-kernel tables (JAX), measure eps and delta; writes kernels.json"
    )
    kernels.add_argument("--scenario", default="paper-static", type=single_line, help="its robot limits and dt")
    add_scenario_overrides(kernels)
    kernels.add_argument("--out", required=True, help="folder for kernels.json and kernel_slices.png")
    kernels.add_argument(
        "--shape",
        nargs=3,
        type=int_at_least(5),
        metavar=("NX", "NY", "NTHETA"),
        help="grid (default 61 61 41); refused where the build would need over half the machine's memory",
    )
    kernels.add_argument(
        "--rollouts", type=int_at_least(10), default=ROLLOUTS, help="sampled rollouts of the discrete check (delta)"
    )
    kernels.add_argument(
        "--package", action="store_true", help="write the tables into the package (maintainers), not the cache"
    )
    kernels.add_argument("--quiet", action="store_true", help="no progress bar")
    add_force_option(kernels)
    kernels.set_defaults(prepare=prepare_kernels)


def prepare_kernels(args: argparse.Namespace) -> Work:
    """Checks the grid against the machine's memory and the tables' folder; returns the build."""
    require_extra("kernels", "kernels")
    from drake_mpccbf.cache import ENVIRONMENT, why_unwritable
    from drake_mpccbf.viability.build import MEMORY_FRACTION, machine_memory, memory_estimate
    from drake_mpccbf.viability.kernel import SHIPPED, cache_folder, spec_for

    scenario = load_checked_scenario(args.scenario, args.set, tables=False)  # building them is the point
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
