"""Convex support polygons of the feet, in the world frame (m).

A polygon is kept both as its counter-clockwise vertices and as half-planes
``normals @ p <= offsets`` with unit outward normals, so that the signed
distance of a point to each edge line is ``normals @ p - offsets``.

The hull of a double support (two soles: 8 points) is computed here
(Andrew's monotone chain, :func:`convex_hull`), not by ``scipy.spatial``:
importing that took 1.6 s of a node's start, for a hull of 8 points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

#: Most edges a support polygon can have: the hull of two rectangles.
MAX_EDGES: int = 8
#: A point closer than this to the line of a hull edge (in units of the points' extent, at least 1 m) is on the
#: edge, not a vertex: collinear and repeated points are dropped (qhull, which this replaces, merges them too).
COLLINEAR_TOLERANCE: float = 1e-12


@dataclass(frozen=True)
class SupportPolygon:
    """A convex polygon with counter-clockwise vertices (m, 2), in m.

    Its half-planes and centroid are computed once (read-only arrays): a robot
    checks its ZMP against the same polygon at every integration step.
    """

    vertices: np.ndarray

    @cached_property
    def normals(self) -> np.ndarray:
        """Unit outward normals of the edges, shape (m, 2)."""
        v = self.vertices
        edges = np.concatenate([v[1:], v[:1]]) - v  # (np.roll's result, at a fifth of its cost)
        normals = np.empty_like(edges)
        normals[:, 0], normals[:, 1] = edges[:, 1], -edges[:, 0]
        return _read_only(normals / np.sqrt(np.einsum("ij,ij->i", normals, normals))[:, None])

    @cached_property
    def offsets(self) -> np.ndarray:
        """Offsets ``b`` of the half-planes ``normals @ p <= b``, shape (m,)."""
        return _read_only(np.einsum("ij,ij->i", self.normals, self.vertices))

    @property
    def area(self) -> float:
        """Area in m² (shoelace formula)."""
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        return float(0.5 * abs(np.dot(x, np.concatenate([y[1:], y[:1]])) - np.dot(y, np.concatenate([x[1:], x[:1]]))))

    @cached_property
    def centroid(self) -> np.ndarray:
        """Centroid of the polygon's area, in m (of its vertices when it has none: a point or a segment).

        Not the mean of the vertices: the hull of two soles side by side keeps, from a few µrad of yaw, extra
        vertices on one edge, which pulled that mean 3.5 cm towards them (G1 soles)."""
        v = self.vertices
        following = np.roll(v, -1, axis=0)
        cross = v[:, 0] * following[:, 1] - following[:, 0] * v[:, 1]
        area = 0.5 * float(cross.sum())
        if len(v) < 3 or abs(area) < 1e-12:
            return _read_only(v.mean(axis=0))
        return _read_only(((v + following) * cross[:, None]).sum(axis=0) / (6.0 * area))

    def signed_distance(self, point: np.ndarray) -> float:
        """Euclidean distance of ``point`` outside the polygon (m).

        Positive outside (distance to the polygon), negative inside (minus the
        distance to the nearest edge line), zero on the boundary.
        """
        point = np.asarray(point, dtype=float)
        edge_distances = self.normals @ point - self.offsets
        worst = float(np.max(edge_distances))
        if worst <= 0.0:
            return worst
        a = self.vertices
        b = np.roll(self.vertices, -1, axis=0)
        ab = b - a
        s = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
        closest = a + s[:, None] * ab
        return float(np.min(np.linalg.norm(closest - point, axis=1)))

    def contains(self, point: np.ndarray, tolerance: float = 0.0) -> bool:
        """Whether ``point`` is inside, up to ``tolerance`` metres outside."""
        return self.signed_distance(point) <= tolerance

    def padded_halfplanes(self, margin: float = 0.0, out: tuple[np.ndarray, np.ndarray] | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Half-planes shrunk by ``margin`` and padded to :data:`MAX_EDGES` rows.

        Padding rows have a zero normal and an infinite offset, so they never
        constrain anything and every polygon has the same number of rows.
        ``out``: the (normals (MAX_EDGES, 2), offsets (MAX_EDGES,)) to write them into (new arrays by default).
        """
        normals, offsets = (np.empty((MAX_EDGES, 2)), np.empty(MAX_EDGES)) if out is None else out
        m = len(self.vertices)
        normals[:m], normals[m:] = self.normals, 0.0
        offsets[:m], offsets[m:] = self.offsets - margin, np.inf
        return normals, offsets


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


#: A sole's corners in its own frame, in half lengths and half widths (counter-clockwise).
_CORNERS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)


def sole(x: float, y: float, yaw: float, length: float, width: float) -> SupportPolygon:
    """Rectangle ``length`` × ``width`` (m) centred on (x, y), rotated by ``yaw`` (rad)."""
    half = _CORNERS * [length / 2.0, width / 2.0]
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s], [s, c]])
    return SupportPolygon(half @ rotation.T + [x, y])


def convex_hull(points: np.ndarray) -> SupportPolygon:
    """Convex hull of 2D points (m), counter-clockwise, collinear and repeated points dropped.

    The vertices are points of ``points`` (exactly), starting from the one with
    the smallest x (then y). Andrew's monotone chain: O(n log n), meant for the
    few points of soles.

    Raises:
        ValueError: if ``points`` is not (n, 2) and finite, or spans no area (fewer than 3 vertices).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or not np.isfinite(points).all():
        raise ValueError(f"convex_hull needs finite (n, 2) points, got shape {points.shape}")
    xy = points.tolist()
    order = sorted(range(len(xy)), key=xy.__getitem__)  # by x, then y
    ys = [y for _, y in xy]
    extent = max(xy[order[-1]][0] - xy[order[0]][0], max(ys) - min(ys)) if xy else 0.0
    tolerance = COLLINEAR_TOLERANCE * max(1.0, extent)
    hull = _chain(xy, order, tolerance) + _chain(xy, order[::-1], tolerance)  # lower chain, then upper chain
    if len(hull) < 3:
        raise ValueError(f"the hull of these {len(points)} points spans no area")
    return SupportPolygon(points.take(hull, 0))


def _chain(xy: list[list[float]], indices: list[int], tolerance: float) -> list[int]:
    """One chain of :func:`convex_hull` through the points ``xy`` (m) in the order ``indices``, its last point left out:
    a point is kept while the chain turns left at it, i.e. while it is farther than ``tolerance`` (m) right of the
    line from the point before it to the next one."""
    kept: list[int] = []
    for i in indices:
        bx, by = xy[i]
        while len(kept) >= 2:
            ox, oy = xy[kept[-2]]
            ax, ay = xy[kept[-1]]
            dx, dy = bx - ox, by - oy
            if (ax - ox) * dy - (ay - oy) * dx > tolerance * math.hypot(dx, dy):
                break  # a left turn at the last point kept
            kept.pop()
        kept.append(i)
    return kept[:-1]


def double_support(first: SupportPolygon, second: SupportPolygon) -> SupportPolygon:
    """Support polygon of two soles on the ground: the hull of both."""
    return convex_hull(np.concatenate([first.vertices, second.vertices]))
