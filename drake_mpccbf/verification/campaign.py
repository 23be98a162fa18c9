"""Comparison campaigns: the MPC-CBF and the CBF-QP baseline, each with the distance and the viability barrier.

Each run is named by a ``RunSpec`` (family, index, perception, controller) and
depends on nothing else: its scenario is drawn from a generator seeded by
(seed, family, index), its LiDAR noise by the index. So a campaign gives the
same rows on one process, on many, or on a Dask cluster.

Families (start (0, 0, random heading), goal (2.5, 0, 0), robot speed 0.22 m/s;
obstacles stay at least ``MIN_BODY_GAP_M`` apart, surface to surface, over the whole run:
overlapping or interpenetrating discs are no solid bodies, and the LiDAR sees touching ones as one blob):

- ``static``: 2-4 static obstacles between start and goal;
- ``crossing``: 1-2 obstacles at 0.05-0.15 m/s crossing the path near where
  and when the robot gets there;
- ``head_on``: one obstacle from beyond the goal, toward the start, 0.05-0.15 m/s;
- ``fast``: 1-2 crossing obstacles at 0.25-0.4 m/s, faster than the robot;
- ``mixed``: 3 static obstacles, two of them close enough that their keep-out circles touch or overlap
  (bodies 0.1-0.6 m apart, keep-out margin 0.3 m each), and 2 crossing at 0.05-0.3 m/s.

Controllers (``CONTROLLERS``): ``mpc_cbf`` and ``cbf_qp`` with the distance barrier, ``mpc_cbf_viability``
and ``cbvf_qp`` (the CBF-QP on the viability kernel's V) with ``controller.barrier: viability``, and in
``fast`` and ``mixed`` also ``mpc_cbf_viability_n20``, the viability MPC-CBF with N = 20 (``HORIZON_FAMILIES``).
Each row also says whether the run started inside the kernel of every obstacle (``start_in_kernel``).

Over 500 lines: the families' generators, the runs on local processes or Dask, and the aggregate table with its
figures share the run specs and rows.
"""

from __future__ import annotations

import asyncio
import csv
import dataclasses as dc
import json
import math
import socket
import warnings
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from drake_mpccbf.barriers import clearance
from drake_mpccbf.config.loading import load_scenario
from drake_mpccbf.config.schema import ObstacleConfig, Pose, Scenario
from drake_mpccbf.config.validation import validate_scenario
from drake_mpccbf.control.safety_check import DCBF_TOLERANCE, SafetyContext
from drake_mpccbf.errors import ScenarioError
from drake_mpccbf.robot.kinematics import FOOTPRINT_RADIUS_M
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.verification.campaign_results import CampaignGroup, CampaignRow, RunSpec

if TYPE_CHECKING:
    from drake_mpccbf.verification.way_through import WayThrough

FAMILIES = ("static", "crossing", "head_on", "fast", "mixed")
# name -> (controller.kind, controller.barrier, horizon N or None for the scenario's)
CONTROLLERS = {
    "mpc_cbf": ("mpc_cbf", "distance", None),
    "mpc_cbf_viability": ("mpc_cbf", "viability", None),
    "cbf_qp": ("cbf_qp", "distance", None),
    "cbvf_qp": ("cbf_qp", "viability", None),
    "mpc_cbf_viability_n20": ("mpc_cbf", "viability", 20),
}
HORIZON_FAMILIES = ("fast", "mixed")  # where mpc_cbf_viability_n20 runs too: what a longer horizon buys
GOAL = (2.5, 0.0, 0.0)
DEADLOCK_WINDOW_S = 5.0  # a run that ends unreached having moved less than DEADLOCK_MOVE_M in this window
DEADLOCK_MOVE_M = 0.05
MIN_BODY_GAP_M = 0.1  # obstacles stay this far apart, surface to surface: solid bodies, which the LiDAR can separate
TIME_LIMIT_S = 40.0
TIMING_COLUMNS = ("solve_time_median_ms", "solve_time_p95_ms")  # wall-clock: differ between runs
SCHEDULER_PROTOCOLS = ("tcp", "tls", "ws", "wss")  # Dask's, over TCP: what the probe can reach
PROBE_TIMEOUT_S = 3.0  # [s] for the scheduler's port to accept a TCP connection, and then to say what it is
JOURNAL = "runs.jsonl"  # in a campaign's folder: a line per finished run, so an interrupted campaign keeps its runs
CONNECT_TIMEOUT_S = 10.0  # [s] for the Dask client to connect once the probe passed (Dask's default: 30 s)


class SchedulerError(OSError):
    """No Dask scheduler can be reached at the address given; the message names it and says why."""


class TimeCapWarning(UserWarning):
    """Some run of a campaign had a solve stopped by its CPU cap: its outcome depends on the machine's speed."""


def campaign_scenario(
    family: str, index: int, perception: str, *, seed: int = 0, overrides: Iterable[str] = ()
) -> Scenario:
    """The scenario of (family, index), the same for every controller and perception mode; ``overrides``
    (KEY=VALUE) change the paper-static scenario it is built on (its plant, robot, controller's response), not
    the draw."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family '{family}'; families: {', '.join(FAMILIES)}")
    rng = np.random.default_rng([seed, FAMILIES.index(family), index])
    base = load_scenario("paper-static", overrides=list(overrides))
    for _ in range(1000):
        obstacles = _draw_obstacles(family, rng)
        if _min_body_gap(obstacles, TIME_LIMIT_S) < MIN_BODY_GAP_M:
            continue
        scenario = dc.replace(
            base,
            description=f"campaign {family} #{index}",
            obstacles=obstacles,
            start=Pose(0.0, 0.0, float(rng.uniform(-np.pi, np.pi))),
            goal=Pose(*GOAL),
            workspace=dc.replace(base.workspace, x_min=-1.5, x_max=4.0, y_min=-2.5, y_max=2.5),
            controller=dc.replace(base.controller, max_obstacles=len(obstacles) + 2),
            perception=perception,
            lidar=dc.replace(base.lidar, seed=index),
            time_limit_s=TIME_LIMIT_S,
        )
        try:
            validate_scenario(scenario)
            return scenario
        except ScenarioError:
            continue  # start or goal inside a keep-out circle: draw again
    raise RuntimeError(f"could not draw a valid {family} scenario")


def _draw_obstacles(family: str, rng: np.random.Generator) -> list[ObstacleConfig]:
    if family == "static":
        return [
            ObstacleConfig([float(rng.uniform(0.6, 1.9)), float(rng.uniform(-0.6, 0.6))], float(rng.uniform(0.1, 0.2)))
            for _ in range(int(rng.integers(2, 5)))
        ]
    if family == "head_on":
        speed, angle = rng.uniform(0.05, 0.15), np.pi + rng.uniform(-0.15, 0.15)
        position = [float(GOAL[0] + rng.uniform(0.0, 0.5)), float(rng.uniform(-0.15, 0.15))]
        return [ObstacleConfig(position, float(rng.uniform(0.1, 0.2)), _velocity(speed, angle))]
    if family == "mixed":  # statics first on the way, movers crossing beyond them (never through them)
        first = np.array([rng.uniform(0.6, 1.2), rng.uniform(-0.4, 0.4)])
        r0, r1 = rng.uniform(0.1, 0.2, 2)
        bearing, gap = rng.uniform(-np.pi, np.pi), rng.uniform(MIN_BODY_GAP_M, 0.6)  # keep-outs touch or overlap
        second = first + (r0 + r1 + gap) * np.array([np.cos(bearing), np.sin(bearing)])
        third = [float(rng.uniform(0.5, 1.3)), float(rng.uniform(-0.9, 0.9))]
        statics = [
            ObstacleConfig([float(v) for v in first], float(r0)),
            ObstacleConfig([float(v) for v in second], float(r1)),
            ObstacleConfig(third, float(rng.uniform(0.1, 0.2))),
        ]
        return statics + _crossing(rng, 2, 0.05, 0.3, x_range=(1.7, 2.2), heading_jitter=0.05)
    low, high = (0.05, 0.15) if family == "crossing" else (0.25, 0.4)
    return _crossing(rng, int(rng.integers(1, 3)), low, high)


def _crossing(
    rng: np.random.Generator,
    count: int,
    low: float,
    high: float,
    x_range: tuple[float, float] = (0.8, 1.8),
    heading_jitter: float = 0.3,
) -> list[ObstacleConfig]:
    """``count`` obstacles at low-high m/s crossing the straight path at x in ``x_range`` [m], near when the
    robot gets there, their heading within ``heading_jitter`` [rad] of perpendicular to the path."""
    speed_of_robot = 0.22
    obstacles = []
    for _ in range(count):
        crossing_x = rng.uniform(*x_range)
        crossing_t = crossing_x / speed_of_robot + rng.uniform(-2.0, 2.0)
        angle = rng.choice([-1.0, 1.0]) * np.pi / 2 + rng.uniform(-heading_jitter, heading_jitter)
        velocity = _velocity(rng.uniform(low, high), angle)
        start = np.array([crossing_x, 0.0]) - crossing_t * np.asarray(velocity)
        obstacles.append(ObstacleConfig([float(v) for v in start], float(rng.uniform(0.1, 0.2)), velocity))
    return obstacles


def _min_body_gap(obstacles: list[ObstacleConfig], duration_s: float) -> float:
    """The smallest surface-to-surface distance [m] between obstacles over [0, duration_s] (inf for one)."""
    t = np.arange(0.0, duration_s + 1e-9, 0.1)[:, None, None]
    centres = (
        np.array([o.position for o in obstacles], dtype=float)[None]
        + t * np.array([o.velocity for o in obstacles], dtype=float)[None]
    )  # (T, M, 2)
    radii = np.array([o.radius for o in obstacles])
    gaps = clearance(centres[:, :, None], centres[:, None], radii[:, None] + radii[None])  # (T, M, M)
    upper = np.triu_indices(len(obstacles), 1)
    return float(np.min(gaps[:, upper[0], upper[1]], initial=np.inf))


def _velocity(speed: float, angle: float) -> list[float]:
    return [float(speed * math.cos(angle)), float(speed * math.sin(angle))]


def campaign_specs(
    scenarios_per_family: int,
    *,
    families: Iterable[str] = FAMILIES,
    perceptions: Iterable[str] = ("oracle", "lidar"),
    controllers: Iterable[str] = tuple(CONTROLLERS),
    seed: int = 0,
    overrides: Iterable[str] = (),
) -> list[RunSpec]:
    """Every run of a campaign, in a fixed order (the N = 20 variant only in ``HORIZON_FAMILIES``).

    Args:
        scenarios_per_family: scenarios of each family, per perception mode.
        families: of ``FAMILIES``.
        perceptions: "oracle", "lidar".
        controllers: keys of ``CONTROLLERS``.
        seed: of every scenario's draw.
        overrides: KEY=VALUE on paper-static, the base of every scenario.
    """
    overrides = tuple(overrides)
    return [
        RunSpec(family, index, perception, controller, seed, overrides)
        for family in families
        for perception in perceptions
        for index in range(scenarios_per_family)
        for controller in controllers
        if CONTROLLERS[controller][2] is None or family in HORIZON_FAMILIES
    ]


def with_controller(scenario: Scenario, controller: str) -> Scenario:
    """The scenario run by a campaign controller (a key of CONTROLLERS): its kind, barrier and horizon."""
    kind, barrier, horizon = CONTROLLERS[controller]
    config = dc.replace(scenario.controller, kind=kind, barrier=barrier)
    return dc.replace(scenario, controller=config if horizon is None else dc.replace(config, horizon=horizon))


def run_spec(spec: RunSpec) -> CampaignRow:
    """Simulate one run; its row of comparison.csv. It shows no ``BeyondTablesWarning`` (a worker's would show
    once per process, among the others'): the row counts the run's steps beyond the kernel tables
    (``beyond_tables_steps``), and ``run_campaign`` says it once."""
    from drake_mpccbf.viability.kernel import BeyondTablesWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BeyondTablesWarning)
        return _run_row(spec)


def _run_row(spec: RunSpec) -> CampaignRow:
    from drake_mpccbf.simulation import simulate

    scenario = with_controller(
        campaign_scenario(spec.family, spec.index, spec.perception, seed=spec.seed, overrides=spec.overrides),
        spec.controller,
    )
    result = simulate(scenario, name=f"{spec.family}-{spec.index}")
    s, signals = result.summary, result.signals
    pose, command, t = signals["pose"], signals["command"], signals["t"]
    dt = scenario.controller.dt
    recent = pose[t >= t[-1] - DEADLOCK_WINDOW_S, :2]
    moved = float(np.linalg.norm(recent[-1] - recent[0])) if len(recent) else 0.0
    limits = np.array([scenario.robot.v_max, scenario.robot.omega_max])
    arrived = s.arrived  # a drifting robot stops where its odometry says: arrived, missed by ground truth
    return CampaignRow(
        spec=spec,
        plant=scenario.plant.model,
        robot_profile=scenario.robot_profile,
        mismatch_study=scenario.mismatch_study,
        obstacles=len(scenario.obstacles),
        max_obstacle_speed=float(max(np.linalg.norm(o.velocity) for o in scenario.obstacles)),
        start_in_kernel=start_in_kernel(scenario),
        moving_obstacles=sum(bool(np.any(o.velocity)) for o in scenario.obstacles),
        reached=s.reached,
        success=bool(arrived and s.min_h >= -DCBF_TOLERANCE),
        violation=bool(s.min_h < -DCBF_TOLERANCE),
        collision=s.collided,
        timeout=not arrived,
        deadlock=bool(not arrived and moved < DEADLOCK_MOVE_M),
        min_h=s.min_h,
        min_clearance_m=s.min_clearance_m,
        time_to_goal_s=s.time_to_goal_s,
        final_distance_m=float(np.hypot(s.final_error.x, s.final_error.y)),
        path_length_m=float(np.sum(np.linalg.norm(np.diff(pose[:, :2], axis=0), axis=1))),
        control_effort=float(np.sum((command / limits) ** 2) * dt),  # integral of normalised ||u||^2 [s]
        fallback_steps=s.fallback_steps,
        beyond_tables_steps=s.beyond_tables_steps,
        time_capped_steps=s.time_capped_steps,
        escape_found=_escape_before_entry(scenario, signals) if s.min_h < -DCBF_TOLERANCE else None,
        way_through=None,  # run_campaign searches the failed runs' scenarios, once each
        steps=s.steps,
        solve_time_median_ms=s.solve_time_ms.median,
        solve_time_p95_ms=s.solve_time_ms.p95,
    )


def _escape_before_entry(scenario: Scenario, signals: dict) -> bool | None:
    """With several obstacles: did a joint escape exist from the last sample before the first keep-out entry
    (verification/escape.py)? None with one obstacle, whose entries the kernel explains."""
    if len(scenario.obstacles) < 2:
        return None
    from drake_mpccbf.verification.escape import joint_escape_exists

    entered = np.flatnonzero(np.min(signals["h_true"], axis=1) < -DCBF_TOLERANCE)
    last_safe = max(int(entered[0]) - 1, 0)
    truth = SafetyContext(
        obstacles=true_obstacles(scenario.obstacles, 0.0),
        radii=signals["obstacles_true"][0, :, 2],
        t=float(signals["t"][last_safe]),
        dt=scenario.controller.dt,
        gamma=scenario.controller.gamma,
        limits=scenario.robot,
    )
    return joint_escape_exists(truth, signals["pose"][last_safe])


def start_in_kernel(scenario: Scenario) -> bool:
    """Whether the start lies inside the kernel of every obstacle (min V >= eps + delta), by ground truth
    (False where no tables exist for the robot: undecided)."""
    from drake_mpccbf.control.policy import keep_out_radii
    from drake_mpccbf.verification.invariance import kernel_class
    from drake_mpccbf.verification.invariance_report import INSIDE
    from drake_mpccbf.viability.kernel import find_tables, spec_for

    truth = true_obstacles(scenario.obstacles, 0.0)
    tables = find_tables(spec_for(scenario.robot, scenario.controller.dt))
    where, _ = kernel_class(tables, scenario.start.as_array(), truth, keep_out_radii(truth, scenario.controller, 0.0))
    return where == INSIDE


def scheduler_endpoint(address: str) -> tuple[str, int]:
    """The host and port of a Dask scheduler address, ``PROTOCOL://HOST:PORT`` (tcp if no protocol; an IPv6 host
    in brackets); SchedulerError if it is not one."""
    protocol, separator, location = address.strip().partition("://")
    if not separator:
        protocol, location = "tcp", address.strip()
    if protocol not in SCHEDULER_PROTOCOLS:
        raise SchedulerError(
            f"{address!r}: protocol {protocol!r} is not one of {', '.join(SCHEDULER_PROTOCOLS)} (tcp://HOST:PORT)"
        )
    host, _, port = location.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SchedulerError(f"{address!r} is not a scheduler address: give tcp://HOST:PORT (PORT in 1..65535)")
    return host, int(port)


def check_scheduler(address: str, *, timeout_s: float = PROBE_TIMEOUT_S) -> None:
    """Raise SchedulerError unless ``address`` (see ``scheduler_endpoint``) accepts a TCP connection within
    ``timeout_s`` [s] and, over tcp, a Dask scheduler answers there within ``timeout_s`` more. A Dask client
    waits 30 s for a port that refuses, and for ever for one that accepts and never answers."""
    host, port = scheduler_endpoint(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except socket.gaierror as error:
        raise SchedulerError(f"{address!r}: cannot resolve host {host!r} ({error.strerror})") from error
    except TimeoutError as error:
        raise SchedulerError(f"no Dask scheduler at {address!r}: no answer within {timeout_s:g} s") from error
    except OSError as error:
        reason = error.strerror or str(error) or type(error).__name__
        raise SchedulerError(f"no Dask scheduler at {address!r}: {reason}") from error
    if not address.strip().startswith(("tls://", "ws://", "wss://")):  # those need the client's security set-up
        kind = _dask_identity(address, timeout_s).get("type")
        if kind != "Scheduler":
            raise SchedulerError(f"{address!r} is a Dask {kind or 'server of unknown kind'}, not a scheduler")


def _dask_identity(address: str, timeout_s: float) -> dict:
    """What the Dask server at ``address`` says it is (its ``identity``), asked within ``timeout_s`` [s]."""
    from distributed.core import rpc

    async def ask() -> dict:
        async with rpc(address, timeout=timeout_s) as remote:
            return await remote.identity()

    with ThreadPoolExecutor(1) as pool:  # an event loop of its own, whatever loop the caller runs
        try:
            return pool.submit(asyncio.run, asyncio.wait_for(ask(), timeout_s)).result()
        except Exception as error:  # timed out, closed, or spoke something else: whatever it is, no scheduler
            if isinstance(error, TimeoutError):
                reason = f"no answer within {timeout_s:g} s"
            elif isinstance(error, OSError):
                reason = f"{type(error).__name__}: {error}".rstrip(": ")
            else:
                reason = f"it answered something else ({type(error).__name__})"
            raise SchedulerError(
                f"something accepts connections at {address!r}, but no Dask scheduler answered: {reason}"
            ) from error


def run_campaign(
    specs: list[RunSpec],
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    journal: Path | None = None,
) -> list[CampaignRow]:
    """Run every spec on local processes, or on the Dask scheduler at ``scheduler``; rows in spec order. Then
    each failed run's scenario is searched once for a way through (``way_through_of``), and its rows say what
    the search found.

    ``journal``: a file (``JOURNAL``) each run's row is appended to as it finishes; the specs whose rows it holds
    already (an interrupted campaign's) are not run again. Raises ValueError, before any run, when it holds a run
    that is not one of ``specs``: another campaign's.

    Raises SchedulerError, before any run, when no scheduler answers at ``scheduler``. Warns
    ``BeyondTablesWarning`` once if an obstacle was beyond the kernel tables in any run (its row's
    ``beyond_tables_steps``)."""
    if scheduler is not None:
        check_scheduler(scheduler)
    done = read_journal(journal) if journal is not None and journal.exists() else {}
    wanted = set(specs)
    foreign = [spec for spec in done if spec not in wanted]
    if foreign:
        raise ValueError(f"{journal} holds {len(foreign)} of another campaign's runs, the first {foreign[0]}")
    to_run = [spec for spec in specs if spec not in done]
    if done and not _ends_a_line(journal):  # end the line cut short, so the next row starts its own
        with open(journal, "a") as f:
            f.write("\n")

    def record(row: CampaignRow) -> None:
        with open(journal, "a") as f:
            f.write(json.dumps(row.to_json()) + "\n")

    fresh = _map(
        run_spec,
        to_run,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc="campaign",
        on_result=record if journal is not None else None,
    )
    done.update(zip(to_run, fresh, strict=True))
    rows = [done[spec] for spec in specs]
    failed = sorted({scenario_of(row.spec) for row in rows if not row.success}, key=str)
    found = _map(way_through_of, failed, workers=workers, scheduler=scheduler, progress=progress, desc="way through")
    verdicts = dict(zip(failed, found, strict=True))
    rows = [row if row.success else dc.replace(row, way_through=verdicts[scenario_of(row.spec)].found) for row in rows]
    from drake_mpccbf.viability.kernel import BeyondTablesWarning

    _say_once(
        rows,
        "beyond_tables_steps",
        BeyondTablesWarning,
        "an obstacle was beyond the kernel tables' top speed",
        "there its barrier was the top table's V less a penalty for the excess speed, not a kernel",
    )
    _say_once(
        rows,
        "time_capped_steps",
        TimeCapWarning,
        "IPOPT stopped at its CPU cap (controller.max_solve_time_s)",
        "those runs may end otherwise on another machine or under another load",
    )
    return rows


def _say_once(rows: list[CampaignRow], field: str, category: type[Warning], what: str, meaning: str) -> None:
    """One warning for the runs whose rows count steps in ``field``: how many runs and steps, and what it means."""
    counts = [getattr(row, field) for row in rows if getattr(row, field)]
    if counts:
        warnings.warn(
            f"{what} in {len(counts)} of {len(rows)} runs, at {sum(counts)} steps in all (comparison.csv: {field}): "
            f"{meaning}",
            category,
            stacklevel=3,
        )


def read_journal(path: Path) -> dict[RunSpec, CampaignRow]:
    """The rows a campaign's journal holds (``run_campaign``), by spec; a last line cut short by an interruption
    is left out."""
    rows = {}
    for line in Path(path).read_text().splitlines():
        try:
            row = CampaignRow.from_json(json.loads(line))
        except (json.JSONDecodeError, KeyError):
            continue  # the line being written when the campaign stopped
        rows[row.spec] = row
    return rows


def _ends_a_line(path: Path) -> bool:
    """Whether the non-empty file ``path`` ends with a newline (its last byte only is read)."""
    with open(path, "rb") as f:
        f.seek(-1, 2)
        return f.read(1) == b"\n"


def scenario_of(spec: RunSpec) -> RunSpec:
    """The part of a spec that draws its scenario (every controller and perception of it share the scenario)."""
    return dc.replace(spec, perception="oracle", controller="")


def way_through_of(spec: RunSpec) -> WayThrough:
    """What the search for a way to the goal in time found in the scenario of a spec (``verification.way_through``)."""
    from drake_mpccbf.verification.way_through import way_through

    return way_through(campaign_scenario(spec.family, spec.index, "oracle", seed=spec.seed, overrides=spec.overrides))


def _map(
    function, items: list, *, workers: int, scheduler: str | None, progress: bool, desc: str, on_result=None
) -> list:
    """``function`` of every item, in order, on ``workers`` local processes or on the Dask scheduler;
    ``on_result(result)`` is called in this process as each one finishes."""
    if not items:
        return []
    results: dict[int, object] = {}
    bar = _bar(len(items), progress, desc)
    if scheduler is None:
        with ProcessPoolExecutor(workers) as pool:
            futures = {pool.submit(function, item): i for i, item in enumerate(items)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                if on_result is not None:
                    on_result(results[futures[future]])
                bar.update()
    else:
        from distributed import Client
        from distributed import as_completed as dask_completed

        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except OSError as error:  # the port accepts, but no Dask scheduler answers there
            raise SchedulerError(f"no Dask scheduler answered at {scheduler!r}: {error}") from error
        with client:
            futures = client.map(function, items, pure=False)
            index = {future.key: i for i, future in enumerate(futures)}
            for future in dask_completed(futures):
                results[index[future.key]] = future.result()
                if on_result is not None:
                    on_result(results[index[future.key]])
                bar.update()
    bar.close()
    return [results[i] for i in range(len(items))]


def _bar(total: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="run", disable=not enabled)


def aggregate(rows: list[CampaignRow]) -> list[CampaignGroup]:
    """Per controller, family and perception: rates, medians and totals, sorted by family, perception and
    controller."""
    groups: dict[tuple, list[CampaignRow]] = {}
    for row in rows:
        groups.setdefault((row.spec.family, row.spec.perception, row.spec.controller), []).append(row)
    table = []
    for (family, perception, controller), group in sorted(groups.items()):
        table.append(
            CampaignGroup(
                family=family,
                perception=perception,
                controller=controller,
                runs=len(group),
                success_rate=_rate([r.success for r in group]),
                collision_rate=_rate([r.collision for r in group]),
                violation_rate=_rate([r.violation for r in group]),
                timeout_rate=_rate([r.timeout for r in group]),
                deadlock_rate=_rate([r.deadlock for r in group]),
                min_clearance_m=float(min(r.min_clearance_m for r in group)),
                median_clearance_m=_median([r.min_clearance_m for r in group]),
                median_time_to_goal_s=_median([r.time_to_goal_s for r in group]),
                median_path_length_m=_median([r.path_length_m for r in group]),
                median_control_effort=_median([r.control_effort for r in group]),
                fallback_steps=int(sum(r.fallback_steps for r in group)),
                started_in_kernel=int(sum(r.start_in_kernel for r in group)),
                one_mover_runs_in_kernel=int(sum(_one_mover_in_kernel(r) for r in group)),
                one_mover_entries_in_kernel=int(sum(_one_mover_in_kernel(r) and r.violation for r in group)),
                multi_obstacle_entries=int(sum(r.escape_found is not None for r in group)),
                entries_with_an_escape=int(sum(r.escape_found is True for r in group)),
                no_way_through=int(sum(r.way_through is False for r in group)),
                controller_failures=int(sum(r.way_through is True for r in group)),
                passable_success_rate=_rate([r.success for r in group if r.way_through is not False]),
                passable_deadlocks=int(sum(r.deadlock for r in group if r.way_through is not False)),
                median_step_ms=_median([r.solve_time_median_ms for r in group]),
            )
        )
    return table


def _rate(flags: list[bool]) -> float:
    """The fraction that is True; NaN of none."""
    return float(np.mean(flags)) if flags else float("nan")


def _median(values: list[float | None]) -> float:
    """The median of the values that are not None; NaN if none is."""
    present = [v for v in values if v is not None]
    return float(np.median(present)) if present else float("nan")


def _one_mover_in_kernel(row: CampaignRow) -> bool:
    """One obstacle, moving, and the start inside its kernel."""
    return bool(row.obstacles == 1 and row.moving_obstacles == 1 and row.start_in_kernel)


def write_comparison(
    rows: list[CampaignRow], out_dir: Path | str, *, figures: bool = True, argv: Sequence[str] | None = None
) -> Path:
    """comparison.csv (every run), comparison.md (the aggregate table), figures and report.html in out_dir.

    Args:
        rows: the campaign's runs.
        out_dir: the folder to write to.
        figures: also the figures and report.html.
        argv: the command that ran the campaign, for comparison.md's header (``runs.provenance``; default: this
            process's command line).
    """
    if not rows:
        raise ValueError("write_comparison: no runs to write")  # before any file: an empty comparison.csv misleads
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "comparison.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0].to_json()))
        writer.writeheader()
        writer.writerows(row.to_json() for row in rows)
    table = [group.to_json() for group in aggregate(rows)]
    columns = list(table[0])
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for entry in table:
        cells = [f"{v:.3f}" if isinstance(v, float) else str(v) for v in entry.values()]
        lines.append("| " + " | ".join(cells) + " |")
    robots = sorted({(r.robot_profile, r.plant, r.mismatch_study) for r in rows})
    robot_lines = "".join(
        f"- robot: {profile} ({plant} plant{', a mismatch study' if study else ''})\n"
        for profile, plant, study in robots
    )
    (out / "comparison.md").write_text(
        f"# MPC-CBF vs CBF-QP: {len(rows)} runs\n\n{results_header(argv=argv)}{robot_lines}\n"
        f"success: reached with h >= -{DCBF_TOLERANCE:g} m^2 (the solver tolerance) throughout; "
        f"collision: the robot's footprint (radius {FOOTPRINT_RADIUS_M} m) touched an obstacle; "
        "violation: the keep-out circle was entered; "
        "deadlock: not reached and moved < 5 cm in the last 5 s. "
        "no_way_through: failed, and the offline search over the true obstacle paths (verification/way_through.py) "
        "found no way to the goal in time; controller_failures: failed where it found one; passable: every run but "
        "the no_way_through ones. Clearance: to the keep-out circle [m]. "
        "Step time: per-step controller solve [ms].\n\n" + "\n".join(lines) + "\n"
    )
    if figures:
        from drake_mpccbf.visualization.report import write_campaign_report

        _figures(rows, out)
        write_campaign_report(table, len(rows), out)
    return out


def _figures(rows: list[CampaignRow], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    bins = np.array([0.0, 0.075, 0.125, 0.2, 0.3, 0.45])
    for controller in CONTROLLERS:
        speeds = np.array([r.max_obstacle_speed for r in rows if r.spec.controller == controller])
        success = np.array([r.success for r in rows if r.spec.controller == controller], dtype=float)
        which = np.digitize(speeds, bins) - 1
        centres, rates = [], []
        for b in range(len(bins) - 1):
            if np.any(which == b):
                centres.append(0.5 * (bins[b] + bins[b + 1]))
                rates.append(success[which == b].mean())
        ax.plot(centres, rates, "o-", label=controller)
    ax.axvline(0.22, ls="--", color="k", lw=0.8, label="robot top speed")
    ax.set(
        xlabel="fastest obstacle speed [m/s]",
        ylabel="success rate",
        ylim=(-0.05, 1.05),
        title="Success vs obstacle speed",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "success_vs_speed.png", dpi=120)

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    labels, data = [], []
    for family in FAMILIES:
        for controller in CONTROLLERS:
            values = [r.min_clearance_m for r in rows if r.spec.family == family and r.spec.controller == controller]
            if values:
                labels.append(f"{family}\n{controller}")
                data.append(values)
    ax.boxplot(data, tick_labels=labels)
    ax.axhline(0.0, color="r", ls="--", lw=0.8)
    ax.set(ylabel="min clearance to keep-out [m]", title="Clearance per run")
    ax.tick_params(axis="x", labelsize=7)
    fig.tight_layout()
    fig.savefig(out / "clearance.png", dpi=120)
    plt.close("all")
