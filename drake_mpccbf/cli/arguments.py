"""The parser's class and the argument types every verb's options share (each checks a range or a form)."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable

from drake_mpccbf.cli.messages import one_line
from drake_mpccbf.config.robots import robot_profiles

WORKERS_PER_CPU = 4  # local processes beyond this many per CPU only share the CPUs, each with its own memory


class Parser(argparse.ArgumentParser):
    """Errors as one line, ``PROG COMMAND: error: MESSAGE``, and exit code 2 (no usage block)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")


def add_force_option(command: argparse.ArgumentParser) -> None:
    """``--force``, for a command that writes an ``--out`` folder."""
    command.add_argument(
        "--force",
        action="store_true",
        help="--out holds a previous run: delete its outputs first (only the files this command writes)",
    )


def add_scenario_overrides(
    command: argparse.ArgumentParser,
    *,
    robot: str | None = None,
    set_help: str = "override a key, e.g. controller.horizon=20",
) -> None:
    """``--robot NAME`` (a robot profile, default ``robot``; None: the scenario's own) and ``--set KEY=VALUE``
    (repeatable). ``cli.parse_arguments`` puts ``robot_profile=NAME`` first in ``args.set``, so the overrides,
    which every command records, say which robot ran."""
    profiles = robot_profiles()
    default = f"default: {robot}" if robot else "default: the scenario's robot_profile, ideal unless it says"
    command.add_argument(
        "--robot",
        choices=list(profiles),
        default=robot,
        help=f"the robot: {'; '.join(f'{p.name}: {p.about}' for p in profiles.values())} ({default})",
    )
    command.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=set_help)


def int_at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    """An integer >= ``low`` (and <= ``high`` if given)."""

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


def positive_float(*, finite: bool = True, high: float | None = None) -> Callable[[str], float]:
    """A number > 0 (finite unless ``finite`` is False; at most ``high`` if given)."""

    def parse(text: str) -> float:
        value = _float(text)
        if not value > 0 or (finite and math.isinf(value)):
            raise argparse.ArgumentTypeError(f"must be {'finite and ' if finite else ''}> 0, got {text!r}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be at most {high:g}, got {text!r}")
        return value

    return parse


def non_negative_float(*, finite: bool = True) -> Callable[[str], float]:
    """A number >= 0 (finite unless ``finite`` is False)."""

    def parse(text: str) -> float:
        value = _float(text)
        if not value >= 0 or (finite and math.isinf(value)):
            raise argparse.ArgumentTypeError(f"must be {'finite and ' if finite else ''}>= 0, got {text!r}")
        return value

    return parse


def worker_count(text: str) -> int:
    """Local worker processes: 1 to WORKERS_PER_CPU per CPU this process may use."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    value = int_at_least(1)(text)
    if value > WORKERS_PER_CPU * cpus:
        raise argparse.ArgumentTypeError(
            f"must be in 1..{WORKERS_PER_CPU * cpus} ({WORKERS_PER_CPU} per CPU; this machine has {cpus}), got {value}"
        )
    return value


def probability(text: str) -> float:
    """A number in [0, 1]."""
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text!r}")
    return value


def single_line(text: str) -> str:
    """A non-empty string without line breaks or NUL."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    if "\0" in text or len(text.splitlines()) > 1:
        raise argparse.ArgumentTypeError(f"must be one line of text, got {text!r}")
    return text


def dds_name(text: str) -> str:
    """A network interface name or a peer address, as written into Cyclone's XML configuration."""
    text = single_line(text)
    bad = sorted({c for c in text if c in "<>&\"'" or c.isspace()})
    if bad:
        raise argparse.ArgumentTypeError(f"must be an interface name or an address, got {text!r}")
    return text
