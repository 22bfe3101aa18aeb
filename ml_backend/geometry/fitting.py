"""Fit weights + head pose of a persona to the 468 FaceMesh landmarks (numpy Levenberg-Marquardt).

Where TrackNet is not confident, a few damped Gauss-Newton steps refine its estimate.
Model (crop camera, ``ml_backend.model.camera``): the persona's landmark vertices
``X(w) = N + sum_k w_k D_k`` (template frame, meters) are posed as ``P = C R(e) X + t`` (C =
``BLENDER_TO_CAMERA``, R Blender 'XYZ' Euler, t camera-frame meters) and projected with the
crop intrinsics.  Residuals: projected minus FaceMesh crop pixels, plus a weight prior
``sqrt(lambda) (w - w_prior)``.  Weights stay in [0, 1] (projected steps); channels the
landmarks cannot see (gaze, tongue) are not fitted.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..formats.motion import euler_xyz_to_matrix
from ..model.camera import BLENDER_TO_CAMERA, CROP_SIZE, intrinsics, projection_jacobian

UNFITTED_PREFIXES = ("eyeLook", "tongueOut")
"""Channels invisible to the 468 FaceMesh points (the iris is not among them)."""
WEIGHT_PRIOR = 400.0
"""lambda of the weight prior, px^2 per unit weight^2.  A full expression moves dozens of
landmarks by several pixels (a cost change of ~1000 px^2), a persona/identity mismatch
shifts many by a pixel or two; 400 keeps real expressions and stops channels from soaking up
identity (measured on the astronaut: 30 saturated cheekPuff and noseNostrilDilate at 1)."""
MAX_ITERATIONS = 8
INITIAL_DAMPING = 1e-3
"""Levenberg-Marquardt damping relative to the diagonal of J^T J."""
ROTATION_STEP = 1e-6
"""Finite-difference step of the rotation Jacobian (radians)."""
CONVERGED_REL = 1e-5
"""Stop when the cost improves by less than this fraction."""
EYE_CORNERS = (33, 263)
"""Outer eye corners: the NME normaliser (inter-ocular distance)."""
INNER_LIPS = (13, 14)
"""The inner lips' middle points (upper, lower): the mouth's opening."""
OPENING_PAIRS = np.array(
    [
        # subject's left eye: upper lid margin / lower lid margin
        *zip((466, 388, 387, 386, 385, 384, 398), (249, 390, 373, 374, 380, 381, 382), strict=True),
        # subject's right eye
        *zip((246, 161, 160, 159, 158, 157, 173), (7, 163, 144, 145, 153, 154, 155), strict=True),
        # inner lips: upper / lower
        *zip(
            (191, 80, 81, 82, 13, 312, 311, 310, 415), (95, 88, 178, 87, 14, 317, 402, 318, 324), strict=True
        ),
    ]
)
"""Landmark pairs across the eyes' and the mouth's openings (MediaPipe indices)."""
BLINK_PAIRS = {"eyeBlinkLeft": OPENING_PAIRS[:7], "eyeBlinkRight": OPENING_PAIRS[7:14]}
"""The lid-margin pairs each blink closes."""
OPENING_WEIGHT = 64.0
"""Weight of each pair's gap residual (projected minus observed upper-to-lower offset) against
one landmark's position residual.  An opening is what eyeBlink, jawOpen and lipsPart mean,
and the detector sees it more reliably than where the lids or lips sit on the face: without
these terms the solve closed a real blink only to weight 0.2 (the persona's lid crease points
move with the lid, MediaPipe's do not); ``bench real`` and ``bench expressions`` measure it."""


@dataclass(frozen=True)
class FitModel:
    """The persona at the 468 landmark vertices: ``neutral (468, 3)``, ``deltas (K, 468, 3)`` m."""

    neutral: np.ndarray
    deltas: np.ndarray
    fitted: np.ndarray

    @functools.cached_property
    def vertex_major_deltas(self) -> np.ndarray:
        """``(468, 3, K)`` the deltas with the channels last (shape = neutral + this @ w)."""
        return np.ascontiguousarray(self.deltas.transpose(1, 2, 0))

    @functools.cached_property
    def vertex_major_fitted(self) -> np.ndarray:
        """``(468, 3, F)`` the fitted channels' deltas, channels last (batched Jacobians)."""
        return np.ascontiguousarray(self.deltas[self.fitted].transpose(1, 2, 0))

    def shape(self, weights: np.ndarray) -> np.ndarray:
        """``(468, 3)`` landmark vertices at ``weights (K,)``."""
        return self.neutral + self.vertex_major_deltas @ np.asarray(weights, np.float64)

    def with_closed_lids(self, names: Sequence[str]) -> FitModel:
        """This model with each eyeBlink shape moved so its upper lid margin lands on the lower
        one (ARKit's blink = 1 is a closed eye, whatever the neutral's lid opening)."""
        deltas = self.deltas.copy()
        for name, pairs in BLINK_PAIRS.items():
            if name in names:
                k = list(names).index(name)
                closed = self.neutral + deltas[k]
                deltas[k, pairs[:, 0]] -= closed[pairs[:, 0]] - closed[pairs[:, 1]]
        return FitModel(self.neutral, deltas, self.fitted)

    @classmethod
    def from_persona(
        cls, neutral: np.ndarray, blendshapes: np.ndarray, landmark_vertices: np.ndarray, names: Sequence[str]
    ) -> FitModel:
        """From a persona's (V, 3) neutral, (K, V, 3) absolute blendshapes and the 468 vertex ids."""
        n = np.asarray(neutral, np.float64)[landmark_vertices]
        d = np.asarray(blendshapes, np.float64)[:, landmark_vertices] - n[None]
        fitted = np.array([not name.startswith(UNFITTED_PREFIXES) for name in names])
        return cls(n, d, fitted)


@dataclass(frozen=True)
class Fit:
    """One frame's parameters: weights (K,), euler (3,) rad, translation (3,) m, final cost, NME."""

    weights: np.ndarray
    euler: np.ndarray
    translation: np.ndarray
    cost: float
    nme: float


def project_landmarks(
    model: FitModel, weights: np.ndarray, euler: np.ndarray, translation: np.ndarray
) -> np.ndarray:
    """Crop pixels ``(468, 2)`` of the model with these parameters."""
    x = model.shape(weights)
    p = x @ (BLENDER_TO_CAMERA @ euler_xyz_to_matrix(euler)).T + translation
    k = intrinsics(CROP_SIZE)
    return p[:, :2] / p[:, 2:3] * k[0, 0] + k[:2, 2]


def nme(predicted: np.ndarray, target: np.ndarray) -> float:
    """Mean landmark distance / inter-ocular (outer corner) distance, for (468, 2) pixel arrays."""
    iod = float(np.linalg.norm(target[EYE_CORNERS[0]] - target[EYE_CORNERS[1]]))
    return float(np.linalg.norm(predicted - target, axis=1).mean() / max(iod, 1e-6))


def _residual_and_jacobian(
    model: FitModel, w: np.ndarray, e: np.ndarray, t: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals ``(2V [+ 2P],)`` (projected minus target px, then the openings) and their
    Jacobian ``(rows, 6 + F)`` in (rotation, translation, the model's F fitted weights)."""
    kmat = intrinsics(CROP_SIZE)
    f, c = kmat[0, 0], kmat[:2, 2]
    x = model.shape(w)
    r = BLENDER_TO_CAMERA @ euler_xyz_to_matrix(e)
    p = x @ r.T + t
    z = p[:, 2:3]
    residual = (p[:, :2] / z * f + c - target).reshape(-1)
    dproj = projection_jacobian(p, kmat)  # (V, 2, 3)
    columns = []
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = ROTATION_STEP
        dr = (BLENDER_TO_CAMERA @ euler_xyz_to_matrix(e + step) - r) / ROTATION_STEP
        columns.append(np.einsum("vij,vj->vi", dproj, x @ dr.T).reshape(-1))
    for axis in range(3):
        columns.append(dproj[:, :, axis].reshape(-1))
    pose_jac = np.stack(columns, axis=1)  # (2V, 6)
    rotated = np.matmul(r, model.vertex_major_fitted)  # (V, 3, F)
    dw = np.matmul(dproj, rotated).reshape(len(p) * 2, -1)
    jac = np.concatenate([pose_jac, dw], axis=1)
    return with_openings(residual, jac) if model.fitted.any() else (residual, jac)


def with_openings(residual: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Append the gap residuals of :data:`OPENING_PAIRS` (weighted by :data:`OPENING_WEIGHT`) to
    the ``(2V,)`` position residuals and their ``(2V, P)`` Jacobian (V = 468 landmarks).  Only
    fits with free weights use them: a rigid fit (the lift's pose refit, which training mirrors
    in torch) stays a plain landmark fit."""
    per_point = residual.reshape(-1, 2)
    rows = jac.reshape(-1, 2, jac.shape[1])
    upper, lower = OPENING_PAIRS[:, 0], OPENING_PAIRS[:, 1]
    scale = np.sqrt(OPENING_WEIGHT)
    gap = scale * (per_point[upper] - per_point[lower]).reshape(-1)
    gap_jac = scale * (rows[upper] - rows[lower]).reshape(-1, jac.shape[1])
    return np.concatenate([residual, gap]), np.concatenate([jac, gap_jac])


def fit_frame(
    model: FitModel,
    target_px: np.ndarray,
    weights: np.ndarray,
    euler: np.ndarray,
    translation: np.ndarray,
    weight_prior: np.ndarray | None = None,
    iterations: int = MAX_ITERATIONS,
    prior_strength: float | np.ndarray | None = None,
) -> Fit:
    """Refine one frame from an initial estimate; returns the fitted parameters.

    Args:
        model: :class:`FitModel` of the persona.
        target_px: (468, 2) FaceMesh crop landmarks.
        weights, euler, translation: initial (K,), (3,) rad, (3,) camera-frame m.
        weight_prior: (K,) the prior mean of the weights (default: the initial weights).
        prior_strength: lambda, one value or one per channel (K,) (default :data:`WEIGHT_PRIOR`).
    """
    strength = WEIGHT_PRIOR if prior_strength is None else prior_strength
    strength = np.broadcast_to(np.asarray(strength, np.float64), (len(model.fitted),))[model.fitted]
    free = model.fitted
    w = np.clip(np.asarray(weights, np.float64), 0.0, 1.0)
    e = np.asarray(euler, np.float64).copy()
    t = np.asarray(translation, np.float64).copy()
    prior = w.copy() if weight_prior is None else np.clip(np.asarray(weight_prior, np.float64), 0.0, 1.0)
    sqrt_lambda = np.sqrt(strength)

    def cost_of(res: np.ndarray, w_now: np.ndarray) -> float:
        return float(res @ res + np.sum(strength * (w_now[free] - prior[free]) ** 2))

    residual, jac = _residual_and_jacobian(model, w, e, t, target_px)
    cost = cost_of(residual, w)
    damping = INITIAL_DAMPING
    for _ in range(iterations):
        prior_res = sqrt_lambda * (w[free] - prior[free])
        jtj = jac.T @ jac
        jtj[6:, 6:] += np.diag(strength)
        grad = jac.T @ residual
        grad[6:] += sqrt_lambda * prior_res
        improved = False
        for _attempt in range(4):
            lhs = jtj + damping * np.diag(np.diag(jtj) + 1e-9)
            step = np.linalg.solve(lhs, -grad)
            e_new, t_new = e + step[:3], t + step[3:6]
            w_new = w.copy()
            w_new[free] = np.clip(w[free] + step[6:], 0.0, 1.0)
            if t_new[2] <= 0.1:
                damping *= 10.0
                continue
            res_new, jac_new = _residual_and_jacobian(model, w_new, e_new, t_new, target_px)
            new_cost = cost_of(res_new, w_new)
            if new_cost < cost:
                gain = (cost - new_cost) / max(cost, 1e-12)
                w, e, t, residual, jac, cost = w_new, e_new, t_new, res_new, jac_new, new_cost
                damping = max(damping / 3.0, 1e-7)
                improved = True
                break
            damping *= 10.0
        if not improved or gain < CONVERGED_REL:
            break
    predicted = residual[: target_px.size].reshape(-1, 2) + target_px
    return Fit(w, e, t, cost, nme(predicted, target_px))


def refit_rigid(
    points_m: np.ndarray, euler: np.ndarray, translation: np.ndarray, target_px: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid pose per frame of fixed landmark points (F, 468, 3) to crop landmarks (F, 468, 2).

    :func:`fit_frame` with no free weights, from the starting poses (F, 3) rad / (F, 3) m;
    returns the refitted (euler, translation).  The ``PoseRefit`` of
    ``ml_backend.geometry.landmark_lift`` at run time.
    """
    no_weights = np.zeros(0)
    eulers, translations = [], []
    for f in range(len(points_m)):
        model = FitModel(
            np.asarray(points_m[f], np.float64), np.zeros((0, *np.shape(points_m[f]))), no_weights > 0
        )
        fit = fit_frame(model, np.asarray(target_px[f], np.float64), no_weights, euler[f], translation[f])
        eulers.append(fit.euler)
        translations.append(fit.translation)
    return np.stack(eulers), np.stack(translations)


def neutral_residual(
    model: FitModel, targets_px: np.ndarray, euler: np.ndarray, translation: np.ndarray
) -> np.ndarray:
    """The landmarks' mean offset from the model's neutral, ``(468, 3)`` m in the template frame.

    Each frame of ``targets_px (F, 468, 2)`` (crop px) is fitted rigidly with every weight at
    zero, from its pose ``euler (F, 3)`` rad / ``translation (F, 3)`` m; its residual (target
    minus projection) is lifted into the camera frame at each landmark's depth (z unchanged) and
    rotated back into the template frame.  Added to ``model.neutral`` it makes those frames'
    landmarks the model's neutral."""
    rigid = FitModel(model.neutral, np.zeros((0, *model.neutral.shape)), np.zeros(0, bool))
    focal = intrinsics(CROP_SIZE)[0, 0]
    offsets = []
    for target, e0, t0 in zip(targets_px, euler, translation, strict=True):
        fit = fit_frame(rigid, np.asarray(target, np.float64), np.zeros(0), e0, t0)
        rotation = BLENDER_TO_CAMERA @ euler_xyz_to_matrix(fit.euler)
        depth = (model.neutral @ rotation.T + fit.translation)[:, 2:3]
        residual = target - project_landmarks(rigid, np.zeros(0), fit.euler, fit.translation)
        camera = np.hstack([residual * depth / focal, np.zeros((len(depth), 1))])
        offsets.append(camera @ rotation)
    return np.mean(offsets, axis=0)
