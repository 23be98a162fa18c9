"""A global route around static obstacles: the shortest path in a visibility graph of circles.

The planner's guidance flow is local: among overlapping guard circles it has
saddles where the robot stalls (a deadlock), and it cannot see that a gap
between two circles is closed. The route looks further. Each guard circle is
wrapped in a regular polygon whose edges stay outside it; the graph's nodes
are the start, the goal and the polygons' vertices outside every other
circle; two nodes are joined where the segment between them misses every
circle. Dijkstra's shortest path (scipy) gives the first waypoint, which the
flow then heads for instead of the goal.

A guard circle that contains the start blocks the start's edges by its inner
circle only (the keep-out, which the robot is outside of); left out entirely,
it let the route run from inside a pocket of overlapping guard circles
straight through the overlap, into a gap that is closed (a deadlock in the
``mixed`` campaign, tests/test_routing.py). A circle whose inner circle holds
the start too, and a circle that contains the goal, are left out of the
start's (the goal's) visibility: the local flow handles a robot inside, and a
goal inside one cannot be routed to at all.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

POLYGON_SIDES = 12
_OUTSIDE = 1.0 + 1e-3  # vertices a little beyond the circumscribed radius


def _segments_miss(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(P, M) True where segment a[i] -> b[i] (P, 2) stays outside circle j (M, 2), (M,) [m]."""
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    s = np.clip(np.einsum("pd,pmd->pm", ab, centres[None] - a[:, None]) / length2[:, None], 0.0, 1.0)
    nearest = a[:, None] + s[..., None] * ab[:, None]
    return np.linalg.norm(nearest - centres[None], axis=2) >= radii[None] - 1e-9


def first_waypoint(
    start: np.ndarray,
    goal: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    *,
    inner_radii: np.ndarray | None = None,
) -> np.ndarray:
    """The first point (2,) [m] of the shortest route from start (2,) to goal (2,) around circles (M, 2), (M,).

    ``inner_radii`` (M,) [m] (default: ``radii``): how far a circle that contains the start blocks the start's
    edges. The goal itself where the straight segment is free, or where no route exists.
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    centres, radii = np.asarray(centres, dtype=float).reshape(-1, 2), np.asarray(radii, dtype=float)
    inner = radii if inner_radii is None else np.minimum(np.asarray(inner_radii, dtype=float), radii)
    from_start = np.linalg.norm(centres - start, axis=1)
    start_radii = np.where(from_start < radii, inner, radii)  # what blocks the start's own edges
    ignore_at_start = from_start < start_radii
    ignore_at_goal = np.linalg.norm(centres - goal, axis=1) < radii
    blocking = ~(ignore_at_start | ignore_at_goal)
    if np.all(_segments_miss(start[None], goal[None], centres[blocking], start_radii[blocking])):
        return goal

    angles = 2.0 * np.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    vertices = (centres[:, None] + (radii * _OUTSIDE / np.cos(np.pi / POLYGON_SIDES))[:, None, None] * ring).reshape(
        -1, 2
    )
    vertices = vertices[np.all(np.linalg.norm(vertices[:, None] - centres[None], axis=2) >= radii[None], axis=1)]
    nodes = np.vstack([start, goal, vertices])  # node 0: start, node 1: goal
    n = len(nodes)
    i, j = np.triu_indices(n, 1)
    misses = _segments_miss(nodes[i], nodes[j], centres, radii)
    misses[i == 0] = _segments_miss(nodes[i[i == 0]], nodes[j[i == 0]], centres, start_radii)
    ignored = np.zeros((len(i), len(centres)), dtype=bool)
    ignored[i == 0] |= ignore_at_start
    ignored[(i == 1) | (j == 1)] |= ignore_at_goal
    visible = np.all(misses | ignored, axis=1)
    lengths = np.linalg.norm(nodes[i[visible]] - nodes[j[visible]], axis=1)
    edges = csr_matrix((lengths, (i[visible], j[visible])), shape=(n, n))  # sparse: scipy skips a dense conversion
    _, predecessors = shortest_path(edges, directed=False, indices=0, return_predecessors=True)
    if predecessors[1] < 0:
        return goal
    node = 1
    while predecessors[node] != 0:
        node = predecessors[node]
    return nodes[node]
