"""Build the viability-kernel tables (the discrete plant's fixed point, viability/discrete.py), and check them.

Only `drake-mpccbf kernels`, the verification and the tests import this module; the controller reads the tables
(viability/kernel.py). Per table the fixed point is iterated to the end (no tolerance: it stops exactly), and the
report says, per speed interval, the sweeps it took and the share of states near the obstacle it calls inside.

Besides the build, two checks that do not take the proof's word for it:

- ``continuous_avoid_value``: W of the continuous-time plant with any input of the polygon (hj-reachability, JAX,
  the test extra), to which the discrete kernel must be a subset (less freedom, same obstacle);
- ``fallback_rollouts``: the discrete plant driven by the kernel's escape policy for a long time, from states
  drawn anywhere, or on the ridge dead ahead of a moving obstacle (``ridge_states``), where a policy must choose a
  side.
"""

from __future__ import annotations

import dataclasses as dc
import math
import os
import time
from pathlib import Path

import numba
import numpy as np

from drake_mpccbf import cache
from drake_mpccbf.viability.discrete import discrete_kernel
from drake_mpccbf.viability.kernel import (
    W_RESOLUTION,
    KernelSpec,
    KernelTables,
    _proven_w,
    _segment_distance,
    _table_of,
    proven_pair_values,
    quantised,
)

PASSED_M = 0.05  # [m] a rollout ends once the robot is this far behind its obstacle's keep-out circle
RIDGE_ROUNDS = 50  # of drawing 4 x samples candidates
RIDGE_AHEAD = (0.0, 1.0)  # [m] how far ahead of the keep-out circle ridge states lie
RADII = (0.25, 0.8)  # keep-out radii the checks draw [m]
INSIDE_DISTANCE = (0.0, 1.0)  # [m] the report's share of inside states: this far outside a 0.45 m keep-out
CONTINUOUS = {"accuracy": "high", "step_s": 1.0, "tolerance_m": 1e-4, "max_horizon_s": 120.0}  # hj's solve

# Memory of a build, for `kernels` to refuse a grid the machine cannot hold before it starts: the tables in
# float64 with a few copies, and the process with pydrake and matplotlib (measured: ~700 MB).
TABLE_COPIES = 4
FIXED_BYTES = 700 * 2**20
MEMORY_FRACTION = 0.5  # refuse a build estimated above this fraction of the machine's memory


def build_settings() -> dict:
    """What ``build_tables`` does besides the spec, JSON-ready: stored in each table file (``KernelTables.build``)."""
    return {
        "method": "greatest fixed point of the cell abstraction's safety game (viability/discrete.py)",
        "successors": "interval bounds of eq. (1) over each cell and speed interval, widened by 1e-9 cells",
        "clearance": "least ||p|| over the bounding box of each step's path",
        "outside_box": "behind or beside: the box's half width (standing still); ahead: -inf",
        "quantum_m": W_RESOLUTION,
        "rounding": "down",
        "nodes": "the proven W at each node at the interval's top speed (the smooth query's values)",
    }


def theta_edges(spec: KernelSpec) -> np.ndarray:
    """The cells' edges along theta, shape (nt + 1,) [rad]: -pi, then every 2 pi / nt."""
    nt = spec.shape[2]
    return -np.pi + 2.0 * np.pi / nt * np.arange(nt + 1)


def memory_estimate(spec: KernelSpec) -> int:
    """The peak memory of ``build_tables(spec)`` [bytes]."""
    return FIXED_BYTES + TABLE_COPIES * 8 * len(spec.speeds) * math.prod(spec.shape)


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


def build_tables(spec: KernelSpec, *, progress: bool = True) -> tuple[KernelTables, dict]:
    """All of ``spec``'s tables, and a report of the build (JSON-ready)."""
    from tqdm import tqdm

    from drake_mpccbf.viability.kernel import input_grid

    if not np.any(np.all(np.isclose(input_grid(spec), 0.0), axis=1)):
        raise ValueError(f"the input set {spec.input_vertices} must contain standing still, (0, 0)")
    started = time.perf_counter()
    nx, ny, nt = spec.shape
    x, y = np.linspace(-spec.box, spec.box, nx), np.linspace(-spec.box, spec.box, ny)
    edges = theta_edges(spec)
    cells, sweeps, seconds = [], [], []
    bar = tqdm(range(len(spec.speeds)), desc="kernels", unit="table", disable=not progress)
    for table in bar:
        interval = (0.0, 0.0) if table == 0 else (spec.speeds[table - 1], spec.speeds[table])
        bar.set_postfix_str(f"s in [{interval[0]:.2f}, {interval[1]:.2f}] m/s")
        began = time.perf_counter()
        W, _, count = discrete_kernel(x, y, edges, input_grid(spec), holds=spec.holds, dt=spec.dt, speed_range=interval)
        cells.append(quantised(W) * W_RESOLUTION)
        sweeps.append(count)
        seconds.append(time.perf_counter() - began)
    bar.close()
    cells = np.array(cells)
    tables = KernelTables(spec, x, y, edges[:-1], cells, np.zeros((len(cells), nx, ny, nt)), np.array(sweeps), {})
    tables = dc.replace(tables, nodes=node_values(tables), build=build_settings())
    inside = inside_fractions(tables, radius=0.45)
    report = {
        "key": spec.key(),
        "spec": dc.asdict(spec),
        "tables": [
            {
                "speeds_mps": list(tables.speed_interval(t)),
                "sweeps": int(sweeps[t]),
                "build_s": seconds[t],
                "inside_fraction_R045": inside[t],
            }
            for t in range(len(spec.speeds))
        ],
        "build": tables.build,
        "build_s": time.perf_counter() - started,
    }
    return tables, report


def node_values(tables: KernelTables) -> np.ndarray:
    """The proven W at every node of the grid, per table at its interval's top speed (the static table: ||p||),
    shape (S, nx, ny, nt) [m]: what the smooth query interpolates."""
    tops = np.array([tables.speed_interval(t)[1] for t in range(len(tables.spec.speeds))])
    return _node_values(tables._proof, tables.speeds_array, tables.x, tables.y, tables.theta, tops)


@cache.compiled(parallel=True)
def _node_values(proof, speeds, x, y, theta, tops):
    S, nx, ny, nt = len(tops), len(x), len(y), len(theta)
    nodes = np.empty((S, nx, ny, nt))
    for n in numba.prange(S * nx):
        t, i = n // nx, n % nx
        for j in range(ny):
            for k in range(nt):
                nodes[t, i, j, k] = _proven_w(proof, x[i], y[j], theta[k], tops[t], t)
    return nodes


def inside_fractions(tables: KernelTables, *, radius: float, samples: int = 20_000, seed: int = 0) -> list[float]:
    """Per table, the share of states 0 - 1 m outside a keep-out circle of ``radius`` [m] whose proven V >= 0
    (at the interval's top speed)."""
    rng = np.random.default_rng(seed)
    distance = radius + rng.uniform(*INSIDE_DISTANCE, samples)
    bearing = rng.uniform(-np.pi, np.pi, samples)
    z = np.column_stack([distance * np.cos(bearing), distance * np.sin(bearing), rng.uniform(-np.pi, np.pi, samples)])
    shares = []
    for t in range(len(tables.spec.speeds)):
        velocity = np.column_stack([np.full(samples, tables.speed_interval(t)[1]), np.zeros(samples)])
        V = proven_pair_values(tables, z, np.zeros((samples, 2)), velocity, np.full(samples, radius))
        shares.append(float(np.mean(V >= 0.0)))
    return shares


def _hj():
    import hj_reachability as hj  # noqa: PLC0415 (JAX loads only for the continuous reference)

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
    settings = hj.SolverSettings.with_accuracy(
        CONTINUOUS["accuracy"], hamiltonian_postprocessor=hj.solver.backwards_reachable_tube
    )
    return grid, RelativeUnicycle(), settings


def continuous_avoid_value(
    spec: KernelSpec, speed: float, *, shape: tuple[int, int, int] | None = None
) -> tuple[list[np.ndarray], np.ndarray, float, float]:
    """The continuous-time plant's W for one obstacle speed [m/s], any input of the polygon (hj-reachability: the
    HJ variational inequality min(||p|| - W, dW/dt + max_u dW/dx . f(x, u)) = 0, stepped a second at a time until
    it changes by less than ``CONTINUOUS["tolerance_m"]``): (coordinate vectors, W at the nodes (nx, ny, nt),
    residual [m], horizon [s])."""
    import jax.numpy as jnp

    hj = _hj()
    grid, dynamics, settings = _problem(spec, speed, shape or spec.shape)
    values = jnp.linalg.norm(grid.states[..., :2], axis=-1)
    horizon, residual, step = 0.0, np.inf, CONTINUOUS["step_s"]
    while residual >= CONTINUOUS["tolerance_m"] and horizon < CONTINUOUS["max_horizon_s"]:
        stepped = hj.step(settings, dynamics, grid, -horizon, values, -horizon - step, progress_bar=False)
        residual = float(jnp.max(jnp.abs(stepped - values)))
        values, horizon = stepped, horizon + step
    return [np.asarray(c) for c in grid.coordinate_vectors], np.asarray(values, dtype=float), residual, horizon


def ridge_states(
    tables: KernelTables, *, samples: int, seed: int, speeds: np.ndarray | None = None, band: tuple = (0.0, 0.1)
) -> np.ndarray:
    """States on the ridge dead ahead of a moving obstacle, where the escape must choose a side: in the obstacle's
    frame (at the origin, moving along +x), the robot ``RIDGE_AHEAD`` [m] ahead of the keep-out circle and within
    0.4 (R + 0.3) of its path, any heading, with the proven V in ``band`` [m]. Shape (samples, 5): x, y, theta, R [m],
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
        V = proven_pair_values(tables, z, np.zeros((n, 2)), np.column_stack([s, np.zeros(n)]), R)
        keep = (V >= band[0]) & (V < band[1])
        found.append(np.column_stack([z, R, s])[keep])
        count += int(keep.sum())
    return np.vstack(found)[:samples]


def fallback_rollouts(
    tables: KernelTables,
    z: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    *,
    duration_s: float,
) -> np.ndarray:
    """The deepest approach to the keep-out circle [m] (min over the samples and the straight paths between them of
    ||p - c|| - R; < 0: entered) of P robots each alone with one obstacle (at the origin, moving at constant
    velocity), driven by the kernel's escape policy on the discrete plant (eq. (1), dt, commands held): at each
    step the command of ``input_grid`` whose next state has the largest proven V (``SafetyContext.kernel_escape``
    with one obstacle). Each runs for ``duration_s`` or until the obstacle has passed (the robot ``PASSED_M``
    behind its keep-out circle).

    z (P, 3) [m, rad], velocities (P, 2) [m/s], radii (P,) [m] -> (P,) [m].
    """
    P = len(z)
    z, velocities, radii = (
        np.ascontiguousarray(np.broadcast_to(a, shape), dtype=float)
        for a, shape in ((z, (P, 3)), (velocities, (P, 2)), (radii, (P,)))
    )
    steps = round(duration_s / tables.spec.dt)
    return _fallback_rollouts(tables._proof, tables.speeds_array, z, velocities, radii, steps)


@cache.compiled(parallel=True)
def _fallback_rollouts(proof, speeds, z, velocities, radii, steps):
    commands, dt = proof[8], proof[10]
    P, C = z.shape[0], commands.shape[0]
    worst = np.full(P, np.inf)
    for n in numba.prange(P):
        # In the obstacle's frame (velocity along +x): the plant's step is exact there.
        vx, vy = velocities[n, 0], velocities[n, 1]
        speed, phi = np.hypot(vx, vy), np.arctan2(vy, vx)
        cos, sin = np.cos(phi), np.sin(phi)
        x, y, theta = cos * z[n, 0] + sin * z[n, 1], cos * z[n, 1] - sin * z[n, 0], z[n, 2] - phi
        table = _table_of(speeds, min(speed, speeds[-1]))
        worst[n] = np.hypot(x, y) - radii[n]
        for _ in range(steps):
            best, bx, by, bt = -np.inf, x, y, theta
            for c in range(C):
                x1 = x + dt * (commands[c, 0] * np.cos(theta)) - dt * speed
                y1 = y + dt * (commands[c, 0] * np.sin(theta))
                t1 = theta + dt * commands[c, 1]
                value = _proven_w(proof, x1, y1, t1, speed, table)
                if value > best:
                    best, bx, by, bt = value, x1, y1, t1
            worst[n] = min(worst[n], _segment_distance(x, y, bx, by) - radii[n])
            x, y, theta = bx, by, bt
            if x < -(radii[n] + PASSED_M) and speed > 0.0:
                break  # behind the obstacle, which moves away from the robot for good
    return worst
