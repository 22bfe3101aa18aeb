"""Per-frame rigid pose refit to the 2D landmarks (Levenberg-Marquardt, no gradient).

Why: early in training TrackNet's head pose is off by several pixels of landmark error, and
the identity signal in the landmarks (how this person's face differs from the template) is
a pixel or two.  The plain landmark loss hands ModelNet the pose error as if it were shape
error, so the identity correction learns from noise.  Refitting each frame's 6-DoF pose to
the target landmarks with the predicted shape held fixed, then measuring the landmark error
at that pose (:func:`ml_backend.train.loss_terms.loss_terms`' ``landmark_refit``), gives the
shape a residual that pose cannot explain: the part only identity and expression can fix.
Only the 2D landmarks the paper's landmark loss already uses enter, so training stays
self-supervised; TrackNet still learns pose from the plain landmark loss.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..render.pose import pose_to_camera
from ..render.projection import project

REFIT_ITERATIONS = 6
"""Levenberg-Marquardt iterations: from TrackNet's pose the reprojection error stops
improving after 3-5 (6 parameters, hundreds of residuals)."""
REFIT_DAMPING = 1e-3
"""Initial Marquardt damping (relative to the Gauss-Newton diagonal)."""
DAMPING_UP, DAMPING_DOWN = 10.0, 0.3
"""Damping factors after a rejected / accepted step (per frame)."""
EULER_FD_RAD = 1e-5
TRANSLATION_FD_M = 1e-6
"""Central-difference steps of the Jacobian (float64: far above rounding, far below the
curvature scale of a pose)."""
DIAGONAL_FLOOR = 1e-12
"""Added to the damped diagonal so a parameter the landmarks do not see stays solvable."""


def reprojection_residuals(
    points_m: torch.Tensor, pose: torch.Tensor, target_px: torch.Tensor, k: torch.Tensor
) -> torch.Tensor:
    """(F, 2L) pixel residuals of unposed points (F, L, 3) m under poses (F, 6) = (euler rad, t m)."""
    cam = pose_to_camera(points_m, pose[:, :3], pose[:, 3:])
    return (project(cam, k) - target_px).reshape(points_m.shape[0], -1)


def _jacobian(
    points_m: torch.Tensor, pose: torch.Tensor, target_px: torch.Tensor, k: torch.Tensor
) -> torch.Tensor:
    steps = pose.new_tensor([EULER_FD_RAD] * 3 + [TRANSLATION_FD_M] * 3)
    columns = []
    for j in range(pose.shape[1]):
        offset = torch.zeros_like(pose)
        offset[:, j] = steps[j]
        plus = reprojection_residuals(points_m, pose + offset, target_px, k)
        minus = reprojection_residuals(points_m, pose - offset, target_px, k)
        columns.append((plus - minus) / (2.0 * steps[j]))
    return torch.stack(columns, dim=-1)  # (F, 2L, 6)


def _gauss_newton_system(jac: torch.Tensor, residual: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Normal matrix ``J^T J`` (F, 6, 6) and gradient ``J^T r`` (F, 6) of Jacobians (F, 2L, 6)
    and residuals (F, 2L)."""
    transposed = jac.transpose(1, 2)
    return transposed @ jac, (transposed @ residual.unsqueeze(-1)).squeeze(-1)


def refit_pose(
    points_m: torch.Tensor,
    euler_rad: torch.Tensor,
    translation_m: torch.Tensor,
    target_px: torch.Tensor,
    k: torch.Tensor,
    iterations: int = REFIT_ITERATIONS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The rigid pose that best reprojects fixed points onto 2D targets, from a starting pose.

    Levenberg-Marquardt on the 6 pose parameters of each frame (independently, batched), in
    float64 and without autograd; a step is kept only where it lowers that frame's squared
    reprojection error, so the result is never worse than the start.

    Args:
        points_m: (F, L, 3) unposed landmark vertices (Blender frame), meters.
        euler_rad: (F, 3) starting Euler angles (``ml_backend.render.pose``).
        translation_m: (F, 3) starting camera-frame translation, meters.
        target_px: (F, L, 2) target landmarks, pixels.
        k: (3, 3) intrinsics of the pixel frame.
        iterations: LM iterations.

    Returns:
        (euler (F, 3), translation (F, 3)) detached, in the dtype of ``euler_rad``.
    """
    frames = points_m.shape[0]
    if (
        points_m.ndim != 3
        or points_m.shape[-1] != 3
        or target_px.shape != (*points_m.shape[:2], 2)
        or euler_rad.shape != (frames, 3)
        or translation_m.shape != (frames, 3)
    ):
        raise InputError(
            f"refit_pose: need points (F, L, 3), targets (F, L, 2), euler and translation (F, 3); got "
            f"{tuple(points_m.shape)}, {tuple(target_px.shape)}, {tuple(euler_rad.shape)}, "
            f"{tuple(translation_m.shape)}"
        )
    with torch.no_grad():
        x = points_m.detach().double()
        tgt = target_px.detach().double()
        kk = k.detach().double()
        pose = torch.cat([euler_rad, translation_m], dim=1).detach().double()
        cost = reprojection_residuals(x, pose, tgt, kk).square().sum(1)
        damping = torch.full((frames,), REFIT_DAMPING, dtype=torch.float64, device=pose.device)
        eye = torch.eye(6, dtype=torch.float64, device=pose.device)
        for _ in range(iterations):
            residual = reprojection_residuals(x, pose, tgt, kk)
            normal, grad = _gauss_newton_system(_jacobian(x, pose, tgt, kk), residual)
            diag = torch.diagonal(normal, dim1=1, dim2=2)
            damped = normal + (damping[:, None] * diag + DIAGONAL_FLOOR).unsqueeze(-1) * eye
            step = torch.linalg.solve(damped, grad.unsqueeze(-1)).squeeze(-1)
            trial = pose - step
            trial_cost = reprojection_residuals(x, trial, tgt, kk).square().sum(1)
            better = torch.isfinite(trial_cost) & (trial_cost < cost)
            pose = torch.where(better[:, None], trial, pose)
            cost = torch.where(better, trial_cost, cost)
            damping = torch.where(better, damping * DAMPING_DOWN, damping * DAMPING_UP)
        return pose[:, :3].to(euler_rad.dtype), pose[:, 3:].to(euler_rad.dtype)


def refit_pose_response(
    points_m: torch.Tensor,
    euler_rad: torch.Tensor,
    translation_m: torch.Tensor,
    target_px: torch.Tensor,
    k: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """A refitted pose that follows the points to first order (for eq. 5 at the refitted pose).

    The value is the given pose (the converged :func:`refit_pose`); the gradient with respect to
    ``points_m`` is that of one Gauss-Newton step from it, ``-(J^T J)^-1 J^T dr/dx``: the
    implicit derivative of the refit with the Gauss-Newton Hessian.  A rigid move of the points
    is then answered by the opposite move of the pose, so a loss rendered at this pose has no
    gradient along it (:func:`refit_pose`'s detached pose leaves the shapes free to drift
    rigidly).  The targets and intrinsics get no gradient.

    Args:
        points_m: (F, L, 3) unposed landmark vertices (Blender frame), meters, in the graph.
        euler_rad, translation_m: (F, 3) the refitted pose.
        target_px: (F, L, 2) target landmarks, pixels.
        k: (3, 3) intrinsics of the pixel frame.

    Returns:
        (euler (F, 3), translation (F, 3)) equal to the inputs, in the dtype of ``euler_rad``.
    """
    frames = points_m.shape[0]
    if target_px.shape != (*points_m.shape[:2], 2) or euler_rad.shape != (frames, 3):
        raise InputError(
            f"refit_pose_response: need points (F, L, 3), targets (F, L, 2) and a pose (F, 3) + (F, 3); got "
            f"{tuple(points_m.shape)}, {tuple(target_px.shape)}, {tuple(euler_rad.shape)}"
        )
    x = points_m.double()
    tgt, kk = target_px.detach().double(), k.detach().double()
    pose = torch.cat([euler_rad, translation_m], dim=1).detach().double()
    with torch.no_grad():
        jac = _jacobian(x.detach(), pose, tgt, kk)
    normal, grad = _gauss_newton_system(jac, reprojection_residuals(x, pose, tgt, kk))
    floor = DIAGONAL_FLOOR * torch.eye(6, dtype=torch.float64, device=pose.device)
    step = torch.linalg.solve(normal + floor, grad.unsqueeze(-1)).squeeze(-1)
    followed = pose - (step - step.detach())
    return followed[:, :3].to(euler_rad.dtype), followed[:, 3:].to(euler_rad.dtype)
