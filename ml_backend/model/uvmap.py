"""The UV sampling function F (UV map -> per-vertex values) and its inverse (vertex values -> UV map).

Paper eq. 1 uses F to bring the UV-space corrections of ModelNet to the vertices.  Conventions
(docs/architecture.md): UV origin bottom-left, v up; texel (row r, col c) of an H x W map sits
at uv = ((c + 0.5) / W, 1 - (r + 0.5) / H).

* F, :func:`sample_uv_map`: bilinear interpolation of the four texels around each vertex's
  uv, clamped at the map border.  :func:`bilinear_stencil` returns the (V, 4) texel indices
  and weights so torch code (:mod:`ml_backend.model.uvmap_torch`) applies the same F with autograd.
* Inverse, :func:`vertices_to_uv_map`: rasterize the UV triangles at texel centers with
  barycentric interpolation of vertex values, then dilate into the gutters (each empty texel
  next to filled ones takes their mean, :data:`DEFAULT_DILATION_PX` rings), so bilinear
  sampling near a chart border never reads empty texels.  The whole inverse is one sparse
  linear operator (:class:`UVOperator`, COO rows/cols/weights), built once per mesh.

Round trip: for values that vary linearly over the UV plane, F(inverse(values)) reproduces
them exactly wherever a vertex's four texels are covered by triangles; in general the error
is at most ``|grad_uv f| * texel_diagonal``, tested in ``tests/test_uvmap.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

DEFAULT_DILATION_PX = 3
BARYCENTRIC_EPSILON = 1e-9
"""Texel centers this close outside a triangle still count as inside (shared edges)."""
NEIGHBOUR_OFFSETS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))


def texel_uv(height: int, width: int) -> np.ndarray:
    """UV coordinates of all texel centers, ``(H, W, 2)`` float64."""
    cols = (np.arange(width) + 0.5) / width
    rows = 1.0 - (np.arange(height) + 0.5) / height
    u, v = np.meshgrid(cols, rows)
    return np.stack([u, v], axis=-1)


def uv_to_pixel(uv: np.ndarray, height: int, width: int) -> np.ndarray:
    """Continuous (col, row) texel coordinates of uv points, ``(N, 2)``; texel centers are integers."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([uv[:, 0] * width - 0.5, (1.0 - uv[:, 1]) * height - 0.5], axis=1)


def _check_uv(uv: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or not np.isfinite(uv).all():
        raise InputError(f"uv must be a finite (V, 2) array, got shape {uv.shape}; pass template.uv.")
    return uv


def bilinear_stencil(uv: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Texel indices ``(V, 4)`` int64 (flat ``row * W + col``) and weights ``(V, 4)`` of F.

    Points outside the texel-center grid clamp to the border texels.
    """
    pixel = uv_to_pixel(_check_uv(uv), height, width)
    col = np.clip(pixel[:, 0], 0.0, width - 1.0)
    row = np.clip(pixel[:, 1], 0.0, height - 1.0)
    c0 = np.minimum(np.floor(col).astype(np.int64), width - 2 if width > 1 else 0)
    r0 = np.minimum(np.floor(row).astype(np.int64), height - 2 if height > 1 else 0)
    c1 = np.minimum(c0 + 1, width - 1)
    r1 = np.minimum(r0 + 1, height - 1)
    fc = col - c0
    fr = row - r0
    index = np.stack([r0 * width + c0, r0 * width + c1, r1 * width + c0, r1 * width + c1], axis=1)
    weight = np.stack([(1 - fr) * (1 - fc), (1 - fr) * fc, fr * (1 - fc), fr * fc], axis=1)
    return index, weight


def sample_uv_map(uv_map: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """F of paper eq. 1: bilinear samples of ``uv_map (H, W, C)`` or ``(H, W)`` at ``uv (V, 2)``.

    Returns ``(V, C)`` (or ``(V,)`` for a 2-D map) in the map's units and dtype float64.
    """
    uv_map = np.asarray(uv_map)
    if uv_map.ndim not in (2, 3):
        raise InputError(f"uv_map must be (H, W) or (H, W, C), got shape {uv_map.shape}.")
    height, width = uv_map.shape[:2]
    index, weight = bilinear_stencil(uv, height, width)
    flat = uv_map.reshape(height * width, -1)
    # einsum on the map's own dtype with the float64 stencil: the same float64 result as
    # gather-multiply-sum in float64, without three (V, 4, C) float64 temporaries (a 168-channel
    # blendshape map took 0.5 s, mostly page faults; this takes ~10 ms).
    out = np.einsum("vkc,vk->vc", flat[index], weight)
    return out[:, 0] if uv_map.ndim == 2 else out


@dataclass(frozen=True)
class UVOperator:
    """The inverse of F as a sparse ``(H*W, V)`` matrix in COO form.

    ``rows``/``cols``/``weights`` (nnz,): map[rows] += weights * values[cols];
    ``covered (H, W)`` bool: texels inside a UV triangle; ``filled (H, W)``: covered or dilated.
    """

    height: int
    width: int
    num_vertices: int
    rows: np.ndarray
    cols: np.ndarray
    weights: np.ndarray
    covered: np.ndarray
    filled: np.ndarray


def rasterize_barycentric(
    uv: np.ndarray, faces: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which face covers each texel center, with barycentrics.

    Returns ``face (H*W,)`` int64 (-1 where uncovered) and ``bary (H*W, 3)``.  Where UV
    triangles overlap, the later face wins.  Also returns the same face map as ``(H, W)``.
    """
    pixel = uv_to_pixel(_check_uv(uv), height, width)
    faces = np.asarray(faces, dtype=np.int64)
    face_of = np.full(height * width, -1, dtype=np.int64)
    bary = np.zeros((height * width, 3))
    tri = pixel[faces]  # (F, 3, 2)
    lo = np.clip(np.ceil(tri.min(axis=1) - BARYCENTRIC_EPSILON), 0, [width - 1, height - 1]).astype(np.int64)
    hi = np.clip(np.floor(tri.max(axis=1) + BARYCENTRIC_EPSILON), -1, [width - 1, height - 1]).astype(
        np.int64
    )
    for f in np.flatnonzero((hi >= lo).all(axis=1)):
        cols, rows = np.meshgrid(np.arange(lo[f, 0], hi[f, 0] + 1), np.arange(lo[f, 1], hi[f, 1] + 1))
        points = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(np.float64)
        a, b, c = tri[f]
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if abs(area) < BARYCENTRIC_EPSILON:
            continue
        w1 = ((points[:, 0] - a[0]) * (c[1] - a[1]) - (points[:, 1] - a[1]) * (c[0] - a[0])) / area
        w2 = ((b[0] - a[0]) * (points[:, 1] - a[1]) - (b[1] - a[1]) * (points[:, 0] - a[0])) / area
        w0 = 1.0 - w1 - w2
        weights = np.stack([w0, w1, w2], axis=1)
        inside = (weights >= -BARYCENTRIC_EPSILON).all(axis=1)
        flat = (points[inside, 1] * width + points[inside, 0]).astype(np.int64)
        face_of[flat] = f
        bary[flat] = np.clip(weights[inside], 0.0, 1.0)
    return face_of, bary, face_of.reshape(height, width)


def build_uv_operator(
    uv: np.ndarray, faces: np.ndarray, size: int | tuple[int, int], dilation_px: int = DEFAULT_DILATION_PX
) -> UVOperator:
    """Precompute the inverse of F for a mesh (``uv (V, 2)``, ``faces (F, 3)``) at ``size`` texels."""
    height, width = (size, size) if isinstance(size, int) else size
    uv = _check_uv(uv)
    face_of, bary, _ = rasterize_barycentric(uv, faces, height, width)
    faces = np.asarray(faces, dtype=np.int64)
    covered = face_of >= 0
    row_entries: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    texels = np.flatnonzero(covered)
    corner_vertices = faces[face_of[texels]]
    for t, verts, w in zip(texels.tolist(), corner_vertices, bary[texels], strict=True):
        row_entries[t] = (verts, w)
    filled = covered.reshape(height, width).copy()
    for _ in range(dilation_px):
        ring: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        empty_r, empty_c = np.nonzero(~filled)
        for r, c in zip(empty_r.tolist(), empty_c.tolist(), strict=True):
            sources = [
                (r + dr) * width + (c + dc)
                for dr, dc in NEIGHBOUR_OFFSETS
                if 0 <= r + dr < height and 0 <= c + dc < width and filled[r + dr, c + dc]
            ]
            if sources:
                ring[r * width + c] = (
                    np.concatenate([row_entries[s][0] for s in sources]),
                    np.concatenate([row_entries[s][1] for s in sources]) / len(sources),
                )
        if not ring:
            break
        row_entries.update(ring)
        for t in ring:
            filled[t // width, t % width] = True
    rows = (
        np.concatenate([np.full(len(v), t) for t, (v, _) in row_entries.items()])
        if row_entries
        else np.zeros(0)
    )
    cols = np.concatenate([v for v, _ in row_entries.values()]) if row_entries else np.zeros(0)
    weights = np.concatenate([w for _, w in row_entries.values()]) if row_entries else np.zeros(0)
    return UVOperator(
        height=height,
        width=width,
        num_vertices=len(uv),
        rows=rows.astype(np.int64),
        cols=cols.astype(np.int64),
        weights=weights.astype(np.float64),
        covered=covered.reshape(height, width),
        filled=filled,
    )


def vertices_to_uv_map(values: np.ndarray, operator: UVOperator, fill: float = 0.0) -> np.ndarray:
    """Inverse of F: per-vertex ``values (V,)`` or ``(V, C)`` -> UV map ``(H, W)`` or ``(H, W, C)``.

    Texels neither covered nor reached by dilation get ``fill``.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape[0] != operator.num_vertices:
        raise InputError(
            f"values have {values.shape[0]} rows but the UV operator was built for "
            f"{operator.num_vertices} vertices; rebuild it with build_uv_operator for this mesh."
        )
    flat_values = values.reshape(operator.num_vertices, -1)
    out = np.zeros((operator.height * operator.width, flat_values.shape[1]))
    np.add.at(out, operator.rows, operator.weights[:, None] * flat_values[operator.cols])
    out[~operator.filled.ravel()] = fill
    shape = (operator.height, operator.width, *values.shape[1:])
    return out.reshape(shape)
