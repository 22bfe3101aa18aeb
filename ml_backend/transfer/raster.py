"""Vectorised rasterisation of UV triangles at texel centers, and a UV overlap measure.

Conventions (docs/architecture.md): UV origin bottom-left, v up; texel (row r, col c) of an
H x W map sits at uv = ((c + 0.5) / W, 1 - (r + 0.5) / H).  Triangles are given per corner,
``corner_uv (F, 3, 2)``, because Blender stores UVs per loop (seams split a vertex).

Each triangle's bounding box of texel centers is expanded into candidate texels in bulk (no
per-triangle Python loop), in chunks of at most :data:`CHUNK_TEXELS` candidates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

CHUNK_TEXELS = 1 << 22
"""At most this many candidate texels are tested at once (bounds memory to ~200 MB)."""
INSIDE_EPSILON = 1e-9
"""Texel centers this close outside a triangle count as covered (shared edges get filled)."""
STRICT_EPSILON = 1e-7
"""For overlap counting a texel center must be this far inside (edges shared by two charts
of one seam are not overlaps)."""
DEGENERATE_AREA_PX = 1e-12
"""UV triangles with a smaller area in texels squared cover nothing."""


@dataclass(frozen=True)
class UVRaster:
    """Which triangle covers each texel center.

    ``face (H, W)`` int64, -1 where uncovered (where triangles overlap the highest index wins);
    ``bary (H, W, 3)`` float64 barycentrics of the texel center in that triangle;
    ``count (H, W)`` int32 number of triangles whose strict interior holds the texel center.
    """

    face: np.ndarray
    bary: np.ndarray
    count: np.ndarray

    @property
    def covered(self) -> np.ndarray:
        """``(H, W)`` bool: texels inside some triangle."""
        return self.face >= 0


def check_corner_uv(corner_uv: np.ndarray) -> np.ndarray:
    """Validate ``corner_uv (F, 3, 2)``; returns it as float64."""
    corner_uv = np.asarray(corner_uv, dtype=np.float64)
    if corner_uv.ndim != 3 or corner_uv.shape[1:] != (3, 2):
        raise InputError(
            f"corner UVs must be (F, 3, 2), got {corner_uv.shape}; pass one UV per triangle corner."
        )
    if not np.isfinite(corner_uv).all():
        raise InputError("the UV layer holds NaN or infinite coordinates; unwrap the mesh again.")
    return corner_uv


def rasterize_uv(corner_uv: np.ndarray, height: int, width: int) -> UVRaster:
    """Rasterize ``corner_uv (F, 3, 2)`` (UV units) onto an ``height x width`` texel grid."""
    corner_uv = check_corner_uv(corner_uv)
    if height < 1 or width < 1:
        raise InputError(f"texture size must be positive, got {height} x {width}.")
    pixel = np.empty_like(corner_uv)
    pixel[..., 0] = corner_uv[..., 0] * width - 0.5
    pixel[..., 1] = (1.0 - corner_uv[..., 1]) * height - 0.5
    a, b, c = pixel[:, 0], pixel[:, 1], pixel[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    lo = np.ceil(pixel.min(axis=1) - INSIDE_EPSILON)
    hi = np.floor(pixel.max(axis=1) + INSIDE_EPSILON)
    lo = np.maximum(lo, 0).astype(np.int64)
    hi = np.minimum(hi, [width - 1, height - 1]).astype(np.int64)
    box = np.maximum(hi - lo + 1, 0)
    candidates = box[:, 0] * box[:, 1]
    candidates[np.abs(area) < DEGENERATE_AREA_PX] = 0
    face = np.full(height * width, -1, dtype=np.int64)
    bary = np.zeros((height * width, 3))
    count = np.zeros(height * width, dtype=np.int32)
    order = np.flatnonzero(candidates)
    start = 0
    while start < len(order):
        total = np.cumsum(candidates[order[start:]])
        stop = start + max(1, int(np.searchsorted(total, CHUNK_TEXELS, side="right")))
        _rasterize_chunk(order[start:stop], pixel, area, lo, box, candidates, width, face, bary, count)
        start = stop
    return UVRaster(
        face=face.reshape(height, width),
        bary=bary.reshape(height, width, 3),
        count=count.reshape(height, width),
    )


def _rasterize_chunk(
    faces: np.ndarray,
    pixel: np.ndarray,
    area: np.ndarray,
    lo: np.ndarray,
    box: np.ndarray,
    candidates: np.ndarray,
    width: int,
    face_out: np.ndarray,
    bary_out: np.ndarray,
    count_out: np.ndarray,
) -> None:
    sizes = candidates[faces]
    owner = np.repeat(faces, sizes)
    first = np.repeat(np.cumsum(sizes) - sizes, sizes)
    offset = np.arange(len(owner)) - first
    box_width = box[owner, 0]
    col = lo[owner, 0] + offset % box_width
    row = lo[owner, 1] + offset // box_width
    a, b, c = pixel[owner, 0], pixel[owner, 1], pixel[owner, 2]
    px = col - a[:, 0]
    py = row - a[:, 1]
    w1 = (px * (c[:, 1] - a[:, 1]) - py * (c[:, 0] - a[:, 0])) / area[owner]
    w2 = ((b[:, 0] - a[:, 0]) * py - (b[:, 1] - a[:, 1]) * px) / area[owner]
    w0 = 1.0 - w1 - w2
    weights = np.stack([w0, w1, w2], axis=1)
    smallest = weights.min(axis=1)
    flat = row * width + col
    inside = smallest >= -INSIDE_EPSILON
    # Where triangles overlap, one of them (in practice the last) is kept.
    face_out[flat[inside]] = owner[inside]
    bary_out[flat[inside]] = np.clip(weights[inside], 0.0, 1.0)
    np.add.at(count_out, flat[smallest >= STRICT_EPSILON], 1)


def overlap_fraction(corner_uv: np.ndarray, resolution: int) -> float:
    """Fraction of covered texels (``resolution`` squared grid) lying inside two or more triangles.

    0 for a layout without overlapping charts; mirrored halves stacked on each other give ~0.5.
    """
    raster = rasterize_uv(corner_uv, resolution, resolution)
    covered = int((raster.count >= 1).sum())
    if covered == 0:
        return 0.0
    return float((raster.count >= 2).sum()) / covered
