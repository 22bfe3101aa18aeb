"""Deformation transfer (Sumner and Popovic 2004): the persona's blendshapes on another mesh.

Each persona triangle's blendshape is a deformation gradient ``Q = V~ V^-1`` (its two edges and
Sumner's fourth vertex along the scaled normal, :func:`deformation_gradients`).  A target
triangle takes the gradient of the persona triangle its centroid corresponds to (through the
alignment's map and the closest persona point), pulled back into the target's frame by the
alignment's rotation and faded by a region weight (distance to the persona surface and normal
agreement), so outside the face it is the identity.  The target's new vertex positions are the
least-squares fit of those gradients over the target's own edges (:func:`solve_displacements`):
a sparse Poisson system (scipy's SuperLU, factorized once for every key), with every vertex that touches no
weighted triangle held at rest and a weak pull toward the closest-point displacement
(:func:`direct_displacements`) that fixes what gradients cannot (where a part moves as a whole).  Because the gradients act on the target's own edges, the keys
keep the rig's proportions (a wide mouth opens as a wide mouth, a large head moves in its own
scale).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .alignment import Alignment
from .closest import TriangleMeshQuery
from .sampling import Falloff, smoothstep

MIN_NORMAL_AGREEMENT = (0.2, 0.6)
"""Cosine between a target triangle's normal and its persona triangle's, from no weight to full
weight (eyeballs behind the lids and the inside of the lips do not take the skin's motion)."""
ANCHOR_WEIGHT = 1e-3
"""Weak pull toward the closest-point displacements, relative to the mean edge weight per vertex."""
STILL_TOLERANCE = 1e-6
"""A key whose gradients all lie this close to the identity is written as the rest shape."""


@dataclass(frozen=True)
class TriangleCorrespondence:
    """Per target triangle: ``source (F_t,)`` the persona triangle, ``weight (F_t,)`` in [0, 1]."""

    source: np.ndarray
    weight: np.ndarray


def triangle_frames(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(..., F, 3, 3)`` columns: the two edges from corner 0 and the normal scaled to
    ``1 / sqrt(|e1 x e2|)`` (Sumner's fourth vertex), of ``vertices (..., V, 3)``."""
    corners = vertices[..., faces, :]
    e1 = corners[..., 1, :] - corners[..., 0, :]
    e2 = corners[..., 2, :] - corners[..., 0, :]
    normal = np.cross(e1, e2)
    length = np.linalg.norm(normal, axis=-1, keepdims=True)
    normal = normal / np.sqrt(np.maximum(length, 1e-30))
    return np.stack([e1, e2, normal], axis=-1)


def deformation_gradients(rest: np.ndarray, shapes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(K, F, 3, 3)`` gradients Q with ``Q @ frame(rest) = frame(shape)`` per triangle, for
    ``rest (V, 3)`` and ``shapes (K, V, 3)`` absolute positions."""
    rest_frames = triangle_frames(np.asarray(rest, np.float64), faces)
    inverse = np.linalg.pinv(rest_frames)
    return triangle_frames(np.asarray(shapes, np.float64), faces) @ inverse[None]


def correspond_triangles(
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    alignment: Alignment,
    persona: TriangleMeshQuery,
    falloff: Falloff | None = None,
) -> TriangleCorrespondence:
    """Each target triangle's persona triangle (:meth:`~.closest.TriangleMeshQuery.query_facing`
    of its mapped centroid on the ``persona`` surface) and weight: the falloff of that distance
    times the agreement of the two normals."""
    falloff = falloff or Falloff()
    source_vertices = persona.vertices
    corners = np.asarray(target_vertices, np.float64)[target_faces]
    centroid = corners.mean(axis=1)
    source = np.zeros(len(target_faces), np.int64)
    weight = np.zeros(len(target_faces))
    # Only triangles whose centroid maps near the persona's bounding box can be on its face.
    lo, hi = source_vertices.min(axis=0) - falloff.outer_m, source_vertices.max(axis=0) + falloff.outer_m
    mapped_centroid = alignment.point_map.apply(centroid)
    near_box = np.all((mapped_centroid >= lo) & (mapped_centroid <= hi), axis=1)
    if not near_box.any():
        return TriangleCorrespondence(source, weight)
    mapped = alignment.point_map.apply(corners[near_box].reshape(-1, 3)).reshape(-1, 3, 3)
    normal = np.cross(mapped[:, 1] - mapped[:, 0], mapped[:, 2] - mapped[:, 0])
    closest, agreement = persona.query_facing(mapped.mean(axis=1), normal)
    near = 1.0 - smoothstep(falloff.inner_m, falloff.outer_m, closest.distance)
    facing = smoothstep(MIN_NORMAL_AGREEMENT[0], MIN_NORMAL_AGREEMENT[1], agreement)
    source[near_box], weight[near_box] = closest.face, near * facing
    return TriangleCorrespondence(source, weight)


def target_gradients(
    source_gradients: np.ndarray, correspondence: TriangleCorrespondence, alignment: Alignment
) -> np.ndarray:
    """``(K, A, 3, 3)`` target-frame gradients minus the identity of the A target triangles with
    weight > 0 (in order), faded by the weights: ``w (R^T Q R - I)`` with R the alignment's
    rotation (target -> persona)."""
    rotation = alignment.similarity.rotation
    active = correspondence.weight > 0
    chosen = source_gradients[:, correspondence.source[active]]
    pulled = np.einsum("ji,kfjl,lm->kfim", rotation, chosen, rotation)
    return (pulled - np.eye(3)) * correspondence.weight[active][None, :, None, None]


def direct_displacements(
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    alignment: Alignment,
    persona: TriangleMeshQuery,
    source_shapes: np.ndarray,
    wanted: np.ndarray | None = None,
) -> np.ndarray:
    """``(K, V_t, 3)`` each target vertex's corresponding point on the ``persona`` surface (its
    neutral), that point's offset in ``source_shapes (K, V_s, 3)``
    (:meth:`~.closest.TriangleMeshQuery.query_facing`; the very vertex where the topology is
    shared), carried back into the
    target's frame by the alignment's similarity (the translation the gradients miss); only for
    the ``wanted (V_t,)`` vertices (zero elsewhere; None: all)."""
    from ..template.mesh_ops import vertex_normals

    target_vertices = np.asarray(target_vertices, np.float64)
    wanted = np.ones(len(target_vertices), bool) if wanted is None else np.asarray(wanted, bool)
    offsets = np.asarray(source_shapes, np.float64) - persona.vertices[None]
    out = np.zeros((len(offsets), len(target_vertices), 3))
    if not wanted.any():
        return out
    if alignment.correspondence is not None:
        at_point = offsets[:, np.asarray(alignment.correspondence)[wanted]]
    else:
        normals = vertex_normals(target_vertices, np.asarray(target_faces))[wanted]
        mapped = alignment.point_map.apply(target_vertices[wanted])
        closest, _ = persona.query_facing(mapped, normals @ alignment.similarity.rotation.T)
        corners = persona.faces[closest.face]
        at_point = np.einsum("vc,kvcd->kvd", closest.bary, offsets[:, corners])
    similarity = alignment.similarity
    out[:, wanted] = at_point @ similarity.rotation / similarity.scale
    return out


def _edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per triangle corner pair: ``(3F,)`` start and end vertices and the triangle index."""
    faces = np.asarray(faces, np.int64)
    start = faces[:, [0, 1, 2]].ravel()
    end = faces[:, [1, 2, 0]].ravel()
    return start, end, np.repeat(np.arange(len(faces)), 3)


def solve_displacements(
    vertices: np.ndarray,
    faces: np.ndarray,
    gradients: np.ndarray,
    weights: np.ndarray,
    anchor: np.ndarray,
) -> np.ndarray:
    """``(K, V, 3)`` displacements whose edges best match ``(Q - I) e`` of ``gradients
    (K, A, 3, 3)`` (minus the identity, for the A triangles with ``weights (F,) > 0``; the
    others keep their rest edges) over each triangle's rest edges ``e``, area-weighted;
    vertices touching no weighted triangle stay at zero.

    Energy per key: sum_t A_t sum_(a,b) |u_b - u_a - G_t e_ab|^2 + beta sum_v |u_v - anchor_v|^2
    (``anchor (K, V, 3)``, beta = :data:`ANCHOR_WEIGHT` x the mean edge weight per vertex): one
    sparse symmetric system over the free vertices, factorized once for every key and axis."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import factorized

    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    start, end, tri = _edges(faces)
    corners = vertices[faces]
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    edge_weight = np.maximum(area, 1e-30)[tri]
    k, v = len(gradients), len(vertices)
    active = weights > 0
    free = np.zeros(v, bool)
    free[faces[active].ravel()] = True
    out = np.zeros((k, v, 3))
    if not free.any() or not np.any(np.abs(gradients) > STILL_TOLERANCE):
        return out
    n = int(free.sum())
    index = np.cumsum(free) - 1
    diagonal = (np.bincount(start, edge_weight, v) + np.bincount(end, edge_weight, v))[free]
    beta = ANCHOR_WEIGHT * float(diagonal.mean())
    both = free[start] & free[end]
    off = -np.concatenate([edge_weight[both], edge_weight[both]])
    rows = np.concatenate([index[start[both]], index[end[both]], np.arange(n)])
    cols = np.concatenate([index[end[both]], index[start[both]], np.arange(n)])
    matrix = coo_matrix((np.concatenate([off, diagonal + beta]), (rows, cols)), shape=(n, n)).tocsc()
    solve = factorized(matrix)
    # Edges of weighted triangles carry G e; the rest carry nothing (their rest edge is kept).
    slot = np.full(len(faces), -1)
    slot[active] = np.arange(int(active.sum()))
    moving = slot[tri] >= 0
    rest_edges = (vertices[end] - vertices[start])[moving]
    for key in range(k):
        target = np.einsum("ecd,ed->ec", gradients[key][slot[tri[moving]]], rest_edges)
        flux = edge_weight[moving, None] * target
        rhs = np.stack(
            [np.bincount(end[moving], f, v) - np.bincount(start[moving], f, v) for f in flux.T], axis=1
        )
        rhs = rhs[free] + beta * np.asarray(anchor[key], np.float64)[free]
        out[key, free] = np.stack([solve(np.ascontiguousarray(rhs[:, c])) for c in range(3)], axis=1)
    return out
