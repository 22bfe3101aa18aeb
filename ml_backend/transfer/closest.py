"""Closest points on a triangle mesh (bpy-free): a KD-tree over triangle centroids proposes
candidates, exact point-triangle projection (plane projection when inside, else the nearest of the three edges)
picks the nearest; :meth:`TriangleMeshQuery.query_facing` prefers candidates whose normal agrees with the query's.

Exactness: the true closest triangle is found whenever it is among the :data:`CANDIDATES`
triangles with the nearest centroids, which holds for meshes whose triangles are of similar
size near the query (the persona's subdivided template); tests compare against brute force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

CANDIDATES = 8
"""Triangles tested exactly per query point."""
DEGENERATE_DET = 1e-12
"""A triangle whose Gram determinant is below this fraction of ``|ab|^2 |ac|^2`` is treated as its edges."""
CHUNK_POINTS = 1 << 16
FACING_CANDIDATES = 16
"""Triangles tested per point (nearest centroids) by :meth:`TriangleMeshQuery.query_facing`."""
NORMAL_PENALTY_M = 0.01
"""Distance added per unit of ``1 - cos`` between the query's and a candidate's normals: the
lower lip's top (normal up) takes the lower lip, not the upper lip's underside 0.3 mm above it."""


@dataclass(frozen=True)
class ClosestPoints:
    """Per query point: ``face (N,)`` int64, ``bary (N, 3)`` barycentrics of the closest point on that
    face, ``point (N, 3)`` its position and ``distance (N,)`` (mesh units)."""

    face: np.ndarray
    bary: np.ndarray
    point: np.ndarray
    distance: np.ndarray


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentrics ``(M, 3)`` of the point of triangle (a, b, c) nearest p; all inputs ``(M, 3)``.

    The projection onto the triangle's plane when it falls inside, else the nearest point of the
    three edges (clamped segment projections); degenerate triangles reduce to their edges.
    """
    ab, ac, ap = b - a, c - a, p - a
    d00, d01, d11 = _dot(ab, ab), _dot(ab, ac), _dot(ac, ac)
    d20, d21 = _dot(ap, ab), _dot(ap, ac)
    det = d00 * d11 - d01 * d01
    safe = np.where(det > DEGENERATE_DET * np.maximum(d00 * d11, 1e-300), det, np.inf)
    v = (d11 * d20 - d01 * d21) / safe
    w = (d00 * d21 - d01 * d20) / safe
    bary = np.stack([1.0 - v - w, v, w], axis=1)
    outside = ~((bary >= 0).all(axis=1) & np.isfinite(safe))
    if outside.any():
        bary[outside] = _closest_on_edges(p[outside], a[outside], b[outside], c[outside])
    return bary


def _closest_on_edges(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    best = np.full(len(p), np.inf)
    bary = np.zeros((len(p), 3))
    for start, end, i, j in ((a, b, 0, 1), (b, c, 1, 2), (c, a, 2, 0)):
        edge = end - start
        length2 = np.maximum(_dot(edge, edge), 1e-300)
        t = np.clip(_dot(p - start, edge) / length2, 0.0, 1.0)
        nearest = start + t[:, None] * edge
        dist2 = _dot(p - nearest, p - nearest)
        better = dist2 < best
        best[better] = dist2[better]
        bary[better] = 0.0
        bary[better, i] = 1.0 - t[better]
        bary[better, j] = t[better]
    return bary


class TriangleMeshQuery:
    """Closest-point queries against ``vertices (V, 3)`` / ``faces (F, 3)``."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.corners = self.vertices[self.faces]
        self.tree = cKDTree(self.corners.mean(axis=1))
        self.k = min(CANDIDATES, len(self.faces))

    def query(self, points: np.ndarray) -> ClosestPoints:
        """Closest surface points for ``points (N, 3)``."""
        points = np.asarray(points, dtype=np.float64)
        n = len(points)
        face = np.zeros(n, dtype=np.int64)
        bary = np.zeros((n, 3))
        for start in range(0, n, CHUNK_POINTS):
            chunk = points[start : start + CHUNK_POINTS]
            _, candidates = self.tree.query(chunk, k=self.k)
            candidates = np.asarray(candidates).reshape(len(chunk), self.k)
            flat = candidates.ravel()
            repeated = np.repeat(chunk, self.k, axis=0)
            tri = self.corners[flat]
            weights = closest_on_triangles(repeated, tri[:, 0], tri[:, 1], tri[:, 2])
            nearest = np.einsum("mk,mkd->md", weights, tri)
            dist2 = ((nearest - repeated) ** 2).sum(1).reshape(len(chunk), self.k)
            best = dist2.argmin(axis=1)
            rows = np.arange(len(chunk))
            face[start : start + len(chunk)] = candidates[rows, best]
            bary[start : start + len(chunk)] = weights.reshape(len(chunk), self.k, 3)[rows, best]
        point = np.einsum("nk,nkd->nd", bary, self.corners[face])
        return ClosestPoints(
            face=face, bary=bary, point=point, distance=np.linalg.norm(point - points, axis=1)
        )

    def query_facing(self, points: np.ndarray, normals: np.ndarray) -> tuple[ClosestPoints, np.ndarray]:
        """The surface point each of ``points (N, 3)`` corresponds to, preferring triangles whose
        normal agrees with ``normals (N, 3)`` (cost: distance + :data:`NORMAL_PENALTY_M` (1 - cos)
        over the :data:`FACING_CANDIDATES` nearest centroids), and that cosine ``(N,)``."""
        points = np.asarray(points, dtype=np.float64)
        unit_normals = _unit_rows(np.asarray(normals, dtype=np.float64))
        n = len(points)
        k = min(FACING_CANDIDATES, len(self.faces))
        face = np.zeros(n, dtype=np.int64)
        bary = np.zeros((n, 3))
        distance = np.zeros(n)
        cosine = np.zeros(n)
        for start in range(0, n, CHUNK_POINTS):
            chunk = points[start : start + CHUNK_POINTS]
            m = len(chunk)
            _, candidates = self.tree.query(chunk, k=k)
            candidates = np.asarray(candidates).reshape(m, k)
            tri = self.corners[candidates.ravel()]
            repeated = np.repeat(chunk, k, axis=0)
            weights = closest_on_triangles(repeated, tri[:, 0], tri[:, 1], tri[:, 2])
            nearest = np.einsum("mk,mkd->md", weights, tri)
            dist = np.linalg.norm(nearest - repeated, axis=1).reshape(m, k)
            face_normal = _unit_rows(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])).reshape(m, k, 3)
            cos = np.einsum("nkc,nc->nk", face_normal, unit_normals[start : start + m])
            best = np.argmin(dist + NORMAL_PENALTY_M * (1.0 - cos), axis=1)
            rows = np.arange(m)
            face[start : start + m] = candidates[rows, best]
            bary[start : start + m] = weights.reshape(m, k, 3)[rows, best]
            distance[start : start + m] = dist[rows, best]
            cosine[start : start + m] = cos[rows, best]
        point = np.einsum("nk,nkd->nd", bary, self.corners[face])
        return ClosestPoints(face=face, bary=bary, point=point, distance=distance), cosine


def _unit_rows(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)
