"""The viability kernel of one moving obstacle: tables of W, and V, dV/dz queried with numpy only.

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
largest |V_grid - V_fine| against a grid twice as fine), ``discrete_margin`` (delta, the shrink that makes the
kernel invariant for the discrete plant ``unicycle_step`` with dt, found by sampling) and ``residual`` (the last
change of W over one more second of horizon). "Inside the kernel" means V >= eps + delta.

Speeds between two tables take the smaller W of the two (the conservative neighbour; the build samples the
speeds between tables to check it). Above the top speed there is no kernel: the query returns the safe set's
value ||p|| - R, flags it (``beyond_tables``) and warns once. Outside the grid's box W is taken at the nearest
point of the box (continuous at the edge).
"""

from __future__ import annotations

import dataclasses as dc
import functools
import hashlib
import json
import os
import warnings
from pathlib import Path

import numpy as np

TABLE_VERSION = 1  # bump when the meaning of a table changes: old files are then rebuilt, never reused
SHIPPED = Path(__file__).with_name("tables")  # the default tables, built by `drake-mpccbf kernels`
W_RESOLUTION = 1e-4  # [m] W is stored as uint16 multiples of this (W >= 0, at most the box's diagonal)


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

    @staticmethod
    def for_box(v_max: float, omega_max: float, **kwargs) -> KernelSpec:
        """The spec for the input box |v| <= v_max, |omega| <= omega_max (a 4-vertex polygon)."""
        vertices = ((v_max, omega_max), (-v_max, omega_max), (-v_max, -omega_max), (v_max, -omega_max))
        return KernelSpec(input_vertices=vertices, **kwargs)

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
      discrete_margin: delta, the shrink that makes the kernel hold for the discrete plant [m].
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
        """Write the tables as one compressed .npz, W quantised to ``W_RESOLUTION`` (0.1 mm, far below eps)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        quantised = np.round(np.clip(self.W, 0.0, None) / W_RESOLUTION).astype(np.uint16)
        np.savez_compressed(
            path, spec=json.dumps(dc.asdict(self.spec)), x=self.x, y=self.y, theta=self.theta,
            W=quantised, residual=self.residual, horizon_s=self.horizon_s,
            interpolation_error=self.interpolation_error, discrete_margin=self.discrete_margin,
        )  # fmt: skip
        return path

    @staticmethod
    def load(path: Path) -> KernelTables:
        with np.load(path) as data:
            raw = json.loads(str(data["spec"]))
            spec = KernelSpec(
                input_vertices=tuple(tuple(v) for v in raw["input_vertices"]), dt=raw["dt"],
                speeds=tuple(raw["speeds"]), box=raw["box"], shape=tuple(raw["shape"]),
            )  # fmt: skip
            return KernelTables(
                spec, data["x"].astype(float), data["y"].astype(float), data["theta"].astype(float),
                data["W"] * W_RESOLUTION, data["residual"],
                data["horizon_s"], float(data["interpolation_error"]), float(data["discrete_margin"]),
            )  # fmt: skip

    def w_and_gradient(self, p: np.ndarray, theta: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear W of table indices (K,) at p (K, 2) [m], theta (K,) [rad]; its gradient (K, 3).

        Outside the box, W at the nearest point of the box: continuous at its edge, and conservative where W
        grows with the distance from the obstacle, as it does here (the robot has longer to get out of the way).
        The gradient is the interpolant's own (exact between grid points). Written as a few flat numpy
        operations: the controller calls it for every horizon step and obstacle.
        """
        nx, ny, nt = self.W.shape[1:]
        dx, dy, dt = self.x[1] - self.x[0], self.y[1] - self.y[0], 2.0 * np.pi / nt
        fx, fy = (p[:, 0] - self.x[0]) / dx, (p[:, 1] - self.y[0]) / dy
        # Outside the box: W at the nearest point of the box (continuous at its edge; no gradient across it).
        in_x, in_y = (fx >= 0) & (fx <= nx - 1), (fy >= 0) & (fy <= ny - 1)
        fx, fy = np.clip(fx, 0, nx - 1 - 1e-9), np.clip(fy, 0, ny - 1 - 1e-9)
        ft = np.mod(theta - self.theta[0], 2.0 * np.pi) / dt
        i, j, k = fx.astype(int), fy.astype(int), ft.astype(int) % nt
        tx, ty, tt = fx - i, fy - j, ft - np.floor(ft)
        flat = self.W.reshape(-1)
        at = ((table * nx + i) * ny + j) * nt + k
        up = np.where(k == nt - 1, 1 - nt, 1)  # theta wraps around
        xs, ys = ny * nt, nt
        c000, c001, c010, c011 = flat[at], flat[at + up], flat[at + ys], flat[at + ys + up]
        c100, c101, c110, c111 = flat[at + xs], flat[at + xs + up], flat[at + xs + ys], flat[at + xs + ys + up]
        # Along theta first, then y, then x.
        c00, c01 = c000 + tt * (c001 - c000), c010 + tt * (c011 - c010)
        c10, c11 = c100 + tt * (c101 - c100), c110 + tt * (c111 - c110)
        c0, c1 = c00 + ty * (c01 - c00), c10 + ty * (c11 - c10)
        value = c0 + tx * (c1 - c0)
        d_dx = in_x * (c1 - c0) / dx
        d_dy = in_y * ((1 - tx) * (c01 - c00) + tx * (c11 - c10)) / dy
        e0 = (1 - ty) * (c001 - c000) + ty * (c011 - c010)
        e1 = (1 - ty) * (c101 - c100) + ty * (c111 - c110)
        d_dtheta = ((1 - tx) * e0 + tx * e1) / dt
        return value, np.stack([d_dx, d_dy, d_dtheta], axis=1)


def spec_for(limits, dt: float) -> KernelSpec:
    """The spec of the tables for a robot's ``RobotLimits`` (the input box) and sample period dt [s]."""
    return KernelSpec.for_box(limits.v_max, limits.omega_max, dt=dt)


def cache_folder() -> Path:
    """Where built tables are cached: $DRAKE_MPCCBF_CACHE, else ~/.cache/drake_mpccbf [folder]."""
    return Path(os.environ.get("DRAKE_MPCCBF_CACHE", Path.home() / ".cache" / "drake_mpccbf")) / "kernels"


class BeyondTablesWarning(UserWarning):
    """An obstacle is faster than the top table: it gets the safe set's value, not a kernel's (shown once)."""


class KernelTablesMissing(FileNotFoundError):
    """No tables for a spec: build them with `drake-mpccbf kernels`; the message says which."""


@functools.lru_cache(maxsize=8)
def load_tables(spec: KernelSpec) -> KernelTables:
    """The tables of ``spec``: shipped with the package, or cached by `drake-mpccbf kernels`."""
    name = f"{spec.key()}.npz"
    for folder in (SHIPPED, cache_folder()):
        if (folder / name).exists():
            return KernelTables.load(folder / name)
    raise KernelTablesMissing(
        f"no viability kernel tables for inputs {spec.input_vertices}, dt {spec.dt} s (key {spec.key()}): "
        "build them with `drake-mpccbf kernels` (needs the 'kernels' extra: pip install 'drake-mpccbf[kernels]')"
    )


def find_tables(spec: KernelSpec) -> KernelTables | None:
    """``load_tables(spec)``, or None where no tables were built for it."""
    try:
        return load_tables(spec)
    except KernelTablesMissing:
        return None


@dc.dataclass(frozen=True)
class ViabilityValues:
    """V and dV/dz of a robot against each obstacle.

    Attributes:
      V: W - R, shape (K, M) [m]; >= ``inside_margin`` is inside the kernel.
      gradient: dV/dz with respect to the robot's (x, y, theta), shape (K, M, 3) [1, 1, m/rad].
      beyond_tables: obstacles faster than the top table (V is then the safe set's ||p|| - R), shape (M,).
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
    z = np.asarray(z, dtype=float).reshape(-1, 3)
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 2)
    K, M = len(z), len(velocities)
    centres = np.broadcast_to(np.asarray(centres, dtype=float), (K, M, 2))
    V, gradient, beyond = pair_values(
        tables,
        np.repeat(z, M, axis=0),
        centres.reshape(-1, 2),
        np.tile(velocities, (K, 1)),
        np.tile(np.asarray(radii, dtype=float), K),
    )
    return ViabilityValues(V.reshape(K, M), gradient.reshape(K, M, 3), beyond[:M], tables.inside_margin)


def pair_values(
    tables: KernelTables, z: np.ndarray, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V (P,) [m], dV/dz (P, 3) and beyond-the-tables flags (P,) of P (pose, obstacle) pairs.

    z (P, 3), centres (P, 2) [m], velocities (P, 2) [m/s], radii (P,) [m].
    """
    z, centres, velocities = (np.asarray(a, dtype=float) for a in (z, centres, velocities))
    vx, vy = velocities[:, 0], velocities[:, 1]
    speeds = np.hypot(vx, vy)
    phi = np.arctan2(vy, vx)  # 0 for a static obstacle
    cos, sin = np.cos(phi), np.sin(phi)
    dx, dy = z[:, 0] - centres[:, 0], z[:, 1] - centres[:, 1]  # world frame
    p = np.stack([cos * dx + sin * dy, cos * dy - sin * dx], axis=1)
    theta = z[:, 2] - phi
    grid_speeds = tables.speeds_array
    beyond = speeds > grid_speeds[-1] + 1e-9
    upper = np.minimum(np.searchsorted(grid_speeds, speeds - 1e-9), len(grid_speeds) - 1)
    lower = np.maximum(upper - (grid_speeds[upper] > speeds + 1e-9), 0)
    P, between = len(p), np.flatnonzero(upper != lower)  # off a table's speed: both neighbours are looked up
    w, g = tables.w_and_gradient(
        np.vstack([p, p[between]]), np.concatenate([theta, theta[between]]), np.concatenate([lower, upper[between]])
    )
    w, g, w_upper, g_upper = w[:P], g[:P], w[P:], g[P:]
    smaller = w_upper < w[between]  # the conservative neighbour
    w[between[smaller]], g[between[smaller]] = w_upper[smaller], g_upper[smaller]
    if beyond.any():
        warnings.warn(  # one text, so Python shows it once per place, however many speeds
            f"an obstacle is faster than the kernel tables' top speed ({grid_speeds[-1]:.2f} m/s): its barrier "
            "is the safe set's ||p|| - R, not a kernel (with the LiDAR: a fresh track's velocity, often)",
            BeyondTablesWarning,
            stacklevel=3,
        )
        distance = np.hypot(p[:, 0], p[:, 1])
        w = np.where(beyond, distance, w)
        far = np.stack([p[:, 0], p[:, 1], np.zeros(P)], axis=1) / np.maximum(distance, 1e-12)[:, None]
        g = np.where(beyond[:, None], far, g)
    # Back to the world frame: dW/d(x, y) = R(phi) dW/dp; dW/dtheta is unchanged.
    gradient = np.stack([cos * g[:, 0] - sin * g[:, 1], sin * g[:, 0] + cos * g[:, 1], g[:, 2]], axis=1)
    return w - radii, gradient, beyond
