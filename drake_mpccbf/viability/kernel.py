"""The viability kernel of one moving obstacle: tables of proven cell values W, and the queries the controller
makes of them (numpy, numba).

For a robot z = (x, y, theta) and one circular obstacle moving at constant velocity, take the obstacle's frame
with its velocity along +x: relative position p (2,) [m] and relative heading theta - phi, where phi is the
direction of motion (0 for a static obstacle). W is the distance from the obstacle's centre the robot can keep for
good on the discrete plant (eq. (1), commands of ``input_grid`` held for dt), whatever the obstacle's speed within a
table's interval. viability/discrete.py computes it per cell of a grid, by a fixed point that proves it (its
docstring states the argument); for a keep-out radius R, V = W - R >= 0 is the kernel, one table per speed interval
serving every radius, robust margin and tube.

Two queries, one proven and one smooth:

- ``proven_values``: V_cert(z) = max over the grid's commands u and m <= max hold of min(the clearance of the path
  holding u for m steps, W of the cell reached) - R. Its witness's first command never lowers it (docs/design/
  viability.md): {V_cert >= 0} is invariant, and the escape policy (``SafetyContext.kernel_escape``) and the check
  keep it. Pairwise: with several obstacles nothing is proven.
- ``viability_values``: a trilinear interpolant of V_cert at the grid's nodes (stored with the tables), smooth
  enough to linearise: the MPC's rows and the CBVF-QP use it and its gradient. It proves nothing: between nodes it
  may exceed V_cert, and the check that every command passes judges V_cert.

Speeds: table 0 is the static obstacle (speed 0), table t >= 1 every speed in (speeds[t - 1], speeds[t]]. Above the
top speed there is no table: the query takes the top table's W less ``BEYOND_PENALTY_S`` per m/s of excess speed
(a stated rule, not a kernel: continuous at the top speed, and a faster obstacle never makes a state look safer),
flags it (``beyond_tables``) and warns once. Outside the grid's box: behind the obstacle W is ||p||, beside it |y|
(proven: standing still keeps them); more than the box ahead of it, the nearest cell's W, which is not proven (the
obstacle is then at least (box - R) / s away in time). A static obstacle needs no table: W = ||p|| exactly.

Over 500 lines: the tables' file (saved, checked, loaded), where they are found, and their compiled queries,
which must agree on the grid's layout, stay in one module.
"""

from __future__ import annotations

import dataclasses as dc
import functools
import hashlib
import json
import os
import typing
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from drake_mpccbf import cache
from drake_mpccbf.barriers import dcbf_residual

if typing.TYPE_CHECKING:
    from drake_mpccbf.config.schema import ControllerConfig
    from drake_mpccbf.robot.limits import RobotLimits

TABLE_VERSION = 3  # bump when the meaning of a table changes: old files are then rebuilt, never reused
FILE_FORMAT = 3  # a table file's layout: its spec, build settings and the sha256 of both and of its arrays
SHIPPED = Path(__file__).with_name("tables")  # the default tables, built by `drake-mpccbf kernels`
W_RESOLUTION = 1e-4  # [m] W is stored as uint16 multiples of this, rounded down (at most the box's diagonal)
BEYOND_PENALTY_S = 2.0  # [s] above the top table's speed, W loses this much per m/s of excess speed
TOP_SLACK = 1e-9  # [m/s] a speed this little above the top one counts as the top (a velocity's norm rounds)
EDGE_NODES = 2  # the slope bounds leave out this many nodes along the box's edge (``KernelTables.slopes``)
ON_EDGE = 1e-9  # [cells] a point this near a cell's face takes the smaller W of the cells on both sides
_ARRAYS = ("x", "y", "theta", "cells", "nodes", "sweeps")


@dc.dataclass(frozen=True)
class KernelSpec:
    """Everything a set of tables depends on: it names the file they are cached in.

    Attributes:
      input_vertices: the admissible inputs [v, omega] as a convex polygon, shape (P, 2) [m/s, rad/s]; it must
        contain v = 0 (standing still: what makes W outside the box proven).
      dt: the discrete plant's sample period [s].
      speeds: the speed intervals' ends, increasing from 0 [m/s]: table 0 is speed 0, table t >= 1 covers
        (speeds[t - 1], speeds[t]].
      box: the grid's half width in x and y [m].
      shape: grid nodes in x, y and theta (cells: one fewer in x and y; theta periodic).
      holds: how many steps a command may be held, per move of the fixed point (a move shorter than a cell
        lets the abstraction's uncertainty stall every escape).
      input_grid: grid points in v and omega of the commands (``input_grid``).
    """

    input_vertices: tuple[tuple[float, float], ...]
    dt: float = 0.1
    speeds: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(11))
    box: float = 3.0
    shape: tuple[int, int, int] = (121, 121, 72)
    holds: tuple[int, ...] = (1, 4, 8)
    input_grid: tuple[int, int] = (5, 9)

    def key(self) -> str:
        """A short hash of the spec and the table version."""
        text = json.dumps([TABLE_VERSION, dc.asdict(self)], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dc.dataclass(frozen=True)
class KernelTables:
    """The proven W of each grid cell per speed interval (viability/discrete.py), and the grid.

    Attributes:
      spec: what the tables were built for.
      x, y: node coordinates, shape (nx,), (ny,) [m]; theta: shape (nt,) [rad], periodic over 2 pi. Cell (i, j, k)
        is [x_i, x_i+1) x [y_j, y_j+1) x [theta_k, theta_k+1).
      cells: W per speed interval and cell, shape (S, nx - 1, ny - 1, nt) [m].
      nodes: the proven W (``proven_values``) at each node, at the interval's top speed, shape (S, nx, ny, nt) [m]:
        what the smooth query interpolates.
      sweeps: per table, the sweeps the fixed point took, shape (S,).
      build: the settings the build used (JSON-ready; ``viability.build.build_settings``), stored with the file.
    """

    spec: KernelSpec
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    cells: np.ndarray
    nodes: np.ndarray
    sweeps: np.ndarray
    build: Mapping = dc.field(default_factory=dict)

    @property
    def top_speed(self) -> float:
        return self.spec.speeds[-1]

    @functools.cached_property
    def speeds_array(self) -> np.ndarray:
        return np.asarray(self.spec.speeds, dtype=float)

    @functools.cached_property
    def commands(self) -> np.ndarray:
        """The commands the proof holds, shape (C, 2) [m/s, rad/s] (``input_grid``)."""
        return input_grid(self.spec)

    def speed_interval(self, table: int) -> tuple[float, float]:
        """The speeds table ``table`` covers [m/s]: (0, 0) for table 0, else (speeds[t - 1], speeds[t])."""
        speeds = self.spec.speeds
        return (0.0, 0.0) if table == 0 else (speeds[table - 1], speeds[table])

    def save(self, path: Path) -> Path:
        """Write the tables as one compressed .npz, W rounded down to ``W_RESOLUTION`` (0.1 mm: rounding down keeps
        the fixed point's inequalities, which ``verification.certificate`` checks on the stored values), with the
        spec, the build settings and a sha256 of all of it, which ``load`` checks. The file appears whole or not at
        all (written beside it, then renamed)."""
        path = Path(path)
        top = float(np.max(self.cells, initial=0.0))
        if not top <= np.iinfo(np.uint16).max * W_RESOLUTION:
            raise ValueError(
                f"W must be finite and at most {np.iinfo(np.uint16).max * W_RESOLUTION:.4f} m to be "
                f"stored; its largest value is {top} m (a smaller box)"
            )
        entries = {
            "format": FILE_FORMAT,
            "table_version": TABLE_VERSION,
            "spec": json.dumps(dc.asdict(self.spec)),
            "build": json.dumps(self.build, sort_keys=True),
            "x": self.x,
            "y": self.y,
            "theta": self.theta,
            "cells": quantised(self.cells),
            "nodes": quantised(self.nodes),
            "sweeps": self.sweeps,
        }
        entries = {name: np.asarray(value) for name, value in entries.items()}
        entries["sha256"] = np.asarray(_checksum(entries))
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.part")  # open(): the umask's mode
        try:
            with open(partial, "xb") as file:
                np.savez_compressed(file, **entries)
            os.replace(partial, path)
        finally:
            partial.unlink(missing_ok=True)
        return path

    @staticmethod
    def load(path: Path, *, spec: KernelSpec | None = None) -> KernelTables:
        """The tables in the file ``path``, checked: its sha256, its arrays against its own spec, and that spec
        against ``spec`` when given. A damaged file, or one built for another spec, raises
        ``KernelTablesInvalid`` (a ``ValueError``), whose message names the file and what is wrong."""
        path = Path(path)
        stored = _read_table_file(path)
        try:
            stored_spec, build = _checked(path, stored)
            x, y, theta = (stored[n].astype(float) for n in ("x", "y", "theta"))
            sweeps = stored["sweeps"].astype(np.int64)
        except KernelTablesInvalid:
            raise
        except (ValueError, TypeError, KeyError) as error:  # entries of the wrong kind in a well-formed archive
            raise _invalid(path, f"its entries cannot be read ({type(error).__name__}: {error})") from error
        if spec is not None and stored_spec != spec:
            differences = "; ".join(
                f"{f.name} {getattr(stored_spec, f.name)} (asked: {getattr(spec, f.name)})"
                for f in dc.fields(KernelSpec)
                if getattr(stored_spec, f.name) != getattr(spec, f.name)
            )
            raise _invalid(path, f"it was built for another spec, not the one its name stands for: {differences}")
        cells, nodes = (stored[name] * W_RESOLUTION for name in ("cells", "nodes"))
        return KernelTables(stored_spec, x, y, theta, cells, nodes, sweeps, build)

    @functools.cached_property
    def slopes(self) -> np.ndarray:
        """Per table, bounds on how fast the smooth interpolant (``viability_values``) changes: with the robot's
        position [1] and heading [m/rad], shape (S, 2). Trilinear interpolation's slope along an axis is a blend
        of the grid's differences along it, so the largest difference over the spacing bounds it; the position's
        is the norm of the x and y ones. Taken over the nodes at least ``EDGE_NODES`` inside the box's edge, where
        the proof's outside rules (standing still beside or behind, the nearest cell ahead) leave steps that are
        not the kernel's. The static table's are exact: W = ||p||."""
        inner = self.nodes[:, EDGE_NODES:-EDGE_NODES, EDGE_NODES:-EDGE_NODES]
        spacing = self.x[1] - self.x[0], self.y[1] - self.y[0], 2.0 * np.pi / self.nodes.shape[3]
        periodic = np.concatenate([inner, inner[..., :1]], axis=3)
        x, y, theta = (np.abs(np.diff(periodic, axis=a + 1)).max(axis=(1, 2, 3)) / h for a, h in enumerate(spacing))
        slopes = np.column_stack([np.hypot(x, y), theta])
        slopes[0] = (1.0, 0.0)
        return slopes

    def tables_for(self, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The table each obstacle's velocity (M, 2) [m/s] picks, shape (M,) (above the top speed: the top one), and
        whether it is beyond the top speed, shape (M,): the queries' own rule (``_speed_table``)."""
        picked = [
            _speed_table(self.speeds_array, float(s)) for s in np.linalg.norm(np.reshape(velocities, (-1, 2)), axis=1)
        ]
        tables = np.array([t for t, _ in picked], dtype=np.int64)
        return tables, np.array([excess > 0.0 for _, excess in picked], dtype=bool)

    def slopes_for(self, velocities: np.ndarray) -> np.ndarray:
        """The ``slopes`` of the table each obstacle's velocity (M, 2) [m/s] picks, shape (M, 2)."""
        return self.slopes[self.tables_for(velocities)[0]]

    @functools.cached_property
    def _lookup(self) -> tuple:
        """The arguments of ``_trilinear`` that describe the grid: the node values flat with theta's first slice
        repeated at its end (no wrap-around in the lookup), the grid's shape, origin and spacing."""
        padded = np.ascontiguousarray(np.concatenate([self.nodes, self.nodes[..., :1]], axis=3)).reshape(-1)
        nx, ny, nt = self.nodes.shape[1:]
        spacing = (self.x[1] - self.x[0], self.y[1] - self.y[0], 2.0 * np.pi / nt)
        return padded, nx, ny, nt, *(float(a) for a in (self.x[0], self.y[0], self.theta[0], *spacing))

    @functools.cached_property
    def _proof(self) -> tuple:
        """The arguments of the proven query (``_proven_w``): the cells, the grid's origin and spacing, the box,
        the commands, the longest hold and dt."""
        spacing = (self.x[1] - self.x[0], self.y[1] - self.y[0], 2.0 * np.pi / self.cells.shape[3])
        return (
            np.ascontiguousarray(self.cells),
            *(float(a) for a in (self.x[0], self.y[0], self.theta[0], *spacing)),
            float(self.spec.box),
            np.ascontiguousarray(self.commands),
            int(max(self.spec.holds)),
            float(self.spec.dt),
        )

    def w_and_gradient(self, p: np.ndarray, theta: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The smooth interpolant's W of table indices (P,) at p (P, 2) [m], theta (P,) [rad]; its gradient (P, 3).

        Outside the box, W at the nearest point of the box (continuous at its edge). The gradient is the
        interpolant's own (exact between grid points).
        """
        return _w_and_gradient(self._lookup, _plain(p), _plain(theta), _plain(table, np.int64))


def quantised(W: np.ndarray) -> np.ndarray:
    """W [m] as uint16 multiples of ``W_RESOLUTION``, rounded down: the stored value never exceeds W."""
    W = np.clip(W, 0.0, None)
    steps = np.floor(W / W_RESOLUTION)
    steps += (steps + 1) * W_RESOLUTION <= W  # the quotient rounded down a step: a stored value is stored again
    steps -= steps * W_RESOLUTION > W  # the product rounds up past W
    return steps.astype(np.uint16)


def input_grid(spec: KernelSpec, *, count: tuple[int, int] | None = None) -> np.ndarray:
    """Commands (C, 2): the polygon's vertices and the points of a grid over its bounding box inside it (a vertex on
    the grid once); the grid's points in v and omega are ``count``, by default ``spec.input_grid``: the commands
    the proof holds."""
    count = spec.input_grid if count is None else count
    vertices = np.asarray(spec.input_vertices, dtype=float)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    v, w = np.meshgrid(np.linspace(lo[0], hi[0], count[0]), np.linspace(lo[1], hi[1], count[1]), indexing="ij")
    grid = np.column_stack([v.ravel(), w.ravel()])
    edges = np.roll(vertices, -1, axis=0) - vertices
    cross = edges[None, :, 0] * (grid[:, None, 1] - vertices[None, :, 1]) - edges[None, :, 1] * (
        grid[:, None, 0] - vertices[None, :, 0]
    )
    inside = np.all(cross >= -1e-12, axis=1) | np.all(cross <= 1e-12, axis=1)
    vertex = np.any(np.all(np.abs(grid[:, None] - vertices[None]) < 1e-12, axis=2), axis=1)
    return np.vstack([vertices, grid[inside & ~vertex]])


def spec_for(limits: RobotLimits, dt: float) -> KernelSpec:
    """The spec of the tables for a robot's ``RobotLimits`` (its input polygon) and sample period dt [s]."""
    return KernelSpec(input_vertices=tuple(tuple(vertex) for vertex in limits.input_vertices().tolist()), dt=dt)


def barrier_tables(controller: ControllerConfig, limits: RobotLimits) -> KernelTables | None:
    """The tables a controller's barrier needs: ``load_tables`` for ``controller.barrier: viability`` (its
    ``ControllerConfig``, the robot's ``RobotLimits``), None for the distance barrier."""
    return load_tables(spec_for(limits, controller.dt)) if controller.barrier == "viability" else None


def cache_folder() -> Path:
    """Where `drake-mpccbf kernels` caches the tables it builds: the ``kernels`` subfolder of
    ``cache.cache_root()`` ($DRAKE_MPCCBF_CACHE, else $XDG_CACHE_HOME/drake_mpccbf, else ~/.cache/drake_mpccbf)."""
    return cache.cache_folder("kernels")


class BeyondTablesWarning(UserWarning):
    """An obstacle is faster than the top table: it gets the top table's value less a penalty, not a kernel's
    (shown once)."""


class KernelTablesMissing(FileNotFoundError):
    """No tables for a spec: build them with `drake-mpccbf kernels`; the message says which."""


class KernelTablesInvalid(KernelTablesMissing, ValueError):
    """A table file that cannot serve: damaged, truncated, not a table, or built for another spec than its name
    (key) says. The message names the file, what is wrong and how to rebuild it."""


@functools.lru_cache(maxsize=8)
def load_tables(spec: KernelSpec) -> KernelTables:
    """The tables of ``spec``: shipped with the package, or cached by `drake-mpccbf kernels`; each file is checked
    (``KernelTables.load``): a damaged one, or one built for another spec, raises ``KernelTablesInvalid``."""
    name = f"{spec.key()}.npz"
    try:
        folders = (SHIPPED, cache_folder())
    except OSError:  # no cache folder can be named (no HOME): the shipped tables only
        folders = (SHIPPED,)
    for folder in folders:
        if (folder / name).exists():
            return _ready(KernelTables.load(folder / name, spec=spec))
    raise KernelTablesMissing(
        f"no viability kernel tables for inputs {spec.input_vertices}, dt {spec.dt} s (key {spec.key()}): "
        "build them with `drake-mpccbf kernels --scenario ... --out DIR` (a minute or a few per input set)"
    )


def _ready(tables: KernelTables) -> KernelTables:
    """``tables`` with their first query done: the compiled query loaded from the cache (compiled, once per machine,
    where it is not there yet: seconds), the lookup grid built and the slope bounds the error bound uses
    (``slopes``) computed, so that the control loop's first step pays for none of them (0.25 s with a warm
    cache, 2.5 s without, on a 2-core x86 machine; the slopes 0.06 s)."""
    _values(tables, np.zeros((1, 3)), np.full((1, 1, 2), 1.0), np.zeros((1, 1, 2)), np.full((1, 1), 0.5))
    proven_values(tables, np.zeros((1, 3)), np.full((1, 2), 1.0), np.zeros((1, 2)), np.full(1, 0.5))
    _ = tables.slopes  # a cached property: computed here, once
    return tables


def find_tables(spec: KernelSpec) -> KernelTables | None:
    """``load_tables(spec)``, or None where no tables were built for it (a damaged file still raises)."""
    try:
        return load_tables(spec)
    except KernelTablesInvalid:
        raise
    except KernelTablesMissing:
        return None


def _checksum(entries: Mapping[str, np.ndarray]) -> str:
    """sha256 of a table file's entries (but its own): each one's name, dtype, shape and bytes, by name."""
    digest = hashlib.sha256()
    for name in sorted(set(entries) - {"sha256"}):
        value = np.ascontiguousarray(entries[name])
        digest.update(f"{name}\0{value.dtype.str}\0{value.shape}\0".encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def _invalid(path: Path, what: str) -> KernelTablesInvalid:
    how = (
        "reinstall drake_mpccbf, or rebuild them with `drake-mpccbf kernels --package`"
        if path.parent.resolve() == SHIPPED.resolve()
        else "delete it, or rebuild it with `drake-mpccbf kernels`"
    )
    return KernelTablesInvalid(f"viability kernel tables {path}: {what}; {how}")


def _read_table_file(path: Path) -> dict[str, np.ndarray]:
    """Every entry of a table file, or ``KernelTablesInvalid`` where it cannot be read."""
    if not path.is_file():
        raise KernelTablesMissing(f"no viability kernel tables at {path}: build them with `drake-mpccbf kernels`")
    if not zipfile.is_zipfile(path):
        raise _invalid(path, "not an .npz archive (damaged, or another kind of file)")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except Exception as error:  # whatever a truncated or damaged archive makes zipfile, zlib or numpy raise
        raise _invalid(path, f"cannot be read ({type(error).__name__}: {error}); damaged or truncated") from error


def _checked(path: Path, stored: Mapping[str, np.ndarray]) -> tuple[KernelSpec, dict]:
    """A table file's own spec and build settings, once its checksum and layout are checked (an entry of the wrong
    kind raises ValueError, TypeError or KeyError)."""
    if "sha256" not in stored or "format" not in stored:
        raise _invalid(path, "it has no checksum (written by an older drake_mpccbf, or not a table file)")
    if stored["format"].shape != () or int(stored["format"]) != FILE_FORMAT:
        raise _invalid(path, f"file format {stored['format']}, this drake_mpccbf reads format {FILE_FORMAT}")
    missing = sorted({"table_version", "spec", "build", *_ARRAYS} - set(stored))
    if missing:
        raise _invalid(path, f"it lacks {', '.join(missing)}")
    if str(stored["sha256"]) != _checksum(stored):
        raise _invalid(path, "its contents do not match its sha256 checksum (damaged or edited)")
    if int(stored["table_version"]) != TABLE_VERSION:
        raise _invalid(path, f"table version {stored['table_version']}, this drake_mpccbf needs {TABLE_VERSION}")
    raw, build = json.loads(str(stored["spec"])), json.loads(str(stored["build"]))
    spec = KernelSpec(
        input_vertices=tuple(tuple(float(a) for a in v) for v in raw["input_vertices"]),
        dt=float(raw["dt"]),
        speeds=tuple(float(s) for s in raw["speeds"]),
        box=float(raw["box"]),
        shape=tuple(int(n) for n in raw["shape"]),
        holds=tuple(int(n) for n in raw["holds"]),
        input_grid=tuple(int(n) for n in raw["input_grid"]),
    )
    S, (nx, ny, nt) = len(spec.speeds), spec.shape
    expected = {
        "x": (nx,),
        "y": (ny,),
        "theta": (nt,),
        "cells": (S, nx - 1, ny - 1, nt),
        "nodes": (S, nx, ny, nt),
        "sweeps": (S,),
    }
    wrong = [
        f"{name} {stored[name].shape} (its spec: {shape})"
        for name, shape in expected.items()
        if stored[name].shape != shape
    ]
    if wrong or stored["cells"].dtype != np.uint16 or stored["nodes"].dtype != np.uint16:
        raise _invalid(path, f"its arrays do not fit its spec: {', '.join(wrong) or 'W is not uint16'}")
    return spec, build


@dc.dataclass(frozen=True)
class ViabilityValues:
    """V and dV/dz of a robot against each obstacle.

    Attributes:
      V: the smooth interpolant's W - R, shape (K, M) [m]; ``proven_values``' V at the nodes, interpolated.
      gradient: dV/dz with respect to the robot's (x, y, theta), shape (K, M, 3) [1, 1, m/rad].
      beyond_tables: obstacles faster than the top table (V is then the top table's, less a penalty), shape (M,).
    """

    V: np.ndarray
    gradient: np.ndarray
    beyond_tables: np.ndarray


def viability_values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> ViabilityValues:
    """The smooth V and dV/dz of robot poses z (K, 3) against M obstacles, for optimisation.

    centres (K, M, 2) or (M, 2) [m] at the poses' times, velocities (M, 2) [m/s], keep-out radii (M,) [m].
    """
    z, centres, velocities, radii = _shaped(z, centres, velocities, radii)
    V, gradient, beyond = _values(tables, z, centres, velocities, radii)
    return ViabilityValues(V, gradient, beyond.any(axis=0))


def proven_values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """The proven V (K, M) [m] of robot poses z (K, 3) against M obstacles (see the module docstring): >= 0 is
    inside the kernel, and some command of ``input_grid`` does not lower it one step later.

    centres (K, M, 2) or (M, 2) [m] at the poses' times, velocities (M, 2) [m/s], keep-out radii (M,) [m].
    """
    z, centres, velocities, radii = _shaped(z, centres, velocities, radii)
    V, beyond = _proven_loop(tables._proof, tables.speeds_array, z, centres, velocities, radii)
    _warn_beyond(tables, beyond)
    return V


def proven_pair_values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """The proven V (P,) [m] of P (pose, obstacle) pairs: z (P, 3), centres (P, 2) [m], velocities (P, 2) [m/s],
    radii (P,) [m]."""
    z, centres, velocities, radii = _pairs(z, centres, velocities, radii)
    V, beyond = _proven_loop(tables._proof, tables.speeds_array, z, centres, velocities, radii)
    _warn_beyond(tables, beyond)
    return V[:, 0]


def decay_from(proven: np.ndarray, smooth: np.ndarray) -> np.ndarray:
    """The value now that the one-step condition (19) on the proven V decays from [m], elementwise: the smaller
    of the proven and the smooth V, and 0 where the proven V is >= 0 and the smooth one is not; the proven V
    outside the kernel.

    The proven V is a maximum of cell values, so it falls in steps where the smooth V the MPC plans with falls
    gradually; (19) from the smooth value asks a step of the proven V no more than the plan's own rows do. Where
    the proven V now is >= 0 the value is >= 0, so a command meeting (19) keeps the proven V >= 0: the kernel stays
    invariant, and the witness, which never lowers the proven V, still meets it.
    """
    proven = np.asarray(proven, dtype=float)
    return np.where(proven >= 0.0, np.maximum(np.minimum(proven, smooth), 0.0), proven)


def decay_start(
    tables: KernelTables,
    proven: np.ndarray,
    z: np.ndarray,
    centres: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
) -> np.ndarray:
    """``decay_from`` at pose z (3,): the proven V there, ``proven`` (..., M) [m], and the smooth V it takes against
    centres (M, 2) moving at velocities (M, 2) with keep-out radii (M,) [m]; shape of ``proven``."""
    smooth = viability_values(tables, np.asarray(z, dtype=float)[None], centres, velocities, radii).V[0]
    return decay_from(proven, smooth)


def proven_step_residuals(
    tables: KernelTables,
    z: np.ndarray,
    next_poses: np.ndarray,
    centres: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    gamma: float,
) -> np.ndarray:
    """(19) on the proven V, decaying from ``decay_start``, from pose z (3,) to each of ``next_poses`` (C, 3) one
    step later: shape (C, M) [m]. centres (2, M, 2) [m] now and then, velocities (M, 2) [m/s], keep-out radii (M,)."""
    z = np.asarray(z, dtype=float)
    now = proven_values(tables, z[None], centres[0], velocities, radii)
    now = decay_start(tables, now, z, centres[0], velocities, radii)
    return dcbf_residual(now, proven_values(tables, next_poses, centres[1], velocities, radii), gamma)


def escape_scores(
    tables: KernelTables, firsts: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """The kernel escape's score of each first command [m]: from the pose one step after it, the best over the
    grid's commands held 1 .. the longest hold steps of the worst, over the obstacles, of min(the path's clearance,
    W where it ends) - R. With one obstacle it is the proven V one step later; with several the same continuation
    must serve them all (the pairwise kernels do not: two obstacles can close a gap each leaves open).

    Args:
      firsts: the pose one step after each first command, shape (C, 3).
      centres: the obstacles' centres at that time, shape (M, 2) [m].
      velocities: their velocities, shape (M, 2) [m/s].
      radii: their keep-out radii, shape (M,) [m].

    Returns:
      Shape (C,) [m]; -inf where an input is not finite; +inf with no obstacle.
    """
    firsts, M = _plain(firsts).reshape(-1, 3), len(np.atleast_1d(radii))
    centres, velocities = _plain(centres).reshape(M, 2), _plain(velocities).reshape(M, 2)
    radii = _plain(np.broadcast_to(radii, (M,)))
    if not (np.all(np.isfinite(centres)) and np.all(np.isfinite(velocities)) and np.all(np.isfinite(radii))):
        return np.full(len(firsts), -np.inf)
    scores = _escape_scores(tables._proof, tables.speeds_array, firsts, centres, velocities, radii)
    return np.where(np.all(np.isfinite(firsts), axis=1), scores, -np.inf)


def _shaped(z, centres, velocities, radii) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """z (K, 3), centres (1 or K, M, 2), velocities (1, M, 2), radii (1, M), checked."""
    z, velocities = _plain(z).reshape(-1, 3), _plain(velocities).reshape(1, -1, 2)
    centres, (K, M) = _plain(centres), (len(z), velocities.shape[1])
    radii = _plain(np.broadcast_to(radii, (M,)))
    centres = centres.reshape(1, M, 2) if centres.ndim <= 2 else centres  # (M, 2): shared by every pose
    if centres.ndim != 3 or centres.shape[0] not in (1, K) or centres.shape[1:] != (M, 2):
        raise ValueError(
            f"centres must be (M, 2) or (K, M, 2) for K = {K} poses, M = {M} obstacles; got {np.shape(centres)}"
        )
    return z, centres, velocities, radii.reshape(1, M)


def _pairs(z, centres, velocities, radii) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """P pairs as K = P poses against one obstacle each: z (P, 3), centres (P, 1, 2), velocities (P, 1, 2),
    radii (P, 1)."""
    z = _plain(z).reshape(-1, 3)
    P = len(z)
    centres, velocities, radii = (
        _plain(np.broadcast_to(a, shape)) for a, shape in ((centres, (P, 2)), (velocities, (P, 2)), (radii, (P,)))
    )  # one per pair: a mismatch raises numpy's broadcast error here, never reaches the compiled loop
    return z, centres.reshape(P, 1, 2), velocities.reshape(P, 1, 2), radii.reshape(P, 1)


def pair_values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V (P,) [m], dV/dz (P, 3) and beyond-the-tables flags (P,) of P (pose, obstacle) pairs.

    z (P, 3), centres (P, 2) [m], velocities (P, 2) [m/s], radii (P,) [m].
    """
    V, gradient, beyond = _values(tables, *_pairs(z, centres, velocities, radii))
    return V[:, 0], gradient[:, 0], beyond[:, 0]


def _values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V (K, M), dV/dz (K, M, 3) and the beyond flags (K, M) of z (K, 3) against centres (1 or K, M, 2),
    velocities (1 or K, M, 2) and radii (1 or K, M); a leading 1 serves every pose."""
    V, gradient, beyond = _pair_loop(tables._lookup, tables.speeds_array, z, centres, velocities, radii)
    _warn_beyond(tables, beyond)
    return V, gradient, beyond


def _warn_beyond(tables: KernelTables, beyond: np.ndarray) -> None:
    if beyond.any():
        warnings.warn(  # one text, so Python shows it once per place, however many speeds
            f"an obstacle is faster than the kernel tables' top speed ({tables.top_speed:.2f} m/s): its barrier "
            f"is the top table's V less {BEYOND_PENALTY_S:g} m per m/s above it, not a kernel (with the LiDAR: a "
            "fresh track's velocity, often)",
            BeyondTablesWarning,
            stacklevel=4,
        )


def _plain(a, dtype: type = np.float64) -> np.ndarray:
    """A C-contiguous, writeable array of dtype: one compiled version of each function serves every caller."""
    if isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=dtype, order="C")


# The query is compiled (numba, cached on disk in the user's cache folder: drake_mpccbf/cache.py): the controller
# calls it every control step for every horizon step and obstacle, where a numpy version's ~150 small array
# operations cost 0.3 ms on this machine.


@cache.compiled
def _trilinear(lookup, px, py, theta, table):
    """W and its gradient (dW/dx, dW/dy, dW/dtheta) at one point of one table; see ``w_and_gradient``."""
    flat, nx, ny, nt, x0, y0, theta0, dx, dy, dtheta = lookup
    fx, fy = (px - x0) / dx, (py - y0) / dy
    in_x, in_y = 0.0 <= fx <= nx - 1, 0.0 <= fy <= ny - 1  # outside the box: no gradient across its edge
    fx, fy = min(max(fx, 0.0), nx - 1 - 1e-9), min(max(fy, 0.0), ny - 1 - 1e-9)
    ft = min(((theta - theta0) % (2.0 * np.pi)) / dtheta, nt - 1e-9)
    i, j, k = int(fx), int(fy), int(ft)
    tx, ty, tt = fx - i, fy - j, ft - k
    ys, xs = nt + 1, ny * (nt + 1)
    at = ((table * nx + i) * ny + j) * (nt + 1) + k
    c000, c001, c010, c011 = flat[at], flat[at + 1], flat[at + ys], flat[at + ys + 1]
    c100, c101, c110, c111 = flat[at + xs], flat[at + xs + 1], flat[at + xs + ys], flat[at + xs + ys + 1]
    # Along theta first, then y, then x.
    c00, c01 = c000 + tt * (c001 - c000), c010 + tt * (c011 - c010)
    c10, c11 = c100 + tt * (c101 - c100), c110 + tt * (c111 - c110)
    c0, c1 = c00 + ty * (c01 - c00), c10 + ty * (c11 - c10)
    d_dx = (c1 - c0) / dx if in_x else 0.0
    d_dy = ((1 - tx) * (c01 - c00) + tx * (c11 - c10)) / dy if in_y else 0.0
    e0 = (1 - ty) * (c001 - c000) + ty * (c011 - c010)
    e1 = (1 - ty) * (c101 - c100) + ty * (c111 - c110)
    return c0 + tx * (c1 - c0), d_dx, d_dy, ((1 - tx) * e0 + tx * e1) / dtheta


@cache.compiled
def _w_and_gradient(lookup, p, theta, table):
    w, gradient = np.empty(len(theta)), np.empty((len(theta), 3))
    for n in range(len(theta)):
        w[n], gradient[n, 0], gradient[n, 1], gradient[n, 2] = _trilinear(lookup, p[n, 0], p[n, 1], theta[n], table[n])
    return w, gradient


@cache.compiled
def _table_of(speeds, speed):
    """The table of an obstacle speed s [m/s] at most the top: 0 at rest, else t with speeds[t - 1] < s <= speeds[t]."""
    if speed <= 0.0:
        return 0
    return min(max(np.searchsorted(speeds, speed), 1), len(speeds) - 1)


@cache.compiled
def _speed_table(speeds, speed):
    """The table of any obstacle speed [m/s] (above the top speed: the top one), and the excess over the top speed
    that the penalty rule charges (0 up to ``TOP_SLACK`` above it)."""
    excess = speed - speeds[-1] if speed > speeds[-1] + TOP_SLACK else 0.0
    return _table_of(speeds, min(speed, speeds[-1])), excess


@cache.compiled
def _obstacle_frame(x, y, theta, cx, cy, vx, vy):
    """A robot pose in the obstacle's frame: (px, py, theta - phi, speed, cos phi, sin phi)."""
    speed, phi = np.hypot(vx, vy), np.arctan2(vy, vx)  # phi = 0 for a static obstacle
    cos, sin = np.cos(phi), np.sin(phi)
    dx, dy = x - cx, y - cy  # world frame
    return cos * dx + sin * dy, cos * dy - sin * dx, theta - phi, speed, cos, sin


@cache.compiled
def _pair_value(lookup, speeds, x, y, theta, cx, cy, vx, vy, radius):
    """The smooth V = W - R of one robot pose (x, y, theta) against one obstacle (centre, velocity, keep-out
    radius), its world-frame gradient (dV/dx, dV/dy, dV/dtheta) and whether the obstacle is beyond the top table."""
    inputs = (vx, vy, radius, x, y, theta, cx, cy)
    if not np.all(np.isfinite(np.array(inputs))):
        return np.nan, np.nan, np.nan, np.nan, False  # a bad input gives NaN, never a table read at an arbitrary index
    px, py, rel, speed, cos, sin = _obstacle_frame(x, y, theta, cx, cy, vx, vy)
    if speed <= 0.0:  # a static obstacle: W = ||p||, exactly (standing still keeps it)
        w = np.hypot(px, py)
        gx, gy = (px / w, py / w) if w > 0.0 else (0.0, 0.0)
        return w - radius, cos * gx - sin * gy, sin * gx + cos * gy, 0.0, False
    table, excess = _speed_table(speeds, speed)
    w, gx, gy, gt = _trilinear(lookup, px, py, rel, table)
    w -= BEYOND_PENALTY_S * excess  # above the top speed the top table, less the penalty: never safer
    beyond = excess > 0.0
    # Back to the world frame: dW/d(x, y) = R(phi) dW/dp; dW/dtheta is unchanged.
    return w - radius, cos * gx - sin * gy, sin * gx + cos * gy, gt, beyond


@cache.compiled
def _euler_step(x, y, theta, v, omega, dt):
    """``robot.kinematics.unicycle_step`` (eq. (1)) of one pose, in compiled code: the same operations."""
    return x + dt * (v * np.cos(theta)), y + dt * (v * np.sin(theta)), theta + dt * omega


@cache.compiled
def _segment_distance(ax, ay, bx, by):
    """The least ||p|| over the segment from (ax, ay) to (bx, by) [m]."""
    ex, ey = bx - ax, by - ay
    length = ex * ex + ey * ey
    t = 0.0 if length == 0.0 else min(max(-(ax * ex + ay * ey) / length, 0.0), 1.0)
    return np.hypot(ax + t * ex, ay + t * ey)


@cache.compiled
def _cell_w(proof, px, py, rel, table, in_proof):
    """W of the cell a relative state lies in, the least of the cells within ``ON_EDGE`` of it. Behind the box:
    ||p||; beside it: |y| (standing still keeps them). Ahead of it: -inf within a proof (``in_proof``), else the
    nearest cell's."""
    cells, x0, y0, t0, dx, dy, dtheta, box = proof[:8]
    _, nx, ny, nt = cells.shape
    fx, fy, ft = (px - x0) / dx, (py - y0) / dy, ((rel - t0) % (2.0 * np.pi)) / dtheta
    i, j, k = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(ft))
    i_lo, i_hi = (i - 1 if fx - i < ON_EDGE else i), (i + 1 if i + 1 - fx < ON_EDGE else i)
    j_lo, j_hi = (j - 1 if fy - j < ON_EDGE else j), (j + 1 if j + 1 - fy < ON_EDGE else j)
    k_lo, k_hi = (k - 1 if ft - k < ON_EDGE else k), (k + 1 if k + 1 - ft < ON_EDGE else k)
    worst = np.inf
    for a in range(i_lo, i_hi + 1):
        for b in range(j_lo, j_hi + 1):
            if a < 0:
                worst = min(worst, np.hypot(px, py))  # behind: standing still keeps ||p|| from falling
                continue
            if b < 0 or b >= ny:
                worst = min(worst, abs(py))  # beside: standing still keeps |y|
                continue
            if a >= nx:
                if in_proof:
                    return -np.inf
                a = nx - 1  # ahead, outside the box: the nearest cell's W (not proven)
            for c in range(k_lo, k_hi + 1):
                worst = min(worst, cells[table, a, b, c % nt])
    return worst


@cache.compiled
def _proven_w(proof, px, py, rel, speed, table):
    """The proven W of a relative state: the best, over the commands held for 1 .. the longest hold steps, of the
    least of the path's clearance (straight segments between samples) and W of the cell it ends in."""
    box, commands, hold, dt = proof[7], proof[8], proof[9], proof[10]
    here = np.hypot(px, py)
    if speed <= 0.0:
        return here  # a static obstacle: standing still keeps ||p||, and nothing keeps more
    if px >= box and abs(py) < box:
        return _cell_w(proof, px, py, rel, table, False)  # outside the proof: see the module docstring
    best = -np.inf
    for c in range(commands.shape[0]):
        v, omega = commands[c, 0], commands[c, 1]
        x, y, theta, clear = px, py, rel, here
        for _ in range(hold):
            x1 = x + dt * (v * np.cos(theta)) - dt * speed
            y1 = y + dt * (v * np.sin(theta))
            clear = min(clear, _segment_distance(x, y, x1, y1))
            x, y, theta = x1, y1, theta + dt * omega
            if clear <= best:
                break  # the clearance only falls from here
            best = max(best, min(clear, _cell_w(proof, x, y, theta, table, True)))
        if best >= here:
            break  # nothing beats the distance now
    return best


@cache.compiled
def _proven_pair(proof, speeds, x, y, theta, cx, cy, vx, vy, radius):
    """The proven V = W - R of one pose against one obstacle, and whether the obstacle is beyond the top table."""
    inputs = (vx, vy, radius, x, y, theta, cx, cy)
    if not np.all(np.isfinite(np.array(inputs))):
        return np.nan, False
    px, py, rel, speed, _, _ = _obstacle_frame(x, y, theta, cx, cy, vx, vy)
    table, excess = _speed_table(speeds, speed)
    return _proven_w(proof, px, py, rel, speed, table) - BEYOND_PENALTY_S * excess - radius, excess > 0.0


@cache.compiled
def _proven_loop(proof, speeds, z, centres, velocities, radii):
    """The proven V for every (pose k, obstacle m); see ``proven_values``."""
    K, M = z.shape[0], centres.shape[1]
    V, beyond = np.empty((K, M)), np.zeros((K, M), dtype=np.bool_)
    for k in range(K):
        for m in range(M):
            kc, kv, kr = min(k, centres.shape[0] - 1), min(k, velocities.shape[0] - 1), min(k, radii.shape[0] - 1)
            V[k, m], beyond[k, m] = _proven_pair(
                proof,
                speeds,
                z[k, 0],
                z[k, 1],
                z[k, 2],
                centres[kc, m, 0],
                centres[kc, m, 1],
                velocities[kv, m, 0],
                velocities[kv, m, 1],
                radii[kr, m],
            )
    return V, beyond


@cache.compiled
def _end_value(proof, speeds, x, y, theta, cx, cy, vx, vy, radius):
    """W - R where a path ends, against one obstacle: ||p|| for a static one, else its table's cell (the top
    table's less the penalty above the top speed)."""
    px, py, rel, speed, _, _ = _obstacle_frame(x, y, theta, cx, cy, vx, vy)
    if speed <= 0.0:
        return np.hypot(px, py) - radius
    table, excess = _speed_table(speeds, speed)
    return _cell_w(proof, px, py, rel, table, True) - BEYOND_PENALTY_S * excess - radius


@cache.compiled
def _escape_scores(proof, speeds, firsts, centres, velocities, radii):
    """See ``escape_scores``; the paths in the world frame, each step's relative motion straight."""
    commands, hold, dt = proof[8], proof[9], proof[10]
    C, M = firsts.shape[0], centres.shape[0]
    scores = np.full(C, -np.inf if M else np.inf)
    for a in range(C):
        if M == 0:
            continue
        start = np.inf
        for m in range(M):
            start = min(start, np.hypot(firsts[a, 0] - centres[m, 0], firsts[a, 1] - centres[m, 1]) - radii[m])
        for c in range(commands.shape[0]):
            v, omega = commands[c, 0], commands[c, 1]
            x, y, theta, clear = firsts[a, 0], firsts[a, 1], firsts[a, 2], start
            for h in range(1, hold + 1):
                x1, y1, theta1 = _euler_step(x, y, theta, v, omega, dt)
                for m in range(M):
                    ax, ay = (
                        x - centres[m, 0] - (h - 1) * dt * velocities[m, 0],
                        y - centres[m, 1] - (h - 1) * dt * velocities[m, 1],
                    )
                    bx, by = (
                        x1 - centres[m, 0] - h * dt * velocities[m, 0],
                        y1 - centres[m, 1] - h * dt * velocities[m, 1],
                    )
                    clear = min(clear, _segment_distance(ax, ay, bx, by) - radii[m])
                x, y, theta = x1, y1, theta1
                if clear <= scores[a]:
                    break  # the clearance only falls from here
                value = clear
                for m in range(M):
                    cx, cy = centres[m, 0] + h * dt * velocities[m, 0], centres[m, 1] + h * dt * velocities[m, 1]
                    value = min(
                        value,
                        _end_value(proof, speeds, x, y, theta, cx, cy, velocities[m, 0], velocities[m, 1], radii[m]),
                    )
                scores[a] = max(scores[a], value)
    return scores


@cache.compiled
def _pair_loop(lookup, speeds, z, centres, velocities, radii):
    """V = W - R and its world-frame gradient for every (pose k, obstacle m); see ``_values``."""
    K, M = z.shape[0], centres.shape[1]
    V, gradient, beyond = np.empty((K, M)), np.empty((K, M, 3)), np.zeros((K, M), dtype=np.bool_)
    for k in range(K):
        for m in range(M):
            # A leading 1 serves every k (the wrappers check the leading sizes are 1 or K).
            kc, kv, kr = min(k, centres.shape[0] - 1), min(k, velocities.shape[0] - 1), min(k, radii.shape[0] - 1)
            V[k, m], gradient[k, m, 0], gradient[k, m, 1], gradient[k, m, 2], beyond[k, m] = _pair_value(
                lookup,
                speeds,
                z[k, 0],
                z[k, 1],
                z[k, 2],
                centres[kc, m, 0],
                centres[kc, m, 1],
                velocities[kv, m, 0],
                velocities[kv, m, 1],
                radii[kr, m],
            )
    return V, gradient, beyond
