"""The viability kernel of one moving obstacle: tables of W, and V, dV/dz queried without JAX (numpy, numba).

For a robot z = (x, y, theta) and one circular obstacle moving at constant velocity, take the obstacle's frame
with its velocity along +x: relative position p (2,) [m] and relative heading theta - phi, where phi is the
direction of motion (0 for a static obstacle). W(p, theta; s) is the largest distance the robot can keep from
the obstacle's centre for all future time, whatever it must do to keep it: the avoid value of h0 = ||p||,
computed by Hamilton-Jacobi reachability (viability/build.py). For a keep-out radius R,

    V = W - R  [m]

is the value of the avoid problem with h0 = ||p|| - R, so one table per obstacle speed s serves every radius,
robust margin and tube. V >= 0 is the viability kernel: the states from which some admissible input keeps the
robot out of the keep-out circle forever. V <= ||p|| - R everywhere (the kernel lies inside the safe set).

What a table says is bounded by three measured numbers, stored with it: ``interpolation_error`` (eps, the
largest |V_grid - V_fine| against a grid 1.5 times as fine), ``discrete_margin`` (delta: from V >= delta no
sampled rollout of the discrete plant ``unicycle_step`` with dt under the escape policy entered the keep-out
circle) and ``residual`` (the last change of W over one more second of horizon). "Inside the kernel" means
V >= eps + delta. All three are measured, not proven.

Speeds between two tables take the smaller W of the two (the conservative neighbour; the build samples the
speeds between tables to check it). Above the top speed there is no table: the query takes the top table's W less
``BEYOND_PENALTY_S`` per m/s of excess speed (a stated rule, not a kernel: continuous at the top speed, and a faster
obstacle never makes a state look safer), flags it (``beyond_tables``) and warns once. Outside the grid's box W is
taken at the nearest point of the box (continuous at the edge).

The escape policy (``escape_scores``) is the fallback's when no command passes the one-step check, and the policy
delta is measured with: it sends the first command whose best continuation (one command held for
``ESCAPE_HOLD_STEPS`` steps) keeps the largest of min(keep-out margin on the way, V at the end). The one-step greedy
choice (the largest V one step later) is myopic where the tables are coarse: dead ahead of an obstacle faster than
the robot it flees straight, losing V every step, where turning first would escape.

Over 500 lines: the tables' file (saved, checked, loaded), where they are found, and their compiled query, which
must agree on the grid's layout, stay in one module.
"""

from __future__ import annotations

import dataclasses as dc
import functools
import hashlib
import json
import math
import os
import typing
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from drake_mpccbf import cache

if typing.TYPE_CHECKING:
    from drake_mpccbf.config.schema import ControllerConfig
    from drake_mpccbf.robot.limits import RobotLimits

TABLE_VERSION = 2  # bump when the meaning of a table changes: old files are then rebuilt, never reused
FILE_FORMAT = 2  # a table file's layout: its spec, build settings and the sha256 of both and of its arrays
SHIPPED = Path(__file__).with_name("tables")  # the default tables, built by `drake-mpccbf kernels`
W_RESOLUTION = 1e-4  # [m] W is stored as uint16 multiples of this (W >= 0, at most the box's diagonal)
INPUT_GRID = (5, 9)  # candidate inputs of the escape policy: grid points in v and omega (``input_grid``)
ESCAPE_HOLD_STEPS = 5  # the escape policy looks this many steps past its first command, one command held
BEYOND_PENALTY_S = 2.0  # [s] above the top table's speed, W loses this much per m/s of excess speed
_ARRAYS = ("x", "y", "theta", "W", "residual", "horizon_s", "interpolation_error", "discrete_margin")


@dc.dataclass(frozen=True)
class KernelSpec:
    """Everything a set of tables depends on: it names the file they are cached in.

    Attributes:
      input_vertices: the admissible inputs [v, omega] as a convex polygon, shape (P, 2) [m/s, rad/s].
      dt: the discrete plant's sample period the tables are checked against [s].
      speeds: obstacle speeds with a table, increasing from 0 [m/s].
      box: the grid's half width in x and y [m].
      shape: grid points in x, y and theta.
    """

    input_vertices: tuple[tuple[float, float], ...]
    dt: float = 0.1
    speeds: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(11))
    box: float = 3.0
    shape: tuple[int, int, int] = (61, 61, 41)

    def key(self) -> str:
        """A short hash of the spec and the table version."""
        text = json.dumps([TABLE_VERSION, dc.asdict(self)], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dc.dataclass(frozen=True)
class KernelTables:
    """W on a grid per obstacle speed, with the measured bounds of what it says.

    Attributes:
      spec: what the tables were built for.
      x, y: grid coordinates, shape (nx,), (ny,) [m]; theta: shape (nt,) [rad], periodic over 2 pi.
      W: the avoid value of ||p|| per speed, shape (S, nx, ny, nt) [m].
      residual: per speed, max |W(T + 1 s) - W(T)| at the last horizon T [m].
      horizon_s: per speed, the horizon T at which W stopped changing [s].
      interpolation_error: eps, the bound on |V_grid - V_fine| [m] (all speeds).
      discrete_margin: delta, the margin from which the escape policy kept the sampled discrete plant out [m].
      build: the settings the build used (JSON-ready; ``viability.build.build_settings``), stored with the file.
    """

    spec: KernelSpec
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    W: np.ndarray
    residual: np.ndarray
    horizon_s: np.ndarray
    interpolation_error: float
    discrete_margin: float
    build: Mapping = dc.field(default_factory=dict)

    @property
    def inside_margin(self) -> float:
        """V at or above this is inside the kernel: eps + delta [m]."""
        return self.interpolation_error + self.discrete_margin

    @property
    def top_speed(self) -> float:
        return self.spec.speeds[-1]

    @functools.cached_property
    def speeds_array(self) -> np.ndarray:
        return np.asarray(self.spec.speeds, dtype=float)

    def save(self, path: Path) -> Path:
        """Write the tables as one compressed .npz, W quantised to ``W_RESOLUTION`` (0.1 mm, far below eps), with
        the spec, the build settings and a sha256 of all of it, which ``load`` checks. The file appears whole or
        not at all (written beside it, then renamed)."""
        path = Path(path)
        top = float(np.max(self.W, initial=0.0))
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
            "W": np.round(np.clip(self.W, 0.0, None) / W_RESOLUTION).astype(np.uint16),
            "residual": self.residual,
            "horizon_s": self.horizon_s,
            "interpolation_error": float(self.interpolation_error),
            "discrete_margin": float(self.discrete_margin),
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
            x, y, theta, residual, horizon_s = (
                stored[n].astype(float) for n in ("x", "y", "theta", "residual", "horizon_s")
            )
            eps, delta = float(stored["interpolation_error"]), float(stored["discrete_margin"])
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
        W = stored["W"] * W_RESOLUTION
        return KernelTables(stored_spec, x, y, theta, W, residual, horizon_s, eps, delta, build)

    @functools.cached_property
    def lipschitz(self) -> tuple[float, float]:
        """Bounds on how fast the interpolated W (so V) changes: with the robot's position [1] and heading
        [m/rad]. Trilinear interpolation's slope along an axis is a blend of the grid's differences along it,
        so the largest difference over the spacing bounds it; the position's is the norm of the x and y ones."""
        spacing = self.x[1] - self.x[0], self.y[1] - self.y[0], 2.0 * np.pi / self.W.shape[3]
        periodic = np.concatenate([self.W, self.W[..., :1]], axis=3)
        slope = [float(np.abs(np.diff(periodic, axis=a + 1)).max() / h) for a, h in enumerate(spacing)]
        return math.hypot(slope[0], slope[1]), slope[2]

    @functools.cached_property
    def _lookup(self) -> tuple:
        """The arguments of ``_trilinear`` that describe the grid: W flat with theta's first slice repeated at its
        end (no wrap-around in the lookup), the grid's shape, origin and spacing."""
        padded = np.ascontiguousarray(np.concatenate([self.W, self.W[..., :1]], axis=3)).reshape(-1)
        nx, ny, nt = self.W.shape[1:]
        spacing = (self.x[1] - self.x[0], self.y[1] - self.y[0], 2.0 * np.pi / nt)
        return padded, nx, ny, nt, *(float(a) for a in (self.x[0], self.y[0], self.theta[0], *spacing))

    def w_and_gradient(self, p: np.ndarray, theta: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear W of table indices (P,) at p (P, 2) [m], theta (P,) [rad]; its gradient (P, 3).

        Outside the box, W at the nearest point of the box: continuous at its edge, and conservative where W
        grows with the distance from the obstacle, as it does here (the robot has longer to get out of the way).
        The gradient is the interpolant's own (exact between grid points).
        """
        return _w_and_gradient(self._lookup, _plain(p), _plain(theta), _plain(table, np.int64))


def input_grid(spec: KernelSpec, *, count: tuple[int, int] = INPUT_GRID) -> np.ndarray:
    """Candidate inputs (C, 2): the polygon's vertices and the points of a grid over its bounding box inside it
    (a vertex on the grid once)."""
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


def escape_scores(
    tables: KernelTables,
    firsts: np.ndarray,
    centres: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    *,
    hold_steps: int = ESCAPE_HOLD_STEPS,
) -> np.ndarray:
    """The escape policy's score of each first command [m]: the best, over the commands of ``input_grid`` held for
    ``hold_steps`` steps of the tables' dt after it (eq. (1), obstacles at constant velocity), of the smallest of
    the keep-out margins ||p - c|| - R on the way and the worst V at the end.

    Args:
      firsts: the pose one step after each first command, shape (C, 3).
      centres: the obstacles' centres at that time, shape (M, 2) [m].
      velocities: their velocities, shape (M, 2) [m/s].
      radii: their keep-out radii, shape (M,) [m].
      hold_steps: how many steps the second command is held.

    Returns:
      Shape (C,) [m]; the policy sends the first command with the largest (``-inf`` where a value is NaN).
    """
    firsts, M = _plain(firsts).reshape(-1, 3), len(np.atleast_1d(radii))
    centres, velocities = _plain(centres).reshape(M, 2), _plain(velocities).reshape(M, 2)
    radii = _plain(np.broadcast_to(radii, (M,)))
    commands = _plain(input_grid(tables.spec))
    return _escape_scores(
        tables._lookup, tables.speeds_array, firsts, commands, centres, velocities, radii, tables.spec.dt, hold_steps
    )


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
        "build them with `drake-mpccbf kernels` (needs the 'kernels' extra: pip install '.[kernels]' in a checkout)"
    )


def _ready(tables: KernelTables) -> KernelTables:
    """``tables`` with their first query done: the compiled query loaded from the cache (compiled, once per machine,
    where it is not there yet: seconds), the lookup grid built and the slope bounds the error bound uses
    (``lipschitz``) computed, so that the control loop's first step pays for none of them (0.25 s with a warm
    cache, 2.5 s without, on a 2-core x86 machine; the slopes 0.06 s)."""
    _values(tables, np.zeros((1, 3)), np.full((1, 1, 2), 1.0), np.zeros((1, 1, 2)), np.full((1, 1), 0.5))
    _ = tables.lipschitz  # a cached property: computed here, once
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
    )
    S, (nx, ny, nt) = len(spec.speeds), spec.shape
    expected = {
        "x": (nx,),
        "y": (ny,),
        "theta": (nt,),
        "W": (S, nx, ny, nt),
        "residual": (S,),
        "horizon_s": (S,),
        "interpolation_error": (),
        "discrete_margin": (),
    }
    wrong = [
        f"{name} {stored[name].shape} (its spec: {shape})"
        for name, shape in expected.items()
        if stored[name].shape != shape
    ]
    if wrong or stored["W"].dtype != np.uint16:
        raise _invalid(path, f"its arrays do not fit its spec: {', '.join(wrong) or 'W is not uint16'}")
    return spec, build


@dc.dataclass(frozen=True)
class ViabilityValues:
    """V and dV/dz of a robot against each obstacle.

    Attributes:
      V: W - R, shape (K, M) [m]; >= ``inside_margin`` is inside the kernel.
      gradient: dV/dz with respect to the robot's (x, y, theta), shape (K, M, 3) [1, 1, m/rad].
      beyond_tables: obstacles faster than the top table (V is then the top table's, less a penalty), shape (M,).
      inside_margin: eps + delta of the tables [m].
    """

    V: np.ndarray
    gradient: np.ndarray
    beyond_tables: np.ndarray
    inside_margin: float


def viability_values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> ViabilityValues:
    """V and dV/dz of robot poses z (K, 3) against M obstacles.

    centres (K, M, 2) or (M, 2) [m] at the poses' times, velocities (M, 2) [m/s], keep-out radii (M,) [m].
    """
    z, velocities = _plain(z).reshape(-1, 3), _plain(velocities).reshape(1, -1, 2)
    centres, (K, M) = _plain(centres), (len(z), velocities.shape[1])
    radii = _plain(np.broadcast_to(radii, (M,)))
    centres = centres.reshape(1, M, 2) if centres.ndim <= 2 else centres  # (M, 2): shared by every pose
    if centres.ndim != 3 or centres.shape[0] not in (1, K) or centres.shape[1:] != (M, 2):
        raise ValueError(
            f"centres must be (M, 2) or (K, M, 2) for K = {K} poses, M = {M} obstacles; got {np.shape(centres)}"
        )
    V, gradient, beyond = _values(tables, z, centres, velocities, radii.reshape(1, M))
    return ViabilityValues(V, gradient, beyond.any(axis=0), tables.inside_margin)


def pair_values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V (P,) [m], dV/dz (P, 3) and beyond-the-tables flags (P,) of P (pose, obstacle) pairs.

    z (P, 3), centres (P, 2) [m], velocities (P, 2) [m/s], radii (P,) [m].
    """
    z = _plain(z).reshape(-1, 3)
    P = len(z)
    centres, velocities, radii = (
        _plain(np.broadcast_to(a, shape)) for a, shape in ((centres, (P, 2)), (velocities, (P, 2)), (radii, (P,)))
    )  # one per pair: a mismatch raises numpy's broadcast error here, never reaches the compiled loop
    V, gradient, beyond = _values(tables, z, centres.reshape(P, 1, 2), velocities.reshape(P, 1, 2), radii.reshape(P, 1))
    return V[:, 0], gradient[:, 0], beyond[:, 0]


def _values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V (K, M), dV/dz (K, M, 3) and the beyond flags (K, M) of z (K, 3) against centres (1 or K, M, 2),
    velocities (1 or K, M, 2) and radii (1 or K, M); a leading 1 serves every pose."""
    V, gradient, beyond = _pair_loop(tables._lookup, tables.speeds_array, z, centres, velocities, radii)
    if beyond.any():
        warnings.warn(  # one text, so Python shows it once per place, however many speeds
            f"an obstacle is faster than the kernel tables' top speed ({tables.top_speed:.2f} m/s): its barrier "
            f"is the top table's V less {BEYOND_PENALTY_S:g} m per m/s above it, not a kernel (with the LiDAR: a "
            "fresh track's velocity, often)",
            BeyondTablesWarning,
            stacklevel=3,
        )
    return V, gradient, beyond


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
def _pair_value(lookup, speeds, x, y, theta, cx, cy, vx, vy, radius):
    """V = W - R of one robot pose (x, y, theta) against one obstacle (centre, velocity, keep-out radius), its
    world-frame gradient (dV/dx, dV/dy, dV/dtheta) and whether the obstacle is beyond the top table."""
    inputs = (vx, vy, radius, x, y, theta, cx, cy)
    if not np.all(np.isfinite(np.array(inputs))):
        return np.nan, np.nan, np.nan, np.nan, False  # a bad input gives NaN, never a table read at an arbitrary index
    speed, phi = np.hypot(vx, vy), np.arctan2(vy, vx)  # phi = 0 for a static obstacle
    cos, sin = np.cos(phi), np.sin(phi)
    dx, dy = x - cx, y - cy  # world frame
    px, py, rel = cos * dx + sin * dy, cos * dy - sin * dx, theta - phi  # the obstacle's frame
    beyond = speed > speeds[-1] + 1e-9
    if beyond:  # the top table, less BEYOND_PENALTY_S per m/s above it: never safer than at the top speed
        w, gx, gy, gt = _trilinear(lookup, px, py, rel, len(speeds) - 1)
        w -= BEYOND_PENALTY_S * (speed - speeds[-1])
    else:
        upper = min(np.searchsorted(speeds, speed - 1e-9), len(speeds) - 1)
        lower = max(upper - 1, 0) if speeds[upper] > speed + 1e-9 else upper
        w, gx, gy, gt = _trilinear(lookup, px, py, rel, lower)
        if upper != lower:  # off a table's speed: the smaller W of the two neighbours (conservative)
            w_up, gx_up, gy_up, gt_up = _trilinear(lookup, px, py, rel, upper)
            if w_up < w:
                w, gx, gy, gt = w_up, gx_up, gy_up, gt_up
    # Back to the world frame: dW/d(x, y) = R(phi) dW/dp; dW/dtheta is unchanged.
    return w - radius, cos * gx - sin * gy, sin * gx + cos * gy, gt, beyond


@cache.compiled
def _euler_step(x, y, theta, v, omega, dt):
    """``robot.kinematics.unicycle_step`` (eq. (1)) of one pose, in compiled code: the same operations."""
    return x + dt * (v * np.cos(theta)), y + dt * (v * np.sin(theta)), theta + dt * omega


@cache.compiled
def _escape_scores(lookup, speeds, firsts, commands, centres, velocities, radii, dt, hold):
    """See ``escape_scores``: per first pose, the best held command's min(margins on the way, worst V at the end)."""
    C, B, M = firsts.shape[0], commands.shape[0], centres.shape[0]
    scores = np.full(C, -np.inf)
    for a in range(C):
        start = np.inf
        for m in range(M):
            start = min(start, np.hypot(firsts[a, 0] - centres[m, 0], firsts[a, 1] - centres[m, 1]) - radii[m])
        for b in range(B):
            x, y, theta, v, omega = firsts[a, 0], firsts[a, 1], firsts[a, 2], commands[b, 0], commands[b, 1]
            worst = start
            for h in range(1, hold + 1):
                x, y, theta = _euler_step(x, y, theta, v, omega, dt)
                for m in range(M):
                    cx, cy = centres[m, 0] + h * dt * velocities[m, 0], centres[m, 1] + h * dt * velocities[m, 1]
                    worst = min(worst, np.hypot(x - cx, y - cy) - radii[m])
            for m in range(M):
                cx, cy = centres[m, 0] + hold * dt * velocities[m, 0], centres[m, 1] + hold * dt * velocities[m, 1]
                V = _pair_value(lookup, speeds, x, y, theta, cx, cy, velocities[m, 0], velocities[m, 1], radii[m])[0]
                worst = min(worst, V) if V == V else -np.inf  # NaN: no score
            scores[a] = max(scores[a], worst)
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
