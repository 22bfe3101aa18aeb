"""Non-differentiable z-buffer: the id of the visible triangle at every pixel.

Conventions (docs/architecture.md, docs/renderer.md):

* pixel ``(row, col)`` has its center at ``(col + 0.5, row + 0.5)`` in pixel coordinates
  (origin top-left, x right, y down);
* vertex positions are snapped to ``1 / SUBPIXEL_STEPS`` of a pixel before coverage is
  tested (like GPU rasterizers), which makes the edge functions exact in float64, so the
  numba rasterizer and the numpy reference agree bit for bit;
* coverage follows the top-left fill rule, so a pixel center on an edge shared by two
  triangles belongs to exactly one of them;
* depth test on interpolated ``1 / z`` (linear in screen space); the nearer triangle wins,
  and on an exact tie the smaller triangle id wins (both implementations visit triangles in
  increasing id order and replace only on strictly nearer);
* triangles of either winding are drawn (no back-face culling); triangles with a vertex
  closer than ``NEAR_Z_M`` to the camera plane, or with zero area, are skipped.

``rasterize`` is the fast numba version (serial by default, or parallel over batch items and
bands of rows, see ``DEFAULT_RASTER_THREADS``);
``rasterize_reference`` is a slow numpy version kept for tests.
"""

from __future__ import annotations

import numba
import numpy as np

from ..errors import InputError

SUBPIXEL_STEPS = 256
"""Vertex positions are snapped to multiples of 1/256 px (8 sub-pixel bits)."""

NEAR_Z_M = 1e-3
"""Triangles with a vertex nearer than this (camera z, meters) are not drawn."""

DEFAULT_RASTER_THREADS = 1
"""Serial by default: on a busy 2-core CPU the 2-thread kernel was ~2x faster when the
box was idle but slower than serial whenever other jobs held the cores (facepersona bench render),
and the z-buffer is a small part of a training step.  Pass ``threads`` to opt in."""

BACKGROUND_ID = -1
"""Triangle id stored where no triangle covers the pixel center."""

_MAX_COORD_PX = 1 << 14
"""Screen coordinates are clamped to +-this before snapping (keeps edge functions exact)."""


def _check_inputs(screen: np.ndarray, faces: np.ndarray, height: int, width: int) -> None:
    if screen.ndim != 3 or screen.shape[2] != 3:
        raise InputError(
            f"rasterize: screen vertices must be (B, V, 3) = (x px, y px, z m), got {screen.shape}; "
            "project camera-frame vertices first"
        )
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"rasterize: faces must be (F, 3) vertex indices, got {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= screen.shape[1]):
        raise InputError(
            f"rasterize: face indices must lie in [0, {screen.shape[1]}), got "
            f"[{faces.min()}, {faces.max()}]; pass the faces of this mesh"
        )
    if height <= 0 or width <= 0:
        raise InputError(f"rasterize: image size must be positive, got {height}x{width}")
    if not np.isfinite(screen).all():
        raise InputError("rasterize: screen vertices contain NaN or inf; check the pose and projection")


def _inverse_depth(depth_m: np.ndarray) -> np.ndarray:
    """1 / z per vertex, or -1 for vertices nearer than ``NEAR_Z_M`` (their triangles are skipped)."""
    safe = np.where(depth_m >= NEAR_Z_M, depth_m, 1.0)
    return np.ascontiguousarray(np.where(depth_m >= NEAR_Z_M, 1.0 / safe, -1.0))


def _snap(values: np.ndarray) -> np.ndarray:
    clamped = np.clip(values, -_MAX_COORD_PX, _MAX_COORD_PX)
    return np.round(clamped * SUBPIXEL_STEPS) / SUBPIXEL_STEPS


@numba.njit(cache=True, inline="always")
def _edge(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> float:
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@numba.njit(cache=True, inline="always")
def _is_top_left(ax: float, ay: float, bx: float, by: float) -> bool:
    # Positive orientation (interior where all edge functions > 0) with y down:
    # a top edge is horizontal running +x, a left edge runs -y.
    dy = by - ay
    return (dy == 0.0 and bx - ax > 0.0) or dy < 0.0


@numba.njit(cache=True)
def _fill_band(
    snapped: np.ndarray,
    inv_depth: np.ndarray,
    faces: np.ndarray,
    b: int,
    band_row0: int,
    band_row1: int,
    width: int,
    ids: np.ndarray,
    inv_z: np.ndarray,
) -> None:
    """Z-buffer rows ``band_row0..band_row1`` (inclusive) of batch item ``b`` over all triangles."""
    for f in range(faces.shape[0]):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, y0 = snapped[b, i0, 0], snapped[b, i0, 1]
        x1, y1 = snapped[b, i1, 0], snapped[b, i1, 1]
        x2, y2 = snapped[b, i2, 0], snapped[b, i2, 1]
        row0 = max(int(np.ceil(min(y0, y1, y2) - 0.5)), band_row0)
        row1 = min(int(np.floor(max(y0, y1, y2) - 0.5)), band_row1)
        if row0 > row1:
            continue
        col0 = max(int(np.ceil(min(x0, x1, x2) - 0.5)), 0)
        col1 = min(int(np.floor(max(x0, x1, x2) - 0.5)), width - 1)
        if col0 > col1:
            continue
        iz0, iz1, iz2 = inv_depth[b, i0], inv_depth[b, i1], inv_depth[b, i2]
        if min(iz0, iz1, iz2) < 0.0:  # a vertex nearer than NEAR_Z_M
            continue
        area = _edge(x0, y0, x1, y1, x2, y2)
        if area == 0.0:
            continue
        if area < 0.0:  # make the orientation positive
            x1, y1, iz1, x2, y2, iz2 = x2, y2, iz2, x1, y1, iz1
            area = -area
        tl0 = _is_top_left(x1, y1, x2, y2)
        tl1 = _is_top_left(x2, y2, x0, y0)
        tl2 = _is_top_left(x0, y0, x1, y1)
        # Edge functions step by -(b.y - a.y) per column; all values are exact (snapped inputs).
        step0, step1, step2 = y1 - y2, y2 - y0, y0 - y1
        for row in range(row0, row1 + 1):
            py = row + 0.5
            px = col0 + 0.5
            e0 = _edge(x1, y1, x2, y2, px, py)
            e1 = _edge(x2, y2, x0, y0, px, py)
            e2 = _edge(x0, y0, x1, y1, px, py)
            for col in range(col0, col1 + 1):
                if (
                    (e0 > 0.0 or (e0 == 0.0 and tl0))
                    and (e1 > 0.0 or (e1 == 0.0 and tl1))
                    and (e2 > 0.0 or (e2 == 0.0 and tl2))
                ):
                    iz = (e0 * iz0 + e1 * iz1 + e2 * iz2) / area
                    if iz > inv_z[b, row, col]:
                        inv_z[b, row, col] = iz
                        ids[b, row, col] = f
                e0 += step0
                e1 += step1
                e2 += step2


@numba.njit(cache=True)
def _fill_serial(snapped: np.ndarray, inv_depth: np.ndarray, faces: np.ndarray, height: int, width: int):
    ids = np.full((snapped.shape[0], height, width), BACKGROUND_ID, dtype=np.int32)
    inv_z = np.zeros((snapped.shape[0], height, width))
    for b in range(snapped.shape[0]):
        _fill_band(snapped, inv_depth, faces, b, 0, height - 1, width, ids, inv_z)
    return ids, inv_z


@numba.njit(cache=True, parallel=True)
def _fill_parallel(
    snapped: np.ndarray, inv_depth: np.ndarray, faces: np.ndarray, height: int, width: int, n_bands: int
):
    n_batch = snapped.shape[0]
    ids = np.full((n_batch, height, width), BACKGROUND_ID, dtype=np.int32)
    inv_z = np.zeros((n_batch, height, width))
    band_rows = (height + n_bands - 1) // n_bands
    for job in numba.prange(n_batch * n_bands):  # bands of one item never share pixels
        b = job // n_bands
        band_row0 = (job - b * n_bands) * band_rows
        _fill_band(
            snapped, inv_depth, faces, b, band_row0, min(band_row0 + band_rows, height) - 1, width, ids, inv_z
        )
    return ids, inv_z


def rasterize(
    screen: np.ndarray, faces: np.ndarray, height: int, width: int, *, threads: int = DEFAULT_RASTER_THREADS
) -> tuple[np.ndarray, np.ndarray]:
    """Visible triangle per pixel (numba; with ``threads > 1`` parallel over batch items and row bands).

    Args:
        screen: (B, V, 3) float: x, y in pixels (origin top-left, y down) and camera-frame
            depth z in meters (> 0 in front of the camera).
        faces: (F, 3) int vertex indices.
        height, width: image size in pixels.
        threads: numba threads; 1 runs a serial kernel that never starts numba's thread pool.

    Returns:
        ids: (B, H, W) int32 triangle index, ``BACKGROUND_ID`` (-1) where empty.
        depth: (B, H, W) float64 camera z in meters (``inf`` where empty).
    """
    screen = np.ascontiguousarray(screen, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    _check_inputs(screen, faces, height, width)
    snapped, depth = _snap(screen[..., :2]), _inverse_depth(screen[..., 2])
    if threads <= 1:
        ids, inv_z = _fill_serial(snapped, depth, faces, height, width)
    else:
        previous = numba.get_num_threads()
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        try:
            n_bands = max(1, -(-numba.get_num_threads() // screen.shape[0]))  # >= one job per thread
            ids, inv_z = _fill_parallel(snapped, depth, faces, height, width, n_bands)
        finally:
            numba.set_num_threads(previous)
    return ids, _depth_from_inverse(inv_z)


@numba.njit(cache=True)
def _depth_from_inverse(inv_z: np.ndarray) -> np.ndarray:
    flat = inv_z.reshape(-1)
    depth = np.empty_like(flat)
    for i in range(flat.shape[0]):
        depth[i] = 1.0 / flat[i] if flat[i] > 0.0 else np.inf
    return depth.reshape(inv_z.shape)


def rasterize_reference(
    screen: np.ndarray, faces: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """Slow numpy z-buffer with the same rules as :func:`rasterize` (for tests).

    Loops over batch items and triangles in Python and vectorizes over the pixels of each
    triangle's bounding box.  Same arguments and returns as :func:`rasterize`.
    """
    screen = np.asarray(screen, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    _check_inputs(screen, faces, height, width)
    snapped = _snap(screen[..., :2])
    inverse = _inverse_depth(screen[..., 2])
    n_batch = screen.shape[0]
    ids = np.full((n_batch, height, width), BACKGROUND_ID, dtype=np.int32)
    inv_z = np.zeros((n_batch, height, width))
    for b in range(n_batch):
        for f, (i0, i1, i2) in enumerate(faces):
            (x0, y0), (x1, y1), (x2, y2) = snapped[b, i0], snapped[b, i1], snapped[b, i2]
            iz0, iz1, iz2 = inverse[b, i0], inverse[b, i1], inverse[b, i2]
            area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
            if area < 0.0:
                x1, y1, iz1, x2, y2, iz2 = x2, y2, iz2, x1, y1, iz1
                area = -area
            if area == 0.0 or min(iz0, iz1, iz2) < 0.0:
                continue
            col0 = max(int(np.ceil(min(x0, x1, x2) - 0.5)), 0)
            col1 = min(int(np.floor(max(x0, x1, x2) - 0.5)), width - 1)
            row0 = max(int(np.ceil(min(y0, y1, y2) - 0.5)), 0)
            row1 = min(int(np.floor(max(y0, y1, y2) - 0.5)), height - 1)
            if col0 > col1 or row0 > row1:
                continue
            py, px = np.mgrid[row0 : row1 + 1, col0 : col1 + 1] + 0.5
            inside = np.ones(px.shape, dtype=bool)
            edges = []
            for (ax, ay), (bx, by) in (((x1, y1), (x2, y2)), ((x2, y2), (x0, y0)), ((x0, y0), (x1, y1))):
                e = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
                top_left = (by - ay == 0.0 and bx - ax > 0.0) or by - ay < 0.0
                inside &= (e > 0.0) | ((e == 0.0) & top_left)
                edges.append(e)
            iz = (edges[0] * iz0 + edges[1] * iz1 + edges[2] * iz2) / area
            window_z = inv_z[b, row0 : row1 + 1, col0 : col1 + 1]
            window_ids = ids[b, row0 : row1 + 1, col0 : col1 + 1]
            nearer = inside & (iz > window_z)
            window_z[nearer] = iz[nearer]
            window_ids[nearer] = f
    with np.errstate(divide="ignore"):
        return ids, np.where(ids >= 0, 1.0 / inv_z, np.inf)
