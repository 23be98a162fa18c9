"""Build the viability-kernel tables with hj-reachability (JAX), and measure what they say.

Only `drake-mpccbf kernels` and the tests import this module; the controller reads the tables with numpy
(viability/kernel.py). In the obstacle's frame (velocity s along +x) the robot's relative state (x, y, theta)
moves as

    x' = v cos(theta) - s,   y' = v sin(theta),   theta' = omega,   (v, omega) in a convex polygon U,

control-affine with a drift. The avoid value of h0 = ||(x, y)|| solves the HJ variational inequality
min(h0 - W, dW/dt + max_u dW/dx . f(x, u)) = 0 backward in time. The Hamiltonian is linear in u, so its
maximum over U is at a vertex: ``ConvexPolygon.extreme_point`` (hj's Box cannot express a polygon, which the
TurtleBot3's wheel limits make). W is stepped one second of horizon at a time until it changes by less than
``tolerance`` [m] (the residual), not to a fixed horizon.

Then, per table set:
- eps (``interpolation_error``): |W_grid - W_fine| against a grid 1.5 times as fine, at sampled states whose
  distance to the obstacle is within the keep-out radii this package uses ([0.25, 1.0] m);
- delta (``discrete_margin``): the smallest of a ladder of margins m for which every sampled rollout of the
  discrete plant (eq. (1) with dt, inputs held, the kernel's escape policy) started at V >= m stays out of the
  keep-out circle (V = W - R, R drawn in [0.25, 0.8] m); speeds between tables are sampled too, since the query
  takes the conservative neighbour there, and half the states lie on the ridge dead ahead of the obstacle.

Both are sampled, not proven: delta says that no sampled state with V >= delta led the escape policy into the
keep-out circle.
"""

from __future__ import annotations

import dataclasses as dc
import math
import os
import time
from importlib import metadata
from pathlib import Path

import numba
import numpy as np

from drake_mpccbf import cache
from drake_mpccbf.viability.kernel import (
    ESCAPE_HOLD_STEPS,
    INPUT_GRID,
    W_RESOLUTION,
    KernelSpec,
    KernelTables,
    _escape_scores,
    _euler_step,
    input_grid,
    pair_values,
)

# What determines a table besides its spec (each file stores them: ``build_settings``).
ACCURACY = "high"  # hj-reachability's scheme: WENO3 in space, third-order TVD Runge-Kutta in time
STEP_S = 1.0  # [s] of horizon between two convergence checks
TOLERANCE = 1e-4  # [m] W has converged when one more step changes it by less
MAX_HORIZON_S = 120.0  # [s] stop there, converged or not (the residual says which)
FINE_FACTOR = 1.5  # eps is measured against a grid this much finer in each axis
FINE_SPEEDS = (0.2, 0.4)  # [m/s] the speeds whose eps is measured
EPS_SAMPLES, EPS_SEED, EPS_DISTANCE = 20_000, 0, (0.25, 1.0)  # states where eps is measured; distance [m]
ROLLOUTS, ROLLOUT_S, ROLLOUT_SEED = 8000, 20.0, 1  # the discrete check (delta): rollouts of this many seconds
ROLLOUT_DISTANCE = (0.0, 1.5)  # [m] where the rollouts start, outside the keep-out circle
MARGIN_LADDER = (0.0, 0.0025, 0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1, 0.12, 0.16)  # candidate delta [m]
PASSED_M = 0.05  # [m] a rollout ends once the robot is this far behind its obstacle's keep-out circle
RIDGE_BAND = (0.0, 0.1)  # [m] the V of the ridge states the discrete check draws
RIDGE_ROUNDS = 50  # of drawing 4 x samples candidates
RIDGE_AHEAD = (0.0, 1.0)  # [m] how far ahead of the keep-out circle they lie
RADII = (0.25, 0.8)  # keep-out radii sampled by the discrete check [m]

# Memory of a build, for `kernels` to refuse a grid the machine cannot hold before it starts. One speed's solve
# peaks at ~170 B per grid point (float32: the value, its WENO stencils and upwind derivatives, three Runge-Kutta
# stages; measured with hj-reachability 0.7, JAX 0.10 at 81x81x60 and 121x121x90) and runs on the finer grid of
# eps; the tables are float64 with a few copies; the fixed part is the process with pydrake, JAX, matplotlib and
# the compiled solver (a whole `kernels` run at 41x41x30 peaked at 707 MB).
SOLVE_BYTES_PER_POINT = 200
TABLE_COPIES = 4
FIXED_BYTES = 700 * 2**20
MEMORY_FRACTION = 0.5  # refuse a build estimated above this fraction of the machine's memory


def _hj():
    import hj_reachability as hj  # noqa: PLC0415 (JAX loads only when tables are built)

    return hj


def _problem(spec: KernelSpec, speed: float, shape: tuple[int, int, int]):
    """The hj grid, dynamics and solver settings of one speed."""
    import jax.numpy as jnp
    from flax import struct

    hj = _hj()

    @struct.dataclass
    class ConvexPolygon(hj.sets.BoundedSet):
        """A convex polygon of inputs, shape (P, 2): the Hamiltonian's maximum is at a vertex."""

        vertices: jnp.ndarray

        def extreme_point(self, direction):
            return self.vertices[jnp.argmax(self.vertices @ direction)]

        @property
        def bounding_box(self):
            return hj.sets.Box(jnp.min(self.vertices, axis=0), jnp.max(self.vertices, axis=0))

    class RelativeUnicycle(hj.dynamics.ControlAndDisturbanceAffineDynamics):
        def __init__(self):
            inputs = ConvexPolygon(jnp.asarray(spec.input_vertices, dtype=float))
            super().__init__("max", "min", inputs, hj.sets.Box(jnp.zeros(1), jnp.zeros(1)))

        def open_loop_dynamics(self, state, time):
            return jnp.array([-speed, 0.0, 0.0])

        def control_jacobian(self, state, time):
            return jnp.array([[jnp.cos(state[2]), 0.0], [jnp.sin(state[2]), 0.0], [0.0, 1.0]])

        def disturbance_jacobian(self, state, time):
            return jnp.zeros((3, 1))

    box = hj.sets.Box(np.array([-spec.box, -spec.box, -np.pi]), np.array([spec.box, spec.box, np.pi]))
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(box, shape, periodic_dims=2)
    settings = hj.SolverSettings.with_accuracy(ACCURACY, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube)
    return grid, RelativeUnicycle(), settings


def avoid_value(
    spec: KernelSpec,
    speed: float,
    *,
    shape: tuple[int, int, int] | None = None,
    tolerance: float = TOLERANCE,
    max_horizon_s: float = MAX_HORIZON_S,
) -> tuple[list[np.ndarray], np.ndarray, float, float]:
    """W for one obstacle speed [m/s]: (coordinate vectors, W (nx, ny, nt), residual [m], horizon [s])."""
    import jax.numpy as jnp

    hj = _hj()
    grid, dynamics, settings = _problem(spec, speed, shape or spec.shape)
    values = jnp.linalg.norm(grid.states[..., :2], axis=-1)
    horizon, residual = 0.0, np.inf
    while residual >= tolerance and horizon < max_horizon_s:
        stepped = hj.step(settings, dynamics, grid, -horizon, values, -horizon - STEP_S, progress_bar=False)
        residual = float(jnp.max(jnp.abs(stepped - values)))
        values, horizon = stepped, horizon + STEP_S
    return [np.asarray(c) for c in grid.coordinate_vectors], np.asarray(values, dtype=float), residual, horizon


def build_settings(*, fine_speeds: tuple[float, ...] = FINE_SPEEDS, rollouts: int = ROLLOUTS) -> dict:
    """What ``build_tables`` does besides the spec (eps measured at ``fine_speeds`` [m/s], delta from ``rollouts``),
    JSON-ready: stored in each table file (``KernelTables.build``)."""
    try:
        version = metadata.version("hj-reachability")
    except metadata.PackageNotFoundError:
        version = None
    return {
        "solver": {
            "hj_reachability": version,
            "accuracy": ACCURACY,
            "postprocessor": "backwards_reachable_tube",
            "initial_value": "||p||",
            "step_s": STEP_S,
            "tolerance_m": TOLERANCE,
            "max_horizon_s": MAX_HORIZON_S,
        },
        "interpolation_error": {
            "fine_factor": FINE_FACTOR,
            "speeds": list(fine_speeds),
            "samples": EPS_SAMPLES,
            "seed": EPS_SEED,
            "distance_m": list(EPS_DISTANCE),
        },
        "discrete_margin": {
            "rollouts": rollouts,
            "duration_s": ROLLOUT_S,
            "seed": ROLLOUT_SEED,
            "margin_ladder_m": list(MARGIN_LADDER),
            "radii_m": list(RADII),
            "distance_m": list(ROLLOUT_DISTANCE),
            "input_grid": list(INPUT_GRID),
            "policy": "escape",
            "escape_hold_steps": ESCAPE_HOLD_STEPS,
            "ridge_fraction": 0.5,
            "ridge_band_m": list(RIDGE_BAND),
            "ridge_ahead_m": list(RIDGE_AHEAD),
        },
        "quantum_m": W_RESOLUTION,
    }


def fine_shape(shape: tuple[int, int, int]) -> tuple[int, int, int]:
    """The grid eps is measured against: ``FINE_FACTOR`` times as fine in each axis (theta periodic)."""
    nx, ny, nt = shape
    return tuple(int(round(FINE_FACTOR * (n - 1))) + 1 for n in (nx, ny)) + (int(round(FINE_FACTOR * nt)),)


def memory_estimate(spec: KernelSpec) -> int:
    """The peak memory of ``build_tables(spec)`` [bytes], from the sizes measured for ``SOLVE_BYTES_PER_POINT``."""
    points, fine = math.prod(spec.shape), math.prod(fine_shape(spec.shape))  # the finer grid's solve is the peak
    return FIXED_BYTES + SOLVE_BYTES_PER_POINT * fine + TABLE_COPIES * 8 * len(spec.speeds) * points


def machine_memory() -> int | None:
    """This machine's memory [bytes]: the physical memory, or the cgroup's limit where lower; None if unknown."""
    sizes = []
    try:
        sizes.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    for limit in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            sizes.append(int(Path(limit).read_text().strip()))
        except (OSError, ValueError):  # absent, or "max"
            pass
    return min(sizes) if sizes else None


def build_tables(
    spec: KernelSpec, *, progress: bool = True, fine_speeds: tuple[float, ...] = FINE_SPEEDS, rollouts: int = ROLLOUTS
) -> tuple[KernelTables, dict]:
    """All of ``spec``'s tables with eps and delta measured (delta from ``rollouts`` sampled rollouts), and a
    report of the build (JSON-ready)."""
    from tqdm import tqdm

    started = time.perf_counter()
    W, residuals, horizons = [], [], []
    bar = tqdm(spec.speeds, desc="kernels", unit="speed", disable=not progress)
    for speed in bar:
        bar.set_postfix_str(f"s = {speed:.2f} m/s")
        axes, w, residual, horizon = avoid_value(spec, speed)
        W.append(w)
        residuals.append(residual)
        horizons.append(horizon)
    bar.close()
    settings = build_settings(fine_speeds=tuple(s for s in fine_speeds if s in spec.speeds), rollouts=rollouts)
    tables = KernelTables(spec, *axes, np.array(W), np.array(residuals), np.array(horizons), 0.0, 0.0, settings)
    say = tqdm.write if progress else (lambda _: None)
    say("measuring eps against a finer grid ...")
    eps = interpolation_error(tables, tuple(s for s in fine_speeds if s in spec.speeds))
    say(f"eps = {eps:.4f} m; rolling out the discrete plant for delta ...")
    delta, rollout_report = discrete_margin(tables, samples=rollouts)
    tables = dc.replace(tables, interpolation_error=eps, discrete_margin=delta)
    report = {
        "key": spec.key(),
        "spec": dc.asdict(spec),
        "speeds": [
            {"speed": s, "horizon_s": float(h), "residual_m": float(r), "non_viable_safe_fraction_R045": frac}
            for s, h, r, frac in zip(spec.speeds, horizons, residuals, _non_viable_fractions(tables, 0.45), strict=True)
        ],
        "interpolation_error_m": eps,
        "interpolation_error_speeds": [s for s in fine_speeds if s in spec.speeds],
        "discrete_margin_m": delta,
        "rollouts": rollout_report,
        "inside_margin_m": tables.inside_margin,
        "build": settings,
        "build_s": time.perf_counter() - started,
    }
    return tables, report


def _non_viable_fractions(tables: KernelTables, radius: float) -> list[float]:
    """Per speed, the fraction of grid states in the safe set (||p|| >= R) but outside the kernel (W < R)."""
    distance = np.hypot(*np.meshgrid(tables.x, tables.y, indexing="ij"))[..., None]
    safe = np.broadcast_to(distance >= radius, tables.W.shape[1:])
    return [float(np.mean(safe & (w < radius))) for w in tables.W]


def interpolation_error(
    tables: KernelTables, speeds: tuple[float, ...], *, samples: int = EPS_SAMPLES, seed: int = EPS_SEED
) -> float:
    """eps: max |W_grid - W_fine| [m] at sampled states 0.25-1.0 m from the obstacle, over ``speeds``."""
    spec, eps = tables.spec, 0.0
    fine = KernelSpec(spec.input_vertices, spec.dt, tuple(speeds), spec.box, fine_shape(spec.shape))
    rng = np.random.default_rng(seed)
    distance = rng.uniform(*EPS_DISTANCE, samples)
    bearing = rng.uniform(-np.pi, np.pi, samples)
    p = distance[:, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])
    theta = rng.uniform(-np.pi, np.pi, samples)
    for speed in speeds:
        axes, w, _, _ = avoid_value(fine, speed)
        fine_tables = KernelTables(fine, *axes, w[None], np.zeros(1), np.zeros(1), 0.0, 0.0)
        coarse, _ = tables.w_and_gradient(p, theta, np.full(samples, spec.speeds.index(speed)))
        reference, _ = fine_tables.w_and_gradient(p, theta, np.zeros(samples, dtype=int))
        eps = max(eps, float(np.max(np.abs(coarse - reference))))
    return eps


def ridge_states(
    tables: KernelTables, *, samples: int, seed: int, speeds: np.ndarray | None = None, band: tuple = RIDGE_BAND
) -> np.ndarray:
    """States on the ridge dead ahead of a moving obstacle, where the escape must choose a side: in the obstacle's
    frame (at the origin, moving along +x), the robot ``RIDGE_AHEAD`` [m] ahead of the keep-out circle and within
    0.4 (R + 0.3) of its path, any heading, with V in ``band`` [m]. Shape (samples, 5): x, y, theta, R [m],
    obstacle speed [m/s] (drawn from ``speeds``; default: the tables' speeds above 0 and midway between them).
    Fewer where ``RIDGE_ROUNDS`` rounds of drawing find fewer (none without a moving speed)."""
    spec, rng = tables.spec, np.random.default_rng(seed)
    if speeds is None:
        table_speeds = np.asarray(spec.speeds)
        speeds = np.r_[table_speeds[table_speeds > 0], 0.5 * (table_speeds[:-1] + table_speeds[1:])]
    found, count = [np.zeros((0, 5))], 0
    for _ in range(RIDGE_ROUNDS if len(speeds) else 0):
        if count >= samples:
            break
        n = 4 * samples
        s, R = rng.choice(np.asarray(speeds, dtype=float), n), rng.uniform(*RADII, n)
        z = np.column_stack(
            [R + rng.uniform(*RIDGE_AHEAD, n), rng.uniform(-0.4, 0.4, n) * (R + 0.3), rng.uniform(-np.pi, np.pi, n)]
        )
        V, _, _ = pair_values(tables, z, np.zeros((n, 2)), np.column_stack([s, np.zeros(n)]), R)
        keep = (V >= band[0]) & (V < band[1])
        found.append(np.column_stack([z, R, s])[keep])
        count += int(keep.sum())
    return np.vstack(found)[:samples]


def escape_rollouts(
    tables: KernelTables,
    z: np.ndarray,
    centres: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    *,
    duration_s: float,
    hold_steps: int = ESCAPE_HOLD_STEPS,
) -> np.ndarray:
    """The deepest approach to the keep-out circle [m] (min over the steps of ||p - c|| - R; < 0: entered) of P
    robots each alone with one obstacle at constant velocity, under the kernel's escape policy
    (``kernel.escape_scores``) on the discrete plant (eq. (1), dt, commands held) for ``duration_s``, or until
    the obstacle has passed (the robot ``PASSED_M`` behind its keep-out circle). ``hold_steps`` 0 is the
    one-step greedy policy: the largest V one step later.

    z (P, 3), centres (P, 2) [m], velocities (P, 2) [m/s], radii (P,) [m] -> (P,) [m].
    """
    P = len(z)
    arrays = [
        np.ascontiguousarray(np.broadcast_to(a, shape), dtype=float)
        for a, shape in ((z, (P, 3)), (centres, (P, 2)), (velocities, (P, 2)), (radii, (P,)))
    ]
    commands = np.ascontiguousarray(input_grid(tables.spec))
    steps = round(duration_s / tables.spec.dt)
    return _escape_rollouts(tables._lookup, tables.speeds_array, *arrays, commands, tables.spec.dt, hold_steps, steps)


@cache.compiled(parallel=True)
def _escape_rollouts(lookup, speeds, z, centres, velocities, radii, commands, dt, hold, steps):
    P, C = z.shape[0], commands.shape[0]
    worst = np.full(P, np.inf)
    for n in numba.prange(P):
        x, y, theta, cx, cy = z[n, 0], z[n, 1], z[n, 2], centres[n, 0], centres[n, 1]
        vx, vy = velocities[n, 0], velocities[n, 1]
        firsts, centre = np.empty((C, 3)), np.empty((1, 2))
        for _ in range(steps):
            for a in range(C):
                firsts[a, 0], firsts[a, 1], firsts[a, 2] = _euler_step(x, y, theta, commands[a, 0], commands[a, 1], dt)
            cx, cy = cx + dt * vx, cy + dt * vy
            centre[0, 0], centre[0, 1] = cx, cy
            scores = _escape_scores(
                lookup, speeds, firsts, commands, centre, velocities[n : n + 1], radii[n : n + 1], dt, hold
            )
            best = np.argmax(scores)
            x, y, theta = firsts[best, 0], firsts[best, 1], firsts[best, 2]
            worst[n] = min(worst[n], np.hypot(x - cx, y - cy) - radii[n])
            if (x - cx) * vx + (y - cy) * vy < -(radii[n] + PASSED_M) * np.hypot(vx, vy):
                break  # behind the obstacle, which moves away from the robot for good
    return worst


def discrete_margin(
    tables: KernelTables, *, samples: int = ROLLOUTS, duration_s: float = ROLLOUT_S, seed: int = ROLLOUT_SEED
) -> tuple[float, dict]:
    """delta [m], and a report: per margin m, how many sampled rollouts started at V >= m left the safe set.

    Every level set {V >= m} is itself a continuous-time kernel (of radius R + m), so one-step invariance
    cannot hold for any m on a sampled plant: near its boundary the best held input loses up to ~0.02 m of V in
    a step. What must hold is viability: from V >= delta the discrete plant, holding each input for dt, stays
    out of the keep-out circle for good. Each sample is rolled out for ``duration_s`` with the kernel's escape
    policy (``escape_rollouts``), the fallback's, obstacle at constant velocity; the distance is checked at every
    sample. Half the states are drawn 0 - 1.5 m outside the keep-out circle, at the table speeds and midway
    between them (where the query takes the conservative neighbour); half on the ridge dead ahead of a moving
    obstacle (``ridge_states``), where a policy must choose a side.
    """
    spec = tables.spec
    rng = np.random.default_rng(seed)
    around, ahead = samples - samples // 2, samples // 2
    mids = [0.5 * (a + b) for a, b in zip(spec.speeds[:-1], spec.speeds[1:], strict=True)]
    speeds = rng.choice(np.array(list(spec.speeds) + mids), around)
    radius = rng.uniform(*RADII, around)
    distance = radius + rng.uniform(*ROLLOUT_DISTANCE, around)
    bearing = rng.uniform(-np.pi, np.pi, around)
    z = np.column_stack([distance * np.cos(bearing), distance * np.sin(bearing), rng.uniform(-np.pi, np.pi, around)])
    ridge = ridge_states(tables, samples=ahead, seed=seed)
    z, radius = np.vstack([z, ridge[:, :3]]), np.r_[radius, ridge[:, 3]]
    velocity = np.column_stack([np.r_[speeds, ridge[:, 4]], np.zeros(samples)])
    start, _, _ = pair_values(tables, z, np.zeros((samples, 2)), velocity, radius)
    worst = escape_rollouts(tables, z, np.zeros((samples, 2)), velocity, radius, duration_s=duration_s)
    worst = np.minimum(worst, np.linalg.norm(z[:, :2], axis=1) - radius)
    failures = {m: int(np.sum((start >= m) & (worst < 0.0))) for m in MARGIN_LADDER}
    on_ridge = np.arange(samples) >= around
    delta = next((m for m in MARGIN_LADDER if failures[m] == 0), float("inf"))
    outside = start < -tables.interpolation_error
    return delta, {
        "samples": samples,
        "ridge_samples": ahead,
        "duration_s": duration_s,
        "left_safe_set_from_V_at_least": {str(m): n for m, n in failures.items()},
        "left_from_the_ridge_from_V_at_least": {
            str(m): int(np.sum(on_ridge & (start >= m) & (worst < 0.0))) for m in MARGIN_LADDER
        },
        "started_outside": int(outside.sum()),  # the check is not vacuous: these mostly do leave
        "started_outside_and_left": int(np.sum(outside & (worst < 0.0))),
    }
