"""The training losses of paper section 3.4, one pure function per equation (torch).

Conventions: every loss returns a scalar tensor; loss weights are applied by
:func:`total_loss` (eq. 3), never inside a loss; square roots carry ``NORM_EPS`` inside so
their gradient stays finite at zero; masked means divide by ``max(sum(mask), 1)``.  Sums
over frames n in the paper become means over frames, so the scale does not depend on the
batch size (a constant factor, absorbed by the lambdas).  No loss modifies its inputs.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..nets.config import Ablation, LossWeights

NORM_EPS = 1e-8
"""Added under square roots (stable gradients at zero residual)."""

MASK_FLOOR = 1.0
"""Masked means divide by at least this many pixels (empty masks give 0, not NaN)."""


def _l2(x: torch.Tensor, dim: int | tuple[int, ...]) -> torch.Tensor:
    return torch.sqrt((x * x).sum(dim=dim) + NORM_EPS)


def _check_images(image: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> None:
    if image.ndim != 4 or image.shape != target.shape:
        raise InputError(
            f"photometric loss: image and target must both be (F, C, H, W), got {tuple(image.shape)} "
            f"and {tuple(target.shape)}"
        )
    if mask.shape != (image.shape[0], 1, *image.shape[2:]):
        raise InputError(f"photometric loss: mask must be (F, 1, H, W), got {tuple(mask.shape)}")


def photometric_l21(image: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 4, L_ph: masked l2,1 photometric consistency.

    ``mean_n [ sum_q || M_n(q) (I_n(q) - I^_n(q)) ||_2 / sum_q M_n(q) ]``.

    Args:
        image: (F, 3, H, W) rendered reconstruction I^ in [0, 1].
        target: (F, 3, H, W) input image I in [0, 1].
        mask: (F, 1, H, W) renderer mask M in {0, 1} (face skin only).

    Returns:
        scalar, mean per-pixel RGB error norm (color units).
    """
    _check_images(image, target, mask)
    per_pixel = _l2(mask * (target - image), dim=1)  # (F, H, W)
    per_pixel = per_pixel * mask[:, 0]  # the eps floor must not count outside M
    return (per_pixel.sum((1, 2)) / mask.sum((1, 2, 3)).clamp_min(MASK_FLOOR)).mean()


def image_gradients(image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward differences (F, C, H, W - 1) along x and (F, C, H - 1, W) along y."""
    return image[..., :, 1:] - image[..., :, :-1], image[..., 1:, :] - image[..., :-1, :]


def image_gradient_l21(image: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 4's image-gradient twin: the l2,1 loss of eq. 4 on spatial image gradients.

    A difference counts where both of its pixels are inside the mask, so silhouette edges
    (where the background meets the face) do not enter.

    Args:
        image, target: (F, 3, H, W) in [0, 1].
        mask: (F, 1, H, W) in {0, 1}.

    Returns:
        scalar, mean l2,1 error of the x and y gradients (color units per pixel).
    """
    _check_images(image, target, mask)
    gx_i, gy_i = image_gradients(image)
    gx_t, gy_t = image_gradients(target)
    mx = mask[..., :, 1:] * mask[..., :, :-1]
    my = mask[..., 1:, :] * mask[..., :-1, :]
    return 0.5 * (photometric_l21(gx_i, gx_t, mx) + photometric_l21(gy_i, gy_t, my))


def landmark_l2(predicted_px: torch.Tensor, target_px: torch.Tensor, image_px: int) -> torch.Tensor:
    """L_lm: l2 landmark alignment loss (section 3.4).

    Mean over frames and landmarks of the squared distance in image-fraction units
    (pixels / image side), so the value does not depend on the render size.

    Args:
        predicted_px: (F, L, 2) projected template landmarks, pixels.
        target_px: (F, L, 2) ground-truth 2D landmarks, pixels.
        image_px: image side in pixels.
    """
    if predicted_px.shape != target_px.shape or predicted_px.ndim != 3 or predicted_px.shape[-1] != 2:
        raise InputError(
            f"landmark loss: both inputs must be (F, L, 2) pixels, got {tuple(predicted_px.shape)} "
            f"and {tuple(target_px.shape)}"
        )
    diff = (predicted_px - target_px) / float(image_px)
    return (diff * diff).sum(-1).mean()


def parsing_loss(
    predicted: torch.Tensor, target: torch.Tensor, pixel_weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Eq. 5, L_pa: ``mean_n || I_n^pa - I^_n^pa ||_2`` on per-region probability maps.

    The l2 norm of each frame's map difference is divided by sqrt(H W), i.e. it is the RMS
    per-pixel difference, so the value is resolution independent.

    Args:
        predicted: (F, R, H, W) rendered parsing probabilities R(S^, n, T).
        target: (F, R, H, W) ground-truth parsing map, one-hot (or soft) over the R regions.
        pixel_weights: (F, 1, H, W) per-pixel weights of the difference (not in the paper;
            ``LossWeights.parsing_min_facing`` leaves out occlusion contours), or None (all 1).
    """
    if predicted.shape != target.shape or predicted.ndim != 4:
        raise InputError(
            f"parsing loss: maps must both be (F, R, H, W), got {tuple(predicted.shape)} and {tuple(target.shape)}"
        )
    difference = predicted - target
    if pixel_weights is not None:
        if pixel_weights.shape != (predicted.shape[0], 1, *predicted.shape[2:]):
            raise InputError(
                f"parsing loss: pixel weights must be (F, 1, H, W) for maps {tuple(predicted.shape)}, "
                f"got {tuple(pixel_weights.shape)}"
            )
        difference = difference * pixel_weights
    pixels = predicted.shape[-1] * predicted.shape[-2]
    return (_l2(difference, dim=(1, 2, 3)) / pixels**0.5).mean()


def laplacian_smoothness(delta0_m: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """Eq. 6, L_sd: Laplacian smoothness of the identity correction Delta_0^S (vertex space).

    ``sum_v sum_{u in N(v)} ||Delta(v) - Delta(u)||^2`` counts each undirected edge twice;
    here it is the mean over edges (eq. 6 divided by 2E) and over identities.

    Args:
        delta0_m: (B, V, 3) per-vertex identity correction F(Delta_0^S), meters.
        edges: (E, 2) int64 undirected mesh edges.

    Returns:
        scalar in m^2.
    """
    if delta0_m.ndim != 3 or delta0_m.shape[-1] != 3 or edges.ndim != 2 or edges.shape[1] != 2:
        raise InputError(
            f"laplacian loss: need (B, V, 3) corrections and (E, 2) edges, got {tuple(delta0_m.shape)} "
            f"and {tuple(edges.shape)}"
        )
    diff = delta0_m[:, edges[:, 0]] - delta0_m[:, edges[:, 1]]
    return (diff * diff).sum(-1).mean()


def blendshape_gradient_loss(corrected: torch.Tensor, template: torch.Tensor) -> torch.Tensor:
    """Eq. 7, L_bg: ``sum_i || G_{S0 -> S_i + Delta_i^S} - G_{S0 -> S_i} ||^2``.

    Deformation gradients G (Li et al. 2010) are 3 x 3 per triangle; the squared Frobenius
    difference is averaged over identities, blendshapes and triangles (eq. 7 divided by K F).

    Args:
        corrected: (B, K, F, 3, 3) gradients of the corrected blendshapes w.r.t. S_0.
        template: (K, F, 3, 3) gradients of the template blendshapes w.r.t. S_0.

    Returns:
        scalar, dimensionless.
    """
    if corrected.ndim != 5 or corrected.shape[1:] != template.shape:
        raise InputError(
            f"blendshape gradient loss: need (B, K, F, 3, 3) and (K, F, 3, 3), got {tuple(corrected.shape)} "
            f"and {tuple(template.shape)}"
        )
    diff = corrected - template.unsqueeze(0)
    return (diff * diff).sum((-1, -2)).mean()


def weights_l1(weights: torch.Tensor) -> torch.Tensor:
    """L_reg^w: l1 on the sigmoid expression weights (section 3.4), mean over frames.

    Args:
        weights: (F, K) in [0, 1].

    Returns:
        scalar, the mean per-frame sum of |w| divided by K (mean |w|).
    """
    if weights.ndim != 2:
        raise InputError(f"weights loss: weights must be (F, K), got {tuple(weights.shape)}")
    return weights.abs().mean()


def lighting_regularizer(sh: torch.Tensor, lambda_gamma: float) -> torch.Tensor:
    """Eq. 8, L_reg^gamma: ``||gamma - gamma_mean||_2 + lambda_gamma ||gamma||_2``, mean over frames.

    ``gamma_mean`` is the mean over the three color channels of each SH coefficient, so the
    first term pulls the light toward monochromatic; the second bounds its magnitude.

    Args:
        sh: (F, 27) channel-major SH coefficients (``ml_backend.render.shading``).
        lambda_gamma: weight of the magnitude term.
    """
    if sh.ndim != 2 or sh.shape[1] % 3:
        raise InputError(f"lighting loss: SH must be (F, 27) channel-major, got {tuple(sh.shape)}")
    per_channel = sh.reshape(sh.shape[0], 3, -1)
    chroma = per_channel - per_channel.mean(dim=1, keepdim=True)
    return (_l2(chroma, dim=(1, 2)) + lambda_gamma * _l2(sh, dim=1)).mean()


def pose_refit_l2(
    euler_rad: torch.Tensor,
    translation_m: torch.Tensor,
    euler_target_rad: torch.Tensor,
    translation_target_m: torch.Tensor,
) -> torch.Tensor:
    """Pulls TrackNet's head pose toward the landmark-refitted pose (not in the paper).

    The target is ``ml_backend.train.pose_refit.refit_pose`` of the same frame (detached):
    the rigid pose that best reprojects the predicted face onto its 2D landmarks.  A direct
    target in parameter space, where the landmark loss's gradient confuses yaw with sideways
    translation and depth with scale.  Squared errors in units of ``POSE_UNIT_RAD`` and
    ``POSE_UNIT_M``, summed over the 6 parameters, mean over frames.

    Args:
        euler_rad, translation_m: (F, 3) TrackNet's pose.
        euler_target_rad, translation_target_m: (F, 3) the refitted pose.
    """
    shapes = {tuple(t.shape) for t in (euler_rad, translation_m, euler_target_rad, translation_target_m)}
    if len(shapes) != 1 or euler_rad.ndim != 2 or euler_rad.shape[1] != 3:
        raise InputError(f"pose refit loss: all four poses must be (F, 3), got {sorted(shapes)}")
    rot = (euler_rad - euler_target_rad.detach()) / POSE_UNIT_RAD
    shift = (translation_m - translation_target_m.detach()) / POSE_UNIT_M
    return (rot.square().sum(-1) + shift.square().sum(-1)).mean()


POSE_UNIT_RAD = 0.05
"""One unit of :func:`pose_refit_l2` in rotation: ~3 degrees, which moves a face's landmarks
about as far as ``POSE_UNIT_M`` of translation does at the crop distance."""
POSE_UNIT_M = 0.005
"""One unit of :func:`pose_refit_l2` in translation: 5 mm."""


LOSS_TERMS: tuple[str, ...] = (
    "photometric",
    "image_gradient",
    "landmark",
    "landmark_refit",
    "pose_refit",
    "parsing",
    "laplacian",
    "blendshape_gradient",
    "weights_l1",
    "lighting",
)
"""The names :func:`total_loss` expects (CSV columns of the training log)."""

REGULARIZATION_TERMS = frozenset({"weights_l1", "lighting"})
"""L_reg: dropped in stage 2, where the tracking parameters are fixed (paper section 4)."""

OPTIONAL_TERMS = frozenset({"landmark_refit", "pose_refit"})
"""Terms that are off (not computed, not required) when their lambda is 0."""


def total_loss(
    terms: dict[str, torch.Tensor], weights: LossWeights, ablation: Ablation, *, regularize: bool = True
) -> torch.Tensor:
    """Eq. 3: ``L = l_ph L_ph + l_lm L_lm + l_pa L_pa + l_sd L_sd + l_bg L_bg + l_reg L_reg``.

    L_ph includes the image-gradient term (eq. 4); L_reg = L_reg^w + L_reg^gamma (eq. 8).
    The ablation switches drop L_pa (rows A-C) and L_bg (rows A-D); ``regularize=False``
    drops L_reg (stage 2).  Missing terms count as zero only when they are switched off.
    """
    unknown = set(terms) - set(LOSS_TERMS)
    if unknown:
        raise InputError(f"total_loss: unknown loss terms {sorted(unknown)}; expected some of {LOSS_TERMS}")
    active = set(LOSS_TERMS)
    if not ablation.parsing_loss:
        active.discard("parsing")
    if not ablation.gradient_loss or not ablation.shape_corrections:
        active.discard("blendshape_gradient")
    if not ablation.shape_corrections:
        active.discard("laplacian")
    if not regularize:
        active -= REGULARIZATION_TERMS
    lambdas = loss_lambdas(weights)
    active -= {name for name in OPTIONAL_TERMS if lambdas[name] == 0.0}
    missing = active - set(terms)
    if missing:
        raise InputError(f"total_loss: active loss terms {sorted(missing)} were not computed")
    total = next(iter(terms.values())).new_zeros(())
    for name in sorted(active):
        total = total + lambdas[name] * terms[name]
    return total


def loss_lambdas(weights: LossWeights) -> dict[str, float]:
    """The lambda of each term of :data:`LOSS_TERMS` (eq. 3), by name."""
    return {
        "photometric": weights.photometric,
        "image_gradient": weights.image_gradient,
        "landmark": weights.landmark,
        "landmark_refit": weights.landmark_refit,
        "pose_refit": weights.pose_refit,
        "parsing": weights.parsing,
        "laplacian": weights.laplacian,
        "blendshape_gradient": weights.blendshape_gradient,
        "weights_l1": weights.weights_l1,
        "lighting": weights.lighting,
    }
