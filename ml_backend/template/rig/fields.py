"""Scalar fields over the skin the rig is made of: geodesic distances and falloffs.

Geodesic distance is the shortest path along mesh edges (Dijkstra), so it respects the eye
holes and the mouth slit: the upper lip is far from the lower lip even where they touch.
"""

from __future__ import annotations

import heapq

import numpy as np

from ..topology import unique_edges


class EdgeGraph:
    """The skin's edge graph with edge lengths in meters (CSR adjacency)."""

    def __init__(self, positions: np.ndarray, faces: np.ndarray) -> None:
        edges = unique_edges(faces)
        lengths = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
        both = np.concatenate([edges, edges[:, ::-1]])
        both_lengths = np.concatenate([lengths, lengths])
        order = np.argsort(both[:, 0], kind="stable")
        self.num_vertices = len(positions)
        self.targets = both[order, 1]
        self.lengths = both_lengths[order]
        self.offsets = np.searchsorted(both[order, 0], np.arange(self.num_vertices + 1))

    def geodesic(self, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance ``(V,)`` meters from the nearest of ``sources`` and which source it is ``(V,)``.

        Unreachable vertices get ``inf`` and source -1.
        """
        distance = np.full(self.num_vertices, np.inf)
        nearest = np.full(self.num_vertices, -1, dtype=np.int64)
        heap: list[tuple[float, int, int]] = []
        for s in np.asarray(sources, dtype=np.int64).tolist():
            distance[s] = 0.0
            nearest[s] = s
            heap.append((0.0, s, s))
        heapq.heapify(heap)
        targets, lengths, offsets = self.targets.tolist(), self.lengths.tolist(), self.offsets.tolist()
        dist = distance.tolist()
        near = nearest.tolist()
        while heap:
            d, v, src = heapq.heappop(heap)
            if d > dist[v]:
                continue
            for k in range(offsets[v], offsets[v + 1]):
                u = targets[k]
                nd = d + lengths[k]
                if nd < dist[u]:
                    dist[u] = nd
                    near[u] = src
                    heapq.heappush(heap, (nd, u, src))
        return np.array(dist), np.array(near, dtype=np.int64)


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """Hermite smoothstep: 0 below ``edge0``, 1 above ``edge1`` (``edge0 > edge1`` reverses it)."""
    t = np.clip((np.asarray(x, dtype=np.float64) - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def falloff(distance: np.ndarray, radius: float, plateau: float = 0.0) -> np.ndarray:
    """1 up to ``plateau * radius``, smooth decay to 0 at ``radius`` (compact support)."""
    return 1.0 - smoothstep(plateau * radius, radius, distance)


def rotation_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation ``(3, 3)`` by ``angle`` radians about unit ``axis`` (right-handed)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)
