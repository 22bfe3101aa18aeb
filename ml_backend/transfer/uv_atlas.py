"""A new UV atlas for a mesh with xatlas: charts cut, parametrised and packed for a texture size.

:func:`generate_atlas` works on numpy copies only, so it runs in a worker thread while Blender
stays responsive (``facepersona_addon/transfer/jobs.py``).  xatlas has no progress hook or
cancel in its Python binding: progress is reported before and after the call, and ``cancel``
is honoured before it starts and when it returns (the result is then discarded).

Output UVs are per triangle corner, ``(F, 3, 2)`` float32 in [0, 1], Blender convention; each
input triangle keeps its index.  :func:`check_existing_uv` decides whether a mesh's own UV
layer can carry a transferred texture (inside [0, 1], no overlapping charts).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from ..errors import InputError, MissingDependencyError
from ..progress import ProgressCallback, check_cancel, null_progress
from .mesh_checks import check_triangles, require_manifold
from .raster import check_corner_uv, overlap_fraction

DEFAULT_RESOLUTION = 1024
"""Texture side (texels) the charts are packed for."""
DEFAULT_PADDING_PX = 4
"""Gap between charts in texels of the requested resolution (bilinear sampling and mip margin)."""
MIN_RESOLUTION = 16
MAX_RESOLUTION = 16384
OVERLAP_TOLERANCE = 0.001
"""An existing UV layout may have at most this fraction (0.1 %) of its texels under two charts."""
OVERLAP_CHECK_RESOLUTION = 512
"""Grid the overlap of an existing UV layer is measured on."""
UV_RANGE_TOLERANCE = 1e-4
"""UVs may leave [0, 1] by this much (exporter rounding)."""


@dataclass(frozen=True)
class Atlas:
    """An xatlas result: ``corner_uv (F, 3, 2)`` float32 in [0, 1]; ``chart_count``; ``utilization``
    (fraction of the atlas covered by charts); ``width``/``height`` the atlas size xatlas chose (texels)."""

    corner_uv: np.ndarray
    chart_count: int
    utilization: float
    width: int
    height: int


def _xatlas() -> ModuleType:
    try:
        import xatlas
    except ImportError as error:
        raise MissingDependencyError(
            "xatlas is not installed, so no UV atlas can be made; install it (pip install xatlas) or "
            "unwrap the mesh yourself (UV > Smart UV Project) and pick that layer."
        ) from error
    return xatlas


def generate_atlas(
    vertices: np.ndarray,
    triangles: np.ndarray,
    resolution: int = DEFAULT_RESOLUTION,
    padding_px: int = DEFAULT_PADDING_PX,
    mesh_name: str = "mesh",
    progress: ProgressCallback = null_progress,
    cancel: threading.Event | None = None,
) -> Atlas:
    """Unwrap and pack ``vertices (V, 3)`` (meters) / ``triangles (F, 3)`` for a square texture.

    Raises :class:`InputError` for non-manifold meshes, bad sizes or when xatlas returns a
    layout that does not keep the input triangles; :class:`CancelledError` when cancelled.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float32)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.isfinite(vertices).all():
        raise InputError(
            f"vertices must be a finite (V, 3) array, got {vertices.shape}; the mesh data is damaged."
        )
    triangles = check_triangles(triangles, len(vertices))
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise InputError(
            f"texture size {resolution} is outside [{MIN_RESOLUTION}, {MAX_RESOLUTION}]; pick e.g. 1024."
        )
    if padding_px < 0 or padding_px * 4 >= resolution:
        raise InputError(f"padding {padding_px} px does not fit a {resolution} px texture; use 2 to 8 px.")
    require_manifold(triangles, mesh_name)
    xatlas = _xatlas()
    check_cancel(cancel)
    progress(0.05, f"unwrapping {len(triangles)} triangles with xatlas")
    atlas = xatlas.Atlas()
    atlas.add_mesh(vertices, np.ascontiguousarray(triangles, dtype=np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = int(resolution)
    pack.padding = int(padding_px)
    pack.bilinear = True
    atlas.generate(xatlas.ChartOptions(), pack)
    check_cancel(cancel)
    if atlas.atlas_count != 1:
        raise InputError(
            f"xatlas split the charts over {atlas.atlas_count} atlases; raise the texture size or lower the padding."
        )
    vmapping, new_triangles, uv = atlas[0]
    if len(new_triangles) != len(triangles) or not np.array_equal(vmapping[new_triangles], triangles):
        raise InputError(
            f"xatlas dropped or reordered triangles of {mesh_name!r} (degenerate faces?); "
            "run Mesh > Clean Up > Degenerate Dissolve and try again."
        )
    corner_uv = np.asarray(uv, dtype=np.float32)[new_triangles]
    progress(1.0, f"{atlas.chart_count} charts packed")
    return Atlas(
        corner_uv=np.clip(corner_uv, 0.0, 1.0),
        chart_count=int(atlas.chart_count),
        utilization=float(atlas.utilization),
        width=int(atlas.width),
        height=int(atlas.height),
    )


def check_existing_uv(corner_uv: np.ndarray, layer_name: str) -> float:
    """Raise :class:`InputError` unless ``corner_uv (F, 3, 2)`` can carry one texture; returns its overlap fraction.

    It must lie in [0, 1] (no UDIM tiles or wrapping) and its charts must not overlap by more
    than :data:`OVERLAP_TOLERANCE` of the covered texels (mirrored or stacked charts would get
    one texel for two places of the face).
    """
    corner_uv = check_corner_uv(corner_uv)
    low, high = float(corner_uv.min()), float(corner_uv.max())
    if low < -UV_RANGE_TOLERANCE or high > 1 + UV_RANGE_TOLERANCE:
        raise InputError(
            f"UV layer {layer_name!r} leaves the [0, 1] square (range {low:.3f}..{high:.3f}); a transferred "
            "texture needs one tile: choose 'New UV Atlas' to make a layer with xatlas."
        )
    overlap = overlap_fraction(corner_uv, OVERLAP_CHECK_RESOLUTION)
    if overlap > OVERLAP_TOLERANCE:
        raise InputError(
            f"UV layer {layer_name!r} has overlapping charts ({overlap * 100:.1f}% of its texels lie under two "
            "or more faces, e.g. mirrored halves); choose 'New UV Atlas' to make a non-overlapping layer with xatlas."
        )
    return overlap
