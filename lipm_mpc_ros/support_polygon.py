"""Convex support polygons of the feet, in the world frame (m).

A polygon is kept both as its counter-clockwise vertices and as half-planes
``normals @ p <= offsets`` with unit outward normals, so that the signed
distance of a point to each edge line is ``normals @ p - offsets``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

#: Most edges a support polygon can have: the hull of two rectangles.
MAX_EDGES: int = 8


@dataclass(frozen=True)
class SupportPolygon:
    """A convex polygon with counter-clockwise vertices (m, 2), in m."""

    vertices: np.ndarray

    @property
    def normals(self) -> np.ndarray:
        """Unit outward normals of the edges, shape (m, 2)."""
        edges = np.roll(self.vertices, -1, axis=0) - self.vertices
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        return normals / np.linalg.norm(normals, axis=1, keepdims=True)

    @property
    def offsets(self) -> np.ndarray:
        """Offsets ``b`` of the half-planes ``normals @ p <= b``, shape (m,)."""
        return np.einsum("ij,ij->i", self.normals, self.vertices)

    @property
    def area(self) -> float:
        """Area in m² (shoelace formula)."""
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    @property
    def centroid(self) -> np.ndarray:
        """Mean of the vertices, in m."""
        return self.vertices.mean(axis=0)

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

    def padded_halfplanes(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Half-planes shrunk by ``margin`` and padded to :data:`MAX_EDGES` rows.

        Padding rows have a zero normal and an infinite offset, so they never
        constrain anything and every polygon has the same number of rows.
        """
        normals = np.zeros((MAX_EDGES, 2))
        offsets = np.full(MAX_EDGES, np.inf)
        m = len(self.vertices)
        normals[:m] = self.normals
        offsets[:m] = self.offsets - margin
        return normals, offsets


def sole(x: float, y: float, yaw: float, length: float, width: float) -> SupportPolygon:
    """Rectangle ``length`` × ``width`` (m) centred on (x, y), rotated by ``yaw`` (rad)."""
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) * [length / 2.0, width / 2.0]
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s], [s, c]])
    return SupportPolygon(half @ rotation.T + [x, y])


def convex_hull(points: np.ndarray) -> SupportPolygon:
    """Convex hull of 2D points (m), counter-clockwise, collinear points dropped."""
    points = np.asarray(points, dtype=float)
    hull = ConvexHull(points)
    return SupportPolygon(points[hull.vertices])


def double_support(first: SupportPolygon, second: SupportPolygon) -> SupportPolygon:
    """Support polygon of two soles on the ground: the hull of both."""
    return convex_hull(np.vstack([first.vertices, second.vertices]))
