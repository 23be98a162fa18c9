"""The checks a verb's prepare step shares: its scenario, loaded and checked, and the extras it needs.

A prepare step returns the ``Work``, which starts only once every check has passed.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable

import yaml

from drake_mpccbf.cli.messages import UsageError
from drake_mpccbf.config.loading import parse_scenario, scenario_text
from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.errors import ScenarioError

Work = Callable[[], int]  # the command's work; returns the process exit code

# The optional extras (pyproject.toml) and the modules each brings; a verb that needs one checks for it first.
EXTRAS = {
    "hardware": ("cyclonedds", "mcap", "mcap_ros2"),  # hil, turtlebot3-emulator, fit-plant, simulate --bag
    "cluster": ("distributed",),  # compare --scheduler (Dask)
}
# What loading a user's scenario text and overrides can raise besides ScenarioError (YAML the schema check
# does not catch, pydrake's typed loader): all of it is a problem of that input.
_SCENARIO_PROBLEMS = (ScenarioError, yaml.YAMLError, ValueError, TypeError, RuntimeError, RecursionError)


def require_extra(extra: str, what: str) -> None:
    """Refuse ``what`` before any work when a module of the optional ``extra`` is not installed."""
    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise UsageError(
            f"{what} needs the '{extra}' extra ({missing[0]} is not installed): pip install '.[{extra}]' in a "
            "checkout of drake_mpccbf (the test command's '.[test]' installs every extra)"
        )


def load_checked_scenario(
    name: str,
    overrides: list[str],
    *,
    label: str = "--scenario",
    overrides_label: str = "--set",
    tables: bool = True,
) -> Scenario:
    """The scenario ``name`` with ``overrides``, checked as a run needs it.

    Args:
        name: a shipped scenario's name or a YAML path.
        overrides: ``KEY=VALUE`` texts, as ``--set`` takes them.
        label: what an error in the scenario itself names.
        overrides_label: what an error in its overrides names.
        tables: also check that it has the viability kernel's tables where its barrier needs them.

    Returns:
        The scenario; UsageError naming ``label`` or ``overrides_label`` if it cannot be loaded or run.
    """
    try:
        text = scenario_text(name)
    except (ScenarioError, OSError, ValueError) as error:
        raise UsageError(f"{label}: {error}") from error
    try:
        base = parse_scenario(text)
    except _SCENARIO_PROBLEMS as error:
        raise UsageError(f"{label} {name!r}: {_problem(error)}") from error
    if not overrides:
        return with_kernel_tables(base, label) if tables else base
    try:
        scenario = parse_scenario(text, overrides=overrides)
    except _SCENARIO_PROBLEMS as error:
        raise UsageError(f"{overrides_label}: {_problem(error)}") from error
    return with_kernel_tables(scenario, overrides_label) if tables else scenario


def with_kernel_tables(scenario: Scenario, label: str) -> Scenario:
    """The scenario, checked to have kernel tables if its barrier is the viability kernel's, and a model the
    error bound covers if ``controller.response.bound_error`` asks for one; else UsageError naming ``label``."""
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
