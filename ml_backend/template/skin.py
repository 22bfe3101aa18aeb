"""The template's skin surface: MediaPipe's canonical mesh, opened at eyes and mouth, subdivided.

Steps (build time):

1. :func:`mediapipe_to_blender` turns MediaPipe's frame (cm, Y up, face toward +Z, v down)
   into the template frame (meters, X = subject's left, face toward -Y, Z up, v up).  It is a
   proper rotation (MediaPipe's +X already is the subject's left), so faces keep their winding.
2. :func:`cut_contour_faces` removes the triangles whose three corners lie on an eyelid
   contour (the eye holes, 14 per eye) or on the inner-lip contour (the mouth slit, 18).  The
   canonical mesh already has distinct upper and lower inner-lip vertices that meet only at
   the mouth corners 78/308, so removing the slit triangles lets the lips separate.
3. :func:`~ml_backend.template.subdivision.subdivide` (butterfly, :data:`SUBDIVISION_LEVELS`)
   keeps the 468 landmarks as vertices 0..467.
4. :func:`~ml_backend.template.lip_seal.seal_lips` closes the canonical face's 5.5 mm lip gap.
5. :func:`symmetrize` makes the surface exactly mirror-symmetric through the mirror map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FormatError
from ..model.parsing_regions import order_edges
from .lip_seal import seal_lips
from .mediapipe_geometry import CanonicalMesh
from .subdivision import subdivide
from .topology import boundary_loops

CM_TO_M = 0.01
SUBDIVISION_LEVELS = 2
"""Two levels: 7.1K skin vertices (see docs/template.md for why not the paper's 12K)."""
MIRROR_MATCH_TOLERANCE_M = 1e-5
"""How far a vertex may sit from the mirror image of its partner before symmetrizing."""
LEFT_EYE_OUTER, LEFT_EYE_INNER = 263, 362
RIGHT_EYE_OUTER, RIGHT_EYE_INNER = 33, 133
MOUTH_INNER_RIGHT, MOUTH_INNER_LEFT = 78, 308
UPPER_INNER_LIP_MID, LOWER_INNER_LIP_MID = 13, 14
LEFT_UPPER_LID_MID, RIGHT_UPPER_LID_MID = 386, 159
FOREHEAD_TOP = 10


@dataclass(frozen=True)
class Skin:
    """The opened, subdivided skin surface in the template frame.

    ``positions (V, 3)`` meters; ``uv (V, 2)`` Blender UV; ``faces (F, 3)``; ``mirror (V,)`` the
    index of each vertex's mirror image.  Contours are ordered vertex arrays running from the
    *inner* (medial) corner to the outer one for lids, right (78) to left (308) for lips:
    ``lids[(side, "upper"|"lower")]`` with side ``"L"``/``"R"``, ``inner_lip_upper``,
    ``inner_lip_lower`` and the face ``outline`` loop.
    """

    positions: np.ndarray
    uv: np.ndarray
    faces: np.ndarray
    mirror: np.ndarray
    lids: dict[tuple[str, str], np.ndarray]
    inner_lip_upper: np.ndarray
    inner_lip_lower: np.ndarray
    outline: np.ndarray


def mediapipe_to_blender(positions_cm: np.ndarray, uv_mediapipe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe canonical frame -> template frame.

    ``positions_cm (N, 3)`` centimeters (x = subject's left, y up, z toward the viewer) ->
    meters ``(x, -z, y)`` (X left, face toward -Y, Z up).  ``uv (N, 2)`` with v down -> ``(u, 1 - v)``.
    """
    p = np.asarray(positions_cm, dtype=np.float64)
    positions = CM_TO_M * np.stack([p[:, 0], -p[:, 2], p[:, 1]], axis=1)
    uv = np.asarray(uv_mediapipe, dtype=np.float64)
    return positions, np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)


def mirror_map(positions: np.ndarray, tolerance: float = MIRROR_MATCH_TOLERANCE_M) -> np.ndarray:
    """Index of each vertex's mirror image through the plane X = 0, ``(N,)`` int64.

    Raises :class:`FormatError` if some vertex has no partner within ``tolerance`` meters or
    the map is not an involution.
    """
    flipped = positions * np.array([-1.0, 1.0, 1.0])
    d2 = ((positions[:, None, :] - flipped[None, :, :]) ** 2).sum(-1)
    partner = d2.argmin(axis=1)
    worst = float(np.sqrt(d2[np.arange(len(positions)), partner].max()))
    if worst > tolerance or not np.array_equal(partner[partner], np.arange(len(positions))):
        raise FormatError(
            f"canonical mesh is not mirror-symmetric (worst mismatch {worst:.2e} m); "
            "re-fetch it with tools/fetch_mediapipe.py."
        )
    return partner.astype(np.int64)


def symmetrize(positions: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Average each vertex with the mirror image of its partner: exact symmetry, ``(V, 3)``."""
    flip = np.array([-1.0, 1.0, 1.0])
    out = 0.5 * (positions + positions[mirror] * flip)
    on_plane = mirror == np.arange(len(mirror))
    out[on_plane, 0] = 0.0
    return out


def contour_vertices(edge_list: list[list[int]]) -> np.ndarray:
    """The vertices of a MediaPipe connection list that forms one closed contour."""
    chains = order_edges(edge_list)
    if len(chains) != 1 or not chains[0].closed:
        raise FormatError(
            "topology: a lid contour should be one closed loop; re-run tools/fetch_mediapipe.py."
        )
    return chains[0].indices


def cut_contour_faces(faces: np.ndarray, contours: list[np.ndarray]) -> np.ndarray:
    """Remove the faces whose three corners all lie on one of ``contours``; returns ``(F', 3)``."""
    keep = np.ones(len(faces), dtype=bool)
    for contour in contours:
        keep &= ~np.isin(faces, contour).all(axis=1)
    return np.asarray(faces)[keep]


def _loop_containing(loops: list[np.ndarray], vertex: int) -> np.ndarray:
    for loop in loops:
        if vertex in loop:
            return loop
    raise FormatError(f"skin: no boundary loop through landmark {vertex}; the cut failed.")


def _path(loop: np.ndarray, start: int, end: int) -> np.ndarray:
    i = int(np.flatnonzero(loop == start)[0])
    rolled = np.roll(loop, -i)
    j = int(np.flatnonzero(rolled == end)[0])
    return rolled[: j + 1]


def split_contour(loop: np.ndarray, start: int, end: int, marker: int) -> tuple[np.ndarray, np.ndarray]:
    """Split a closed loop between corners ``start`` and ``end``: (the half containing ``marker``,
    the other half), both running start -> end."""
    forward = _path(loop, start, end)
    backward = _path(loop[::-1], start, end)
    return (forward, backward) if marker in forward else (backward, forward)


def build_skin(canonical: CanonicalMesh, connections: dict[str, list[list[int]]]) -> Skin:
    """Steps 1-4 of the module docstring."""
    positions, uv = mediapipe_to_blender(canonical.positions, canonical.uv)
    mirror = mirror_map(positions)
    lips = [c.indices for c in order_edges(connections["FACEMESH_LIPS"]) if MOUTH_INNER_RIGHT in c.indices]
    if len(lips) != 1:
        raise FormatError(
            "topology: FACEMESH_LIPS lacks the inner-lip loop; re-run tools/fetch_mediapipe.py."
        )
    contours = [
        contour_vertices(connections["FACEMESH_LEFT_EYE"]),
        contour_vertices(connections["FACEMESH_RIGHT_EYE"]),
        lips[0],
    ]
    faces = cut_contour_faces(canonical.faces, contours)
    mesh = subdivide(positions, uv, faces, mirror, SUBDIVISION_LEVELS)
    loops = boundary_loops(mesh.faces)
    mouth = _loop_containing(loops, UPPER_INNER_LIP_MID)
    upper, lower = split_contour(mouth, MOUTH_INNER_RIGHT, MOUTH_INNER_LEFT, UPPER_INNER_LIP_MID)
    sealed = seal_lips(symmetrize(mesh.positions, mesh.mirror), mesh.faces, upper, lower)
    skin_positions = symmetrize(sealed, mesh.mirror)
    lids: dict[tuple[str, str], np.ndarray] = {}
    for side, inner, outer, upper_mid in (
        ("L", LEFT_EYE_INNER, LEFT_EYE_OUTER, LEFT_UPPER_LID_MID),
        ("R", RIGHT_EYE_INNER, RIGHT_EYE_OUTER, RIGHT_UPPER_LID_MID),
    ):
        loop = _loop_containing(loops, inner)
        lids[(side, "upper")], lids[(side, "lower")] = split_contour(loop, inner, outer, upper_mid)
    return Skin(
        positions=skin_positions,
        uv=mesh.uv,
        faces=mesh.faces,
        mirror=mesh.mirror,
        lids=lids,
        inner_lip_upper=upper,
        inner_lip_lower=lower,
        outline=_loop_containing(loops, FOREHEAD_TOP),
    )
