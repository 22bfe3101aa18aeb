"""Triangle-mesh topology helpers: unique edges, half-edge opposites, boundary loops, rings.

Pure numpy / Python on index arrays; shared by the build (cutting, subdivision, rigging) and
by :mod:`ml_backend.template.mesh_ops`.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..errors import FormatError


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """Undirected edges of a triangle mesh, ``(E, 2)`` int64 with ``a < b``, sorted."""
    faces = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(edges, axis=1), axis=0)


def half_edge_opposites(faces: np.ndarray) -> dict[tuple[int, int], int]:
    """Map each directed half-edge ``(i, j)`` of a triangle ``(i, j, k)`` to its opposite vertex k."""
    opposite: dict[tuple[int, int], int] = {}
    for i, j, k in np.asarray(faces, dtype=np.int64).tolist():
        for edge, other in (((i, j), k), ((j, k), i), ((k, i), j)):
            if edge in opposite:
                raise FormatError(f"mesh: half-edge {edge} used twice (non-manifold or flipped faces).")
            opposite[edge] = other
    return opposite


def boundary_edges(faces: np.ndarray) -> np.ndarray:
    """Directed boundary half-edges ``(B, 2)`` (those whose twin is absent), in face orientation."""
    opposite = half_edge_opposites(faces)
    return np.array([e for e in opposite if (e[1], e[0]) not in opposite], dtype=np.int64).reshape(-1, 2)


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Closed boundary loops, each an ordered vertex array following the face orientation.

    Loops start at their smallest vertex index, so the result is deterministic.  Raises
    :class:`FormatError` when a boundary vertex has more than one outgoing boundary edge.
    """
    successor: dict[int, int] = {}
    for a, b in boundary_edges(faces).tolist():
        if a in successor:
            raise FormatError(f"mesh: boundary vertex {a} is pinched (two boundary loops meet there).")
        successor[a] = b
    loops: list[np.ndarray] = []
    seen: set[int] = set()
    for start in sorted(successor):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        current = successor[start]
        while current != start:
            loop.append(current)
            seen.add(current)
            current = successor[current]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def vertex_neighbours(faces: np.ndarray, num_vertices: int) -> list[list[int]]:
    """One-ring neighbour lists (sorted) of every vertex of a triangle mesh."""
    rings: list[set[int]] = [set() for _ in range(num_vertices)]
    for a, b in unique_edges(faces).tolist():
        rings[a].add(b)
        rings[b].add(a)
    return [sorted(r) for r in rings]


def loop_path(loop: np.ndarray, start: int, end: int) -> np.ndarray:
    """The vertices of a closed ``loop`` from ``start`` to ``end`` (both included), going forward."""
    loop = np.asarray(loop)
    hits_start = np.flatnonzero(loop == start)
    hits_end = np.flatnonzero(loop == end)
    if not len(hits_start) or not len(hits_end):
        raise FormatError(f"mesh: vertices {start} and {end} are not both on the boundary loop.")
    rolled = np.roll(loop, -int(hits_start[0]))
    stop = int(np.flatnonzero(rolled == end)[0])
    return rolled[: stop + 1].copy()


def edge_faces(faces: np.ndarray) -> dict[tuple[int, int], list[int]]:
    """Undirected edge ``(a < b)`` -> indices of the faces that use it."""
    table: dict[tuple[int, int], list[int]] = defaultdict(list)
    for f, (i, j, k) in enumerate(np.asarray(faces, dtype=np.int64).tolist()):
        for a, b in ((i, j), (j, k), (k, i)):
            table[(min(a, b), max(a, b))].append(f)
    return table
