"""The loss terms of eq. 3 for one reconstructed batch (torch).

:func:`loss_terms` gathers every term the Table 1 row needs, unweighted
(:func:`.losses.total_loss` weights them): eq. 4's photometric and image-gradient terms, L_lm
(:func:`landmark_terms`, with the pose refit's parts), eq. 5 (:func:`parsing_pixels` chooses its
pixels), eq. 6 and eq. 7 (:func:`support_gradient_loss`) and the regularisers of eq. 8.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..nets.config import Ablation, LossWeights
from ..render.pose import pose_to_camera
from ..render.projection import project
from ..render.renderer import RenderOutput
from . import losses
from .compose import FaceModelTensors, Reconstruction, corrected_blendshapes
from .corpus import Batch
from .geometry import corner_frames
from .pose_refit import refit_pose


def parsing_pixels(render: RenderOutput, weights: LossWeights) -> torch.Tensor | None:
    """(F, 1, H, W) 0/1 weights of eq. 5's pixels: 0 where the rendered surface faces the camera
    less than ``LossWeights.parsing_min_facing`` (occlusion contours), 1 elsewhere and on the
    background; None when the threshold is 0 (every pixel, as in the paper)."""
    if weights.parsing_min_facing <= 0.0:
        return None
    if render.facing is None:
        raise InputError("parsing_min_facing needs the render's facing: render with with_facing=True")
    contour = (render.coverage > 0) & (render.facing < weights.parsing_min_facing)
    return (~contour).to(render.parsing.dtype)


def loss_terms(
    rec: Reconstruction,
    batch: Batch,
    face: FaceModelTensors,
    ablation: Ablation,
    weights: LossWeights,
    gradient_blendshapes: list[int] | None = None,
) -> dict[str, torch.Tensor]:
    """Every loss term of eq. 3 that the ablation row needs (unweighted; see :func:`losses.total_loss`).

    ``weights`` gives the weight inside eq. 8 and says whether the landmark refit terms are on
    (``landmark_refit``, ``pose_refit``; with ``landmark_refit`` on, the plain landmark term
    trains the pose only, see ``LossWeights.landmark_refit``).  Eq. 7 is evaluated on the
    mask-support triangles of ``gradient_blendshapes`` (None: all K); a random subset per step
    is an unbiased estimate of its mean at a fraction of the cost.
    """
    images = batch.images.reshape(-1, *batch.images.shape[2:])
    render = rec.render
    target = batch.landmarks468.reshape(-1, *batch.landmarks468.shape[2:])
    terms = {
        "photometric": losses.photometric_l21(render.image, images, render.mask),
        "image_gradient": losses.image_gradient_l21(render.image, images, render.mask),
        "weights_l1": losses.weights_l1(rec.track.weights),
        "lighting": losses.lighting_regularizer(rec.track.sh, weights.lighting_gamma),
    }
    terms.update(landmark_terms(rec, target, face, weights))
    if ablation.parsing_loss:
        terms["parsing"] = losses.parsing_loss(
            render.parsing,
            batch.parsing.reshape(-1, *batch.parsing.shape[2:]),
            parsing_pixels(render, weights),
        )
    if ablation.shape_corrections:
        smoothed = rec.model.delta0 if weights.smoothness_includes_lift else rec.model.predicted_delta0()
        terms["laplacian"] = losses.laplacian_smoothness(smoothed, face.edges)
        if ablation.gradient_loss:
            terms["blendshape_gradient"] = support_gradient_loss(
                corrected_blendshapes(rec.model, face), face, gradient_blendshapes
            )
    return terms


def landmark_terms(
    rec: Reconstruction, target_px: torch.Tensor, face: FaceModelTensors, weights: LossWeights
) -> dict[str, torch.Tensor]:
    """L_lm; with the refit weights on, split into its pose and shape parts plus the pose pull.

    With ``landmark_refit`` and ``pose_refit`` both 0 this is the paper's single L_lm and no
    pose is refitted (``ml_backend.train.pose_refit``).

    Args:
        rec: the batch's reconstruction (F = B * N frames).
        target_px: (F, 468, 2) target landmarks, pixels.
        face: template buffers (landmark vertices, intrinsics).
        weights: which of the refit terms are on.

    Returns:
        ``landmark`` (the plain L_lm value; with ``landmark_refit`` on its gradient reaches the
        pose only), ``landmark_refit`` and ``pose_refit`` when their weights are non-zero.
    """
    renderer = face.renderer
    size = renderer.size_px
    points = rec.shapes[:, renderer.landmarks468_idx]  # (F, 468, 3) unposed
    euler, shift = rec.track.euler_rad, rec.track.translation_m
    # With landmark_refit on, the plain term sees the shapes detached: it trains the pose only.
    at_pose = rec.render.landmarks468
    if weights.landmark_refit:
        at_pose = project(pose_to_camera(points.detach(), euler, shift), renderer.k)
    terms = {"landmark": losses.landmark_l2(at_pose, target_px, size)}
    if not (weights.landmark_refit or weights.pose_refit):
        return terms
    fit_euler, fit_shift = (
        rec.fit_pose if rec.fit_pose is not None else refit_pose(points, euler, shift, target_px, renderer.k)
    )
    if weights.landmark_refit:
        at_fit = project(pose_to_camera(points, fit_euler, fit_shift), renderer.k)
        terms["landmark_refit"] = losses.landmark_l2(at_fit, target_px, size)
    if weights.pose_refit:
        terms["pose_refit"] = losses.pose_refit_l2(euler, shift, fit_euler, fit_shift)
    return terms


def support_gradient_loss(
    corrected: torch.Tensor, face: FaceModelTensors, blendshapes: list[int] | None = None
) -> torch.Tensor:
    """Eq. 7 on the attention-mask support of the chosen blendshapes.

    Args:
        corrected: (B, K, V, 3) corrected blendshapes S_i + F(A_i Delta_i^S), meters.
        face: template buffers (support lists, rest frames).
        blendshapes: indices i to evaluate (None: all).

    Returns:
        :func:`losses.blendshape_gradient_loss` averaged over the evaluated triangles.
    """
    chosen = range(corrected.shape[1]) if blendshapes is None else blendshapes
    chosen = [k for k in chosen if face.support_faces[k].numel()]
    if not chosen:
        return corrected.new_zeros(())
    fp = torch.cat([face.support_faces[k] for k in chosen])
    kp = torch.cat([torch.full_like(face.support_faces[k], k) for k in chosen])
    corners = corrected[:, kp[:, None], face.faces[fp]]  # (B, P, 3 corners, 3)
    grads = corner_frames(corners) @ face.rest_inverse[fp]
    template = torch.cat([face.support_gradients[k] for k in chosen])
    return losses.blendshape_gradient_loss(grads.unsqueeze(1), template.unsqueeze(0))
