"""Every dimension, loss weight and training setting of ModelNet / TrackNet in one frozen tree.

Plain Python (no torch), so the runtime can read a model's JSON sidecar without torch.  The
paper's loss weights live in its supplementary material, which we do not have; each value
below records why it was chosen.  ``TrainingConfig.to_dict`` / ``from_dict`` round-trip the
tree through the checkpoint and ONNX metadata (unknown or missing keys raise).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ..model.camera import DEFAULT_DISTANCE_M
from .config_versions import CONFIG_VERSION, OLDEST_READABLE_CONFIG, build_dataclass, plain, upgrade_config

__all__ = [
    "CONFIG_VERSION",
    "OLDEST_READABLE_CONFIG",
    "Ablation",
    "CorpusConfig",
    "LossWeights",
    "NetDims",
    "OptimConfig",
    "TrainingConfig",
    "upgrade_config",
]


@dataclass(frozen=True)
class NetDims:
    """Network sizes and output parametrisations (shapes are per image / per identity)."""

    num_blendshapes: int = 56
    """K: the template's expression blendshapes (paper section 3.2)."""
    uv_size: int = 128
    """Side of the UV maps the decoders predict (paper section 4: 128 x 128 for 12K vertices)."""
    image_px: int = 128
    """Input side of both nets and of the training renders.  The paper uses 224; 128 keeps a
    2-core CPU training step under a second and matches the UV size, so the U-Net skips of
    ModelNet line up with the decoder resolutions (crops are 224 px, resized to 128)."""
    sh_coeffs: int = 27
    """9 SH coefficients per color channel (paper section 3.3)."""
    model_channels: tuple[int, ...] = (16, 32, 64, 96, 128)
    """E^model widths after each stride-2 stage: 128 px -> 64, 32, 16, 8, 4.  Small so the
    decoder's 128 x 128 layers stay cheap on a CPU (ModelNet is sized for a CPU)."""
    decoder_channels: tuple[int, ...] = (96, 64, 48, 32, 24)
    """Widths of D_S and D_R after each x2 upsampling: 4 px -> 8, 16, 32, 64, 128."""
    shape_scale_m: float = 0.01
    """Decoder output 1.0 = 1 cm of shape correction: the identity differences we expect are
    millimeters to ~1 cm, so unit-scale activations map to the right range."""
    albedo_scale: float = 0.25
    """Decoder output 1.0 = 0.25 albedo units: skin-tone and wrinkle corrections rarely exceed this."""
    track_widths: tuple[int, ...] = (32, 64, 128, 256)
    """ResNet-18 stage widths of E^track (2 BasicBlocks per stage).  Half of the usual 64..512:
    4x fewer FLOPs, so CPU training is affordable and ONNX latency beats the paper's 15.4 ms."""
    track_fc_hidden: int = 256
    """Hidden width of TrackNet's fully connected layers."""
    weight_logit_init: float = -3.0
    """Initial bias of the expression logits: sigmoid(-3) ~ 0.05, so training starts near the
    neutral face (expressions are sparse) instead of every blendshape at 0.5."""
    rotation_scale_rad: float = 1.0
    """TrackNet's Euler output 1.0 = 1 rad (yaw reaches +-60 deg = +-1.05 rad)."""
    translation_scale_m: float = 0.1
    """TrackNet's translation output 1.0 = 10 cm around the default crop camera distance."""
    translation_init_m: tuple[float, float, float] = (0.0, 0.0, DEFAULT_DISTANCE_M)
    """Translation (camera frame) at zero output: the face centered at the crop distance."""
    ambient_init: float = 0.8
    """SH band-0 coefficient at zero output (the renderer's neutral light, AMBIENT_INIT)."""
    landmark_lift: bool = True
    """Not in the paper: Delta_0^S is D_S's output plus the landmark lift
    (``ml_backend.geometry.landmark_lift``), the identity offset triangulated from the N frames' landmark
    residuals after a rigid pose refit, and D_S learns the rest as a residual (FaceMesh's landmarks
    go through ``ml_backend.geometry.lift_calibration`` first).  False: the paper's D_S alone.  Why True:
    from zero-started heads D_S learns no per-identity shape on a CPU budget, while the lift alone
    takes the held-out neutral error from 2.3 to 0.9 mm (8 frames, exact landmarks).  Measured:
    docs/experiments.md, 2026-12-14 (the landmark pose refit; the landmark lift)."""


@dataclass(frozen=True)
class LossWeights:
    """lambda_* of eq. 3 plus the two weights inside eq. 4 and eq. 8.

    Scale reasoning: the l2,1 photometric term of a roughly aligned face is ~0.1, so it is the
    unit; every other term is weighted to contribute about as much when its error is at the
    level we care about.
    """

    photometric: float = 1.0
    """eq. 4, lambda_ph: the reference term."""
    image_gradient: float = 1.0
    """eq. 4's image-gradient twin: gradients are ~3x smaller than colors, so weight 1 makes it a
    detail term that does not dominate."""
    landmark: float = 40.0
    """lambda_lm on mean squared landmark error in image-fraction units: Deep3DFaceRecon's
    1.6e-3 per px^2 relative to its 1.92 photometric weight, times 224^2 px^2, is ~42.  The
    landmarks are the 468 dense MediaPipe points (template vertices 0..467), what FaceMesh gives
    the front end at run time: they cover cheeks and forehead, where the 68 iBUG points (kept for
    the NME metric) say nothing about the identity shape.  A mean, so the weight carries over."""
    landmark_refit: float = 40.0
    """The shape part of L_lm (not in the paper): the same landmark error, measured after each
    frame's rigid pose is refitted to the landmarks (``ml_backend.train.pose_refit``).  When it
    is on, the predicted shapes (identity, blendshapes, expression weights) learn their landmark
    term from it and the plain L_lm trains the pose only; L_lm's value is unchanged.  Same lambda
    as L_lm: the same quantity, split.  0 restores the paper's single landmark loss.  Why on: most
    of the landmark error at TrackNet's pose is pose (4.7 px RMS, 1.3 px after the refit), which
    the plain loss hands to the shapes.  Measured: docs/experiments.md, 2026-12-14, the landmark
    pose refit."""
    pose_refit: float = 0.002
    """:func:`ml_backend.train.losses.pose_refit_l2` (not in the paper): TrackNet's pose toward
    the refitted pose, squared in units of 3 degrees / 5 mm.  0.002 makes a 1-unit error cost
    what ~1 px of landmark error costs in L_lm ((1 / 128)^2 x 40).  0 turns it off.  Why on: the
    landmark loss alone is slow to teach TrackNet pitch and depth.  Measured: docs/experiments.md,
    2026-12-14, the landmark pose refit."""
    parsing: float = 0.5
    """eq. 5, lambda_pa on the per-frame RMS one-hot difference (~0.1-0.3 when misaligned);
    half of the photometric weight so it guides geometry without fighting the colors."""
    laplacian: float = 1.0e6
    """eq. 6, lambda_sd on the mean squared edge difference of Delta_0^S in m^2: a 0.1 mm
    roughness between neighbours (1e-8 m^2) costs 0.01, a tenth of the photometric term."""
    smoothness_includes_lift: bool = True
    """Whether eq. 6 measures the landmark lift too (``NetDims.landmark_lift``; True) or only
    what ModelNet's decoder predicts (False).  The lift has no weights, so on the sum eq. 6 can
    only train the decoder, to smooth the lift.  Why True: with False eq. 5 deformed the identity
    more (final row 1.574 mm against 1.500), and every shipped net trained with True.  Measured:
    docs/experiments.md, 2026-12-15, what D_S adds to the identity."""
    blendshape_gradient: float = 1.0
    """eq. 7, lambda_bg on the mean squared Frobenius change of deformation gradients
    (dimensionless; a semantic change of a blendshape is O(0.1) per triangle)."""
    weights_l1: float = 0.01
    """L1 on the expression weights (sparse, paper 3.4); small because the corpus's
    expressions are sparse already and a large weight biases intensities low."""
    lighting: float = 0.05
    """lambda of eq. 8 as a whole (L_reg^gamma): keeps the light nearly monochromatic."""
    lighting_gamma: float = 0.1
    """lambda_gamma inside eq. 8 on ||gamma||_2: a weak pull that bounds the overall light."""
    dynamic_albedo_to_weights: float = 0.0
    """Scale of the gradient that eq. 2 (the dynamic albedo, mixed by the expression weights)
    sends back to TrackNet's weights; the forward pass is unchanged (not in the paper, which
    trains both jointly; 1.0 is its full gradient).  With 0 the weights learn from the geometry
    (landmarks, shading, parsing) only, and the albedo maps still learn from the weights they are
    given.  Why 0: a dynamic map that is always on acts as a second static albedo, so the
    photometric loss rewards turning every weight up (rows C and D without eq. 7: mean weight
    ~0.09 against the truth's 0.034, blendshape corrections of 13-23 cm).  Measured:
    docs/experiments.md, 2026-12-15, eq. 2's gradient."""
    parsing_to_weights: float = 0.0
    """Scale of the gradient that eq. 5 (the parsing loss) sends to TrackNet's expression
    weights; the pose and the shape corrections get all of theirs, and the forward pass is
    unchanged (not in the paper; 1.0 is its full gradient).  The rendered parsing map is built
    from a second copy of the frame meshes with the weights' gradient scaled
    (``JointModel._parsing_vertices``): one more barycentric pass per step.  Why 0: eq. 5's descent
    direction raised the weights, even of blendshapes that are truly off (row D 0.108 mm worse than
    C with it).  Measured: docs/experiments.md, 2026-12-15 (eq. 2's gradient; three gradient
    routings)."""
    parsing_to_identity: float = 1.0
    """Scale of the gradient that eq. 5 sends to the identity correction Delta_0^S (not in the
    paper; 1.0 is its full gradient).  The pose, the weights and the blendshape corrections keep
    what their own fields say; the forward pass is unchanged; applied through the same second copy
    of the frame meshes as ``parsing_to_weights``.  Why 1.0: with 0 the final row gained on the
    synthetic set (1.460 against 1.500 mm) but not on the Cycles renders (1.777 against 1.774), and
    row D got worse.  Measured: docs/experiments.md, 2026-12-15, what D_S adds to the identity."""
    parsing_to_blendshapes: float = 1.0
    """Scale of the gradient that eq. 5 sends to the blendshape corrections F(A_i Delta_i^S)
    (not in the paper; 1.0 is its full gradient).  The pose, the identity and the weights keep
    what their own fields say; the forward pass is unchanged; applied through the same second copy
    of the frame meshes as ``parsing_to_weights``.  Why 1.0: with 0 rows D and final were worse
    (1.553 and 1.538 mm against 1.549 and 1.500): eq. 5 on either shape path alone is worse than on
    both.  Measured: docs/experiments.md, 2026-12-15, eq. 5 in row D."""
    parsing_min_facing: float = 0.0
    """Eq. 5 leaves out the pixels whose rendered surface faces the camera less than this
    (cosine of the normal with the direction to the camera; ``RenderOutput.facing``; not in the
    paper).  0 keeps every pixel; 0.3 leaves out the grazing 4-5 % of the face's pixels at the
    occlusion contours, where the parsing map has no visibility gradient.  Why 0: 0.3 was no better
    (D 1.566 and final 1.504 mm against 1.549 and 1.500).  Measured: docs/experiments.md,
    2026-12-15, eq. 5 in row D."""
    parsing_at_refit_pose: bool = True
    """Whether eq. 5 renders its parsing map at each frame's refitted pose (the rigid pose that
    best fits the frame's landmarks, ``ml_backend.train.pose_refit``; held fixed unless
    ``parsing_refit_follows_shape``) instead of TrackNet's (False, the paper's).  Eq. 5 then
    trains the shapes only (at the scales the ``parsing_to_*`` fields give); TrackNet's pose learns
    from the landmark terms and the photometric ones.  Costs one more rasterization per frame and
    step (``FaceRenderer.parsing_map``).  Why True: at TrackNet's pose eq. 5 teaches the shapes the
    pose's error (the same split as ``landmark_refit``); with ``parsing_refit_follows_shape`` every
    Table 1 row is better than the one above on every held-out set.  Measured:
    docs/experiments.md, 2026-12-17 (three entries); docs/training.md, Table 1."""
    parsing_refit_follows_shape: bool = True
    """With ``parsing_at_refit_pose``: whether eq. 5's refitted pose follows the shapes to first
    order (``ml_backend.train.pose_refit.refit_pose_response``: one Gauss-Newton step in the
    graph), so that eq. 5 has no gradient along a rigid move of the shapes, instead of being held
    fixed (False).  Why True: with the pose held fixed the frame shapes drifted rigidly by about
    1 cm and the final row got worse (1.570 against 1.497 mm); following, it is 1.470 mm, and the
    shipped nets trained with it.  Measured: docs/experiments.md, 2026-12-17; docs/training.md,
    Table 1."""
    albedo_correction_to_geometry: float = 0.0
    """Scale of the gradient the photometric terms send to the geometry (pose, shapes, weights)
    through the spatial gradient of the albedo *corrections* Delta_0^R and Delta_i^R, that is
    the pull to slide the mesh until the image lines up with them (not in the paper; 1.0 is
    its full gradient).  The prior R_0^t keeps that pull in full, and the shading's gradient
    is untouched; the renderer samples the corrections a second time
    (``FaceRenderer.forward``'s ``albedo_detail_uv``).  Why 0: the corrections are fitted through
    the current geometry, so their pull is circular (row C 0.030 mm worse than B with it, 0.013 mm
    better without).  Measured: docs/experiments.md, 2026-12-15, three gradient routings."""
    albedo_to_encoder: float = 0.0
    """Scale of the gradient the albedo decoder D_R sends into ModelNet's shared encoder (not
    in the paper, which trains both decoders through it; 1.0 is its full gradient).  With 0 the
    encoder learns from the shape losses only; D_R reads those features and trains at full
    strength.  Why 0: the photometric loss's direct gradient through D_R steered the features the
    shape decoder reads (adding the albedo corrections made the model error 1.096 -> 1.133 mm).
    Measured: docs/experiments.md, 2026-12-15 (eq. 2's gradient; three gradient routings)."""


EQ5_AT_TRACKNET_POSE = {"parsing_at_refit_pose": False, "parsing_refit_follows_shape": False}
""":class:`LossWeights` fields (for ``dataclasses.replace``) that render eq. 5 at TrackNet's pose,
the paper's, instead of the default refitted pose."""


@dataclass(frozen=True)
class Ablation:
    """Switches reproducing the rows of the paper's Table 1.

    Row A (prior only) uses the template with no corrections (paper Fig. 3 b); B adds the
    shape corrections Delta_0^S and Delta_i^S; C adds the albedo corrections Delta_0^R and
    Delta_i^R; D adds the parsing loss; the final row adds the blendshape gradient loss.
    The trainable mean albedo R_0^t is part of the prior and trains in every row.
    """

    shape_corrections: bool = True
    albedo_corrections: bool = True
    parsing_loss: bool = True
    gradient_loss: bool = True


ABLATION_ROWS: dict[str, Ablation] = {
    "A_prior": Ablation(False, False, False, False),
    "B_blendshapes": Ablation(True, False, False, False),
    "C_albedo": Ablation(True, True, False, False),
    "D_parsing": Ablation(True, True, True, False),
    "final": Ablation(True, True, True, True),
}
"""Table 1 rows, top to bottom."""


@dataclass(frozen=True)
class CorpusConfig:
    """The synthetic training corpus (``ml_backend.train.corpus``)."""

    frames_per_identity: int = 4
    """N of the paper's training mini-batches."""
    identity_shape_m: float = 0.006
    """Peak of the smooth identity correction (6 mm: faces differ by millimeters to a cm)."""
    identity_grid: int = 5
    """Control grid (per UV side) of the smooth identity and albedo fields: 5 x 5 bumps over the
    face gives cheek / nose / chin sized variations."""
    blendshape_gain_sd: float = 0.25
    """SD of the per-person intensity gain of each blendshape's displacement (how far one
    person's smile goes compared to the template's)."""
    blendshape_noise_m: float = 0.002
    """Peak of the free-form per-blendshape correction inside its attention mask."""
    skin_tone_sd: float = 0.12
    """SD of the per-channel multiplicative skin tone."""
    albedo_noise: float = 0.06
    """Peak of the smooth static albedo variation."""
    wrinkle_depth: float = 0.15
    """Darkening of expression-specific wrinkle stripes inside a blendshape's mask."""
    wrinkle_fraction: float = 0.3
    """Fraction of blendshapes that get dynamic wrinkle detail for a person."""
    wrinkle_cycles: tuple[float, float] = (8.0, 20.0)
    """Range of stripe frequency, cycles per UV side."""
    mean_active_blendshapes: float = 3.0
    """Poisson mean of the number of active blendshapes per frame (sparse expressions)."""
    weight_range: tuple[float, float] = (0.2, 1.0)
    """Range of an active blendshape's weight."""
    yaw_max_deg: float = 60.0
    pitch_max_deg: float = 25.0
    roll_max_deg: float = 15.0
    depth_range_m: tuple[float, float] = (1.0, 1.5)
    """Camera distance of the source frame; the crop normalises it."""
    ambient_range: tuple[float, float] = (0.55, 1.05)
    """Range of the band-0 SH coefficient."""
    light_color_sd: float = 0.08
    """SD of per-channel band-0 deviations (slightly colored light)."""
    directional_sd: float = 0.3
    """SD of the band-1 coefficients (directional light)."""
    band2_sd: float = 0.08
    """SD of the band-2 coefficients."""
    crop_jitter_shift: float = 0.04
    """Crop center jitter as a fraction of the crop side."""
    crop_jitter_scale: float = 0.06
    """Crop scale jitter (relative SD)."""
    source_px: int = 160
    """Side of the rendered source frame the crop is cut from: the crop then scales the face by
    ~0.8 (a mild downsampling, like real video), at half the render cost of 224 px."""
    parsing_target: str = "warped"
    """How eq. 5's targets are made (:data:`PARSING_TARGETS`).  "warped": the source frame's
    parsing map, resampled into the crop like the image.  "crop_render": the true mesh's parsing
    map drawn by the training renderer in the crop camera, at the rigid pose refitted to the true
    landmarks, so eq. 5 is 0 at the true face.  Why "warped": "crop_render" was worse (D 1.568 and
    final 1.512 mm against 1.549 and 1.500).  Measured: docs/experiments.md, 2026-12-15, eq. 5 in
    row D."""


PARSING_TARGETS = ("warped", "crop_render")
"""The values of ``CorpusConfig.parsing_target``."""


@dataclass(frozen=True)
class OptimConfig:
    """Two-stage training (paper section 4, implementation details)."""

    stage1_lr: float = 1e-4
    """Paper: Adam, 1e-4, TrackNet and ModelNet jointly."""
    stage2_lr: float = 1e-5
    """Paper: 1e-5 for ModelNet fine-tuning with TrackNet frozen."""
    stage1_steps: int = 4800
    stage2_steps: int = 1200
    """Paper's stage 2 is ~1/4 of stage 1 (5 h vs 20 h).  A step (2 identities x 4 frames:
    corpus renders, both nets, differentiable render, eq. 7) measured 1.15 s on two threads of a
    quiet 2-core CPU, so 4800 + 1200 steps fill a ~2 h budget; ``--time-budget-min`` is the hard
    stop.  ``make train`` and ``make table1`` pass their own schedule (docs/training.md).
    Measured: docs/experiments.md, 2026-12-14, the first trained weights."""
    identities_per_step: int = 2
    """Identities per step (x N frames).  The paper uses 8; 2 keeps a CPU step under a second."""
    adam_betas: tuple[float, float] = (0.9, 0.999)
    grad_clip_norm: float = 10.0
    """Clip the global gradient norm: the renderer's gradients spike when the face leaves the
    crop early in training."""
    gradient_loss_blendshapes: int = 14
    """Blendshapes per step on which eq. 7 is evaluated (a random subset, different each step):
    an unbiased estimate of its mean at a quarter of the cost of all 56."""
    checkpoint_every: int = 200
    log_every: int = 10
    bf16_autocast: bool = True
    """bf16 autocast for the convolutions, the losses stay float32; a request that training
    honours only where the device computes bf16 natively (``ml_backend.train.precision``)."""


@dataclass(frozen=True)
class TrainingConfig:
    """The whole tree; one instance per training run."""

    dims: NetDims = field(default_factory=NetDims)
    loss: LossWeights = field(default_factory=LossWeights)
    ablation: Ablation = field(default_factory=Ablation)
    corpus: CorpusConfig = field(default_factory=CorpusConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    seed: int = 20200823
    """Training corpus seed (ECCV 2020's first day).  Held-out sets must use another seed."""

    @classmethod
    def from_versioned_dict(cls, data: dict[str, Any], version: int) -> TrainingConfig:
        """:meth:`from_dict` of a config written at ``version`` (see :func:`upgrade_config`)."""
        return cls.from_dict(upgrade_config(data, version))

    def to_dict(self) -> dict[str, Any]:
        """Nested plain dict (tuples become lists) for JSON."""
        return plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainingConfig:
        """Inverse of :meth:`to_dict`; raises :class:`FormatError` on unknown or missing keys."""
        return build_dataclass(cls, data, "config", _NESTED)


_NESTED: dict[str, type] = {
    "dims": NetDims,
    "loss": LossWeights,
    "ablation": Ablation,
    "corpus": CorpusConfig,
    "optim": OptimConfig,
}

DEG = math.pi / 180.0
"""Radians per degree."""
