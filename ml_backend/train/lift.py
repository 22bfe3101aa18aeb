"""The landmark lift (``ml_backend.geometry.landmark_lift``) for batches of training identities (torch side).

For each identity of a batch: the template with TrackNet's expression weights is rigidly
refitted to each frame's target landmarks (``ml_backend.train.pose_refit``), the remaining
landmark residuals of its N frames are triangulated into per-vertex offsets, and those are
spread over the UV map.  No gradient flows through the lift: it is an input of Delta_0^S
(``NetDims.landmark_lift``), computed from the 2D landmarks alone.
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import InputError
from ..geometry.landmark_lift import lift_identity, uv_spread_matrix
from ..geometry.lift_calibration import LiftCalibration
from ..template import Template
from .pose_refit import refit_pose


class LandmarkLift:
    """Lift of B identities' frames to (B, 3, U, U) UV offset maps (meters, Blender frame).

    Args:
        template: the prior.
        landmark_idx: (L,) template vertex ids of the target landmarks.
        k: (3, 3) intrinsics of the landmark pixel frame.
        uv_size: side of the UV maps.
    """

    def __init__(self, template: Template, landmark_idx: torch.Tensor, k: torch.Tensor, uv_size: int) -> None:
        idx = landmark_idx.cpu().numpy()
        self.idx = landmark_idx.cpu()
        self.neutral = torch.as_tensor(template.neutral[idx], dtype=torch.float64)
        self.deltas = torch.as_tensor(template.deltas[:, idx], dtype=torch.float64)
        self.k = k.detach().cpu().double()
        self.spread = torch.from_numpy(uv_spread_matrix(template.uv[idx], uv_size).copy())
        self.uv_size = uv_size

    def expression_points(self, weights: torch.Tensor) -> torch.Tensor:
        """(F, L, 3) float64 landmark vertices of the template with expression ``weights (F, K)``."""
        return self.neutral + torch.einsum("fk,kvc->fvc", weights.detach().cpu().double(), self.deltas)

    def refit(
        self, points: np.ndarray, euler: np.ndarray, shift: np.ndarray, target: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:data:`ml_backend.geometry.landmark_lift.PoseRefit` with the training's batched torch LM."""
        fit_e, fit_t = refit_pose(
            *(torch.from_numpy(np.asarray(a)) for a in (points, euler, shift, target)), self.k
        )
        return fit_e.numpy(), fit_t.numpy()

    def __call__(
        self,
        weights: torch.Tensor,
        euler_rad: torch.Tensor,
        translation_m: torch.Tensor,
        target_px: torch.Tensor,
        calibration: LiftCalibration | None = None,
    ) -> torch.Tensor:
        """UV lift maps of B identities.

        Args:
            weights: (B, N, K) expression weights per frame.
            euler_rad, translation_m: (B * N, 3) starting poses, identity-major.
            target_px: (B, N, L, 2) target landmarks.
            calibration: applied to each identity's offsets when the landmarks come from
                FaceMesh (fine-tuning); None for the corpus's exact landmarks.

        Returns:
            (B, 3, U, U) float32 on ``weights``' device, detached.
        """
        b, n, k = weights.shape
        if target_px.shape != (b, n, len(self.idx), 2) or euler_rad.shape != (b * n, 3):
            raise InputError(
                f"landmark lift: need weights (B, N, K), poses (B*N, 3) and landmarks (B, N, {len(self.idx)}, 2); "
                f"got {tuple(weights.shape)}, {tuple(euler_rad.shape)}, {tuple(target_px.shape)}"
            )
        points = self.expression_points(weights.reshape(b * n, k)).numpy()
        target = target_px.detach().cpu().double().reshape(b * n, -1, 2).numpy()
        euler, shift = (t.detach().cpu().double().numpy() for t in (euler_rad, translation_m))
        offsets = []
        for i in range(b):
            rows = slice(i * n, (i + 1) * n)
            lifted = lift_identity(
                points[rows], euler[rows], shift[rows], target[rows], self.k.numpy(), self.refit
            )
            offsets.append(lifted if calibration is None else calibration.apply(lifted, n))
        maps = torch.einsum("tl,blc->bct", self.spread, torch.from_numpy(np.stack(offsets)).float())
        out = maps.reshape(b, 3, self.uv_size, self.uv_size)
        return out.to(weights.device)


def debias_landmarks(
    lift: LandmarkLift,
    weights: torch.Tensor,
    euler_rad: torch.Tensor,
    translation_m: torch.Tensor,
    target_px: torch.Tensor,
    bias_m: torch.Tensor,
) -> torch.Tensor:
    """FaceMesh landmarks with their shared error (``LiftCalibration.at(frames)``'s bias) taken out.

    The calibration measured that FaceMesh's landmarks of a face look like the projection of
    that face moved by ``bias_m`` at each landmark vertex.  Per frame, the template with the
    frame's expression is refitted rigidly to the landmarks, and the pixel shift the bias causes
    at that pose is subtracted, so fine-tuning's landmark loss does not fit the bias back into
    the identity.

    Args:
        weights: (N, K); euler_rad, translation_m: (N, 3) starting poses; target_px: (N, L, 2);
        bias_m: (L, 3) meters, template frame.

    Returns:
        (N, L, 2) debiased landmarks, the dtype and device of ``target_px``.
    """
    from ..render.pose import pose_to_camera
    from ..render.projection import project

    if tuple(bias_m.shape) != (len(lift.idx), 3):
        raise InputError(f"debias_landmarks: bias must be ({len(lift.idx)}, 3), got {tuple(bias_m.shape)}")
    with torch.no_grad():
        points = lift.expression_points(weights)
        target = target_px.detach().cpu().double()
        euler, shift = refit_pose(
            points, euler_rad.detach().cpu().double(), translation_m.detach().cpu().double(), target, lift.k
        )
        moved = project(pose_to_camera(points + bias_m.double(), euler, shift), lift.k)
        still = project(pose_to_camera(points, euler, shift), lift.k)
        return (target - (moved - still)).to(target_px.dtype).to(target_px.device)
