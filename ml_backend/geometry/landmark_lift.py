"""Multi-view lift of 2D landmark residuals to a per-vertex 3D identity offset (numpy).

Why: trained from zero-initialised heads on frame-averaged image features, ModelNet's identity
correction Delta_0^S stays at a shared bias (per-identity part 0.03 mm RMS against 1.6 mm
true, correlation 0; docs/experiments.md, 2026-12-14).  The identity signal is in the
landmarks: after a rigid pose refit the template still misses them by ~1.3 px where the true
shape fits to 0.07 px.
The template's first 468 vertices are the MediaPipe landmarks, so the residuals of N frames seen
from different head poses triangulate an offset for each of them.  Spread over the UV map, the
lift is added to D_S's Delta_0^S output (``NetDims.landmark_lift``; ``ml_backend.train.lift`` in
training, ``ml_backend.personalize.feedforward`` at run time), and D_S learns the residual; the losses are
unchanged and nothing but the 2D landmarks enters (still self-supervised).  FaceMesh's landmarks
need a calibration first (``ml_backend.geometry.lift_calibration``).

Model, per frame f and vertex v: camera point ``P = A_f (x_fv + d_v) + t_f`` with
``A_f = BLENDER_TO_CAMERA R(e_f)``; pixel ``pi(P)``.  Linearised at d = 0 the residual
``r_fv = target_fv - pi(A_f x_fv + t_f)`` is ``J_fv d_v`` with ``J_fv = dpi/dP A_f`` (2 x 3).
The lift is the ridge least-squares solution over the frames,
``d_v = (sum_f J^T J + lambda I)^-1 sum_f J^T r``: a single view only pins the offset across
its viewing ray, and the ridge keeps the unseen depth component at zero.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from ..errors import InputError
from ..formats.motion import euler_xyz_to_matrix
from ..model.camera import BLENDER_TO_CAMERA, project, projection_jacobian
from ..model.uvmap import uv_to_pixel

LIFT_RIDGE = 0.1
"""lambda as a fraction of one frame's mean J^T J diagonal: the offset along a direction seen by
under ~1/10 of a frame's worth of parallax is shrunk to zero (a frontal-only set of frames
lifts no depth).  Measured on held-out synthetic identities (``bench/probe_lift.py`` at 7f0c462, in
git history)."""
LIFT_MAX_M = 0.02
"""Lifted offsets are clipped to this length (m): a landmark off by a detection failure must
not become a 2 cm bump.  Synthetic identities differ from the template by ~2 mm RMS."""


LIFT_SPREAD_TEXELS = 3.0
"""Gaussian radius (texels of the 128 px UV map) that spreads the landmark offsets over UV
space; neighbouring MediaPipe landmarks lie ~5 texels apart there.  Held-out neutral error
after the lift (12 identities x 8 frames): 0.965 / 0.953 / 0.944 / 0.957 mm at 1.5 / 2 / 3 / 4."""
LIFT_ITERATIONS = 2
"""Refit the pose to the lifted shape and lift the remaining residual again this many times in
all: the first refit of the bare template absorbs part of the identity into the pose.  Held-out
neutral error 0.944 / 0.899 / 0.893 mm after 1 / 2 / 3 rounds."""


def camera_rotations(euler_rad: np.ndarray) -> np.ndarray:
    """(F, 3) Blender 'XYZ' Euler angles -> (F, 3, 3) ``BLENDER_TO_CAMERA R(e)``."""
    return BLENDER_TO_CAMERA @ euler_xyz_to_matrix(np.asarray(euler_rad, np.float64))


def lift_offsets(
    points_m: np.ndarray,
    euler_rad: np.ndarray,
    translation_m: np.ndarray,
    target_px: np.ndarray,
    k: np.ndarray,
    ridge: float = LIFT_RIDGE,
) -> np.ndarray:
    """Triangulate per-vertex 3D offsets from N frames' landmark residuals.

    Args:
        points_m: (F, V, 3) unposed model points per frame (template + expression), Blender
            frame, meters: the shape whose misfit is lifted.
        euler_rad: (F, 3) head rotation per frame (``ml_backend.formats.motion.euler_xyz_to_matrix``).
        translation_m: (F, 3) camera-frame translation, meters.
        target_px: (F, V, 2) target landmark pixels of the same vertices.
        k: (3, 3) pinhole intrinsics of the pixel frame.
        ridge: see :data:`LIFT_RIDGE`.

    Returns:
        (V, 3) offsets d in the model (Blender) frame, meters (one linearised step).
    """
    points = np.asarray(points_m, np.float64)
    target = np.asarray(target_px, np.float64)
    frames = points.shape[0]
    if (
        points.ndim != 3
        or points.shape[-1] != 3
        or target.shape != (*points.shape[:2], 2)
        or np.shape(euler_rad) != (frames, 3)
        or np.shape(translation_m) != (frames, 3)
        or frames < 1
    ):
        raise InputError(
            f"lift_offsets: need points (F, V, 3), targets (F, V, 2), euler and translation (F, 3) with "
            f"F >= 1; got {points.shape}, {target.shape}, {np.shape(euler_rad)}, {np.shape(translation_m)}"
        )
    if not (np.isfinite(points).all() and np.isfinite(target).all()):
        raise InputError("lift_offsets: points or target landmarks hold NaN/inf; drop those frames first")
    rot = camera_rotations(euler_rad)  # (F, 3, 3)
    cam = np.einsum("fij,fvj->fvi", rot, points) + np.asarray(translation_m, np.float64)[:, None]
    z = cam[..., 2]
    if (z <= 0).any():
        raise InputError("lift_offsets: a landmark lies behind the camera; check the pose of those frames")
    residual = target - project(cam, k)  # (F, V, 2)
    jac = np.einsum("fvij,fjk->fvik", projection_jacobian(cam, k), rot)  # (F, V, 2, 3)
    normal = np.einsum("fvij,fvik->vjk", jac, jac)  # (V, 3, 3)
    rhs = np.einsum("fvij,fvi->vj", jac, residual)  # (V, 3)
    scale = np.trace(normal, axis1=1, axis2=2).mean() / (3.0 * frames)
    return np.linalg.solve(normal + ridge * scale * np.eye(3), rhs[..., None])[..., 0]


PoseRefit = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""``refit(points (F, L, 3), euler (F, 3), translation (F, 3), target (F, L, 2)) -> (euler, translation)``:
the rigid pose per frame that best reprojects fixed points onto the targets."""


def lift_identity(
    points_m: np.ndarray,
    euler_rad: np.ndarray,
    translation_m: np.ndarray,
    target_px: np.ndarray,
    k: np.ndarray,
    refit: PoseRefit,
    iterations: int = LIFT_ITERATIONS,
) -> np.ndarray:
    """One person's identity offset at the landmark vertices from N frames.

    Alternates a rigid pose refit of the lifted shape with :func:`lift_offsets` of what is
    left, :data:`LIFT_ITERATIONS` times, starting from the given poses.

    Args:
        points_m: (F, L, 3) unposed template landmark vertices with each frame's expression, m.
        euler_rad, translation_m: (F, 3) starting poses (TrackNet's).
        target_px: (F, L, 2) the frames' landmarks, pixels of intrinsics ``k`` (3, 3).
        refit: the pose refit (:data:`PoseRefit`; torch in training, numpy at run time).

    Returns:
        (L, 3) offsets, meters, Blender frame, each at most :data:`LIFT_MAX_M` long.
    """
    points = np.asarray(points_m, np.float64)
    euler = np.asarray(euler_rad, np.float64)
    translation = np.asarray(translation_m, np.float64)
    offsets = np.zeros(points.shape[1:])
    for _ in range(iterations):
        lifted = points + offsets[None]
        euler, translation = refit(lifted, euler, translation, target_px)
        offsets = offsets + lift_offsets(lifted, euler, translation, target_px, k)
    length = np.linalg.norm(offsets, axis=1, keepdims=True)
    return offsets * np.minimum(1.0, LIFT_MAX_M / np.maximum(length, 1e-12))


def uv_spread_matrix(
    landmark_uv: np.ndarray, size: int, spread_texels: float = LIFT_SPREAD_TEXELS
) -> np.ndarray:
    """(size * size, L) float32 normalised Gaussian weights from L landmark uvs to the texels.

    ``matrix @ values (L, C)`` is a smooth (Shepard) interpolation of per-landmark values over
    the UV map (texel rows top to bottom, ``ml_backend.model.uvmap`` conventions).  Cached (read-only
    result): every personalize call and training run asks for the same matrix (~30 MB, ~0.2 s).
    """
    uv = np.ascontiguousarray(landmark_uv, np.float64)
    return _spread_matrix(uv.tobytes(), uv.shape, int(size), float(spread_texels))


@functools.lru_cache(maxsize=4)
def _spread_matrix(uv_bytes: bytes, shape: tuple[int, ...], size: int, spread_texels: float) -> np.ndarray:
    landmark_uv = np.frombuffer(uv_bytes, np.float64).reshape(shape)
    pixel = uv_to_pixel(landmark_uv, size, size)  # (L, 2) col, row
    cols, rows = np.meshgrid(np.arange(size, dtype=np.float64), np.arange(size, dtype=np.float64))
    texels = np.stack([cols.ravel(), rows.ravel()], axis=1)
    dist2 = ((texels[:, None, :] - pixel[None]) ** 2).sum(-1)
    weights = np.exp(-0.5 * (dist2 - dist2.min(1, keepdims=True)) / spread_texels**2)
    matrix = (weights / weights.sum(1, keepdims=True)).astype(np.float32)
    matrix.flags.writeable = False
    return matrix


def lift_to_uv(offsets_m: np.ndarray, spread: np.ndarray) -> np.ndarray:
    """(L, 3) per-landmark offsets -> (3, U, U) UV map via :func:`uv_spread_matrix`'s matrix."""
    size = math.isqrt(spread.shape[0])
    if spread.shape[1] != offsets_m.shape[0] or size * size != spread.shape[0]:
        raise InputError(
            f"lift_to_uv: {offsets_m.shape[0]} offsets do not match a spread matrix of shape {spread.shape}"
        )
    return (spread @ np.asarray(offsets_m, np.float32)).T.reshape(3, size, size)
