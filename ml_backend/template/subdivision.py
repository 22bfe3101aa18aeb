"""Interpolating 1-to-4 triangle subdivision (modified butterfly) that keeps vertex indices.

Each level keeps every existing vertex at its index and position (so MediaPipe's 468
landmarks stay vertices 0..467 and stay exactly where MediaPipe puts them) and appends one
vertex per edge, in :func:`~ml_backend.template.topology.unique_edges` order.

Placement of a new edge vertex (Dyn, Levin & Gregory 1990, "butterfly"):

* interior edge with all four wings: ``1/2 (a + b) + 1/8 (c + d) - 1/16 (e1 + e2 + e3 + e4)``;
* interior edge missing a wing (next to a boundary): Loop's odd rule
  ``3/8 (a + b) + 1/8 (c + d)``;
* boundary edge: the 4-point curve rule ``9/16 (a + b) - 1/16 (a_prev + b_next)`` along the
  boundary loop, so eye, mouth and outline contours stay smooth curves.

UVs are carried *linearly* (edge midpoints): each UV triangle splits exactly into four, so
the UV layout never folds.  The vertex mirror map is carried along (the mirror of the new
vertex on edge (a, b) is the new vertex on edge (m(a), m(b))).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FormatError
from .topology import half_edge_opposites, unique_edges

BUTTERFLY_EDGE = 1.0 / 2.0
BUTTERFLY_OPPOSITE = 1.0 / 8.0
BUTTERFLY_WING = -1.0 / 16.0
LOOP_ODD_EDGE = 3.0 / 8.0
LOOP_ODD_OPPOSITE = 1.0 / 8.0
FOUR_POINT_INNER = 9.0 / 16.0
FOUR_POINT_OUTER = -1.0 / 16.0


@dataclass(frozen=True)
class SubdividedMesh:
    """One subdivision level: positions ``(V, 3)``, uv ``(V, 2)``, faces ``(F, 3)``, mirror ``(V,)``."""

    positions: np.ndarray
    uv: np.ndarray
    faces: np.ndarray
    mirror: np.ndarray


def _boundary_neighbours(opposite: dict[tuple[int, int], int]) -> tuple[dict[int, int], dict[int, int]]:
    """Successor and predecessor of each boundary vertex along its boundary loop."""
    successor = {a: b for (a, b) in opposite if (b, a) not in opposite}
    predecessor = {b: a for a, b in successor.items()}
    return successor, predecessor


def edge_point_weights(
    a: int,
    b: int,
    opposite: dict[tuple[int, int], int],
    successor: dict[int, int],
    predecessor: dict[int, int],
) -> list[tuple[int, float]]:
    """The stencil (vertex, weight) of the new vertex on edge (a, b); weights sum to 1."""
    if (a, b) not in opposite:
        a, b = b, a
    c = opposite[(a, b)]
    if (b, a) not in opposite:  # boundary edge a -> b
        return [
            (a, FOUR_POINT_INNER),
            (b, FOUR_POINT_INNER),
            (predecessor[a], FOUR_POINT_OUTER),
            (successor[b], FOUR_POINT_OUTER),
        ]
    d = opposite[(b, a)]
    wings = [opposite.get(edge) for edge in ((a, c), (c, b), (d, a), (b, d))]
    if any(w is None for w in wings):
        return [(a, LOOP_ODD_EDGE), (b, LOOP_ODD_EDGE), (c, LOOP_ODD_OPPOSITE), (d, LOOP_ODD_OPPOSITE)]
    stencil = [(a, BUTTERFLY_EDGE), (b, BUTTERFLY_EDGE), (c, BUTTERFLY_OPPOSITE), (d, BUTTERFLY_OPPOSITE)]
    return stencil + [(int(w), BUTTERFLY_WING) for w in wings if w is not None]


def subdivide_once(
    positions: np.ndarray, uv: np.ndarray, faces: np.ndarray, mirror: np.ndarray
) -> SubdividedMesh:
    """One butterfly level: ``V + E`` vertices and ``4 F`` faces (see the module docstring)."""
    positions = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    num_vertices = len(positions)
    edges = unique_edges(faces)
    edge_index = {(a, b): num_vertices + e for e, (a, b) in enumerate(edges.tolist())}
    opposite = half_edge_opposites(faces)
    successor, predecessor = _boundary_neighbours(opposite)
    new_positions = np.empty((len(edges), 3))
    for e, (a, b) in enumerate(edges.tolist()):
        stencil = edge_point_weights(a, b, opposite, successor, predecessor)
        new_positions[e] = sum(w * positions[v] for v, w in stencil)
    new_uv = 0.5 * (uv[edges[:, 0]] + uv[edges[:, 1]])
    new_mirror = np.empty(len(edges), dtype=np.int64)
    for e, (a, b) in enumerate(edges.tolist()):
        ma, mb = int(mirror[a]), int(mirror[b])
        key = (min(ma, mb), max(ma, mb))
        if key not in edge_index:
            raise FormatError("subdivision: the mirror map does not map edges to edges; mesh not symmetric.")
        new_mirror[e] = edge_index[key]

    def mid(i: int, j: int) -> int:
        return edge_index[(min(i, j), max(i, j))]

    out_faces = []
    for i, j, k in faces.tolist():
        ij, jk, ki = mid(i, j), mid(j, k), mid(k, i)
        out_faces += [(i, ij, ki), (ij, j, jk), (ki, jk, k), (ij, jk, ki)]
    return SubdividedMesh(
        positions=np.concatenate([positions, new_positions]),
        uv=np.concatenate([uv, new_uv]),
        faces=np.array(out_faces, dtype=np.int64),
        mirror=np.concatenate([np.asarray(mirror, dtype=np.int64), new_mirror]),
    )


def subdivide(
    positions: np.ndarray, uv: np.ndarray, faces: np.ndarray, mirror: np.ndarray, levels: int
) -> SubdividedMesh:
    """Apply :func:`subdivide_once` ``levels`` times."""
    mesh = SubdividedMesh(
        np.asarray(positions, float), np.asarray(uv, float), np.asarray(faces), np.asarray(mirror)
    )
    for _ in range(levels):
        mesh = subdivide_once(mesh.positions, mesh.uv, mesh.faces, mesh.mirror)
    return mesh
