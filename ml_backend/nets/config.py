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

from ..camera import DEFAULT_DISTANCE_M
from ..errors import FormatError

CONFIG_VERSION = 13
"""Bumped whenever a field changes meaning; stored in checkpoints and model JSON.
2: L_lm compares the 468 dense MediaPipe landmarks (was the 68 iBUG points).
3: ``LossWeights.landmark_refit`` and ``pose_refit`` (a version-2 config reads as both 0,
which trains exactly as version 2 did; see :func:`upgrade_config`).
4: ``NetDims.landmark_lift`` (older configs read it as False: ModelNet's Delta_0^S is its
decoder output alone, as before).
5: ``LossWeights.dynamic_albedo_to_weights`` (older configs read it as 1.0, the full gradient
they trained with).
6: ``LossWeights.parsing_to_weights``, ``albedo_to_encoder`` and
``albedo_correction_to_geometry`` (older configs read them as 1.0, the full gradients they
trained with).
7: ``LossWeights.smoothness_includes_lift`` (older configs read it as True, the default: eq. 6
measures the landmark lift along with ModelNet's prediction, as they trained).
8: ``LossWeights.parsing_to_identity`` (older configs read it as 1.0, the default: eq. 5's full
gradient into the identity correction).
9: ``LossWeights.parsing_to_blendshapes`` (older configs read it as 1.0, the default: eq. 5's
full gradient into the blendshape corrections).
10: ``CorpusConfig.parsing_target`` (older configs read it as "warped", the targets they trained
with).
11: ``LossWeights.parsing_min_facing`` (older configs read it as 0: eq. 5 on every pixel).
12: ``LossWeights.parsing_at_refit_pose`` (older configs read it as False: eq. 5 at TrackNet's
pose).
13: ``LossWeights.parsing_refit_follows_shape`` (older configs read it as False: eq. 5's refitted
pose held fixed)."""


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
    decoder's 128 x 128 layers stay cheap on a CPU (the issue asks for CPU-sized ModelNet)."""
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
    (``ml_backend.landmark_lift``), the identity offset triangulated from the N frames'
    landmark residuals after a rigid pose refit.  Why: from zero-initialised heads the
    frame-averaged features taught D_S no identity in 4250 CPU steps (per-identity part 0.03 mm
    against 1.6 mm); the lift alone takes the held-out neutral error from 2.3 to 0.9 mm
    (8 frames, exact landmarks; FaceMesh's need ``ml_backend.lift_calibration``), and D_S learns the rest as a residual.  False: the paper's D_S alone."""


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
    term from it and the plain L_lm trains the pose only; L_lm's value is unchanged.  Why: after
    2900 CPU steps TrackNet's pose still left 4.8 px RMS landmark error, of which refitting the
    pose removed all but 1.3 px; the plain loss handed those 3.5 px of pose error to ModelNet as
    shape error, and its identity correction stayed uncorrelated with the truth.  Same lambda
    as L_lm: the same quantity, split.  0 restores the paper's single landmark loss."""
    pose_refit: float = 0.002
    """:func:`ml_backend.train.losses.pose_refit_l2` (not in the paper): TrackNet's pose toward
    the refitted pose, squared in units of 3 degrees / 5 mm.  0.002 makes a 1-unit error cost
    what ~1 px of landmark error costs in L_lm ((1 / 128)^2 x 40).  Why: 2900 CPU steps left
    TrackNet near the mean pitch and depth (errors up to 0.35 rad and 9 cm against the refit,
    which matched the true pose), so the landmark loss alone is slow to teach them.  0 turns
    it off."""
    parsing: float = 0.5
    """eq. 5, lambda_pa on the per-frame RMS one-hot difference (~0.1-0.3 when misaligned);
    half of the photometric weight so it guides geometry without fighting the colors."""
    laplacian: float = 1.0e6
    """eq. 6, lambda_sd on the mean squared edge difference of Delta_0^S in m^2: a 0.1 mm
    roughness between neighbours (1e-8 m^2) costs 0.01, a tenth of the photometric term."""
    smoothness_includes_lift: bool = True
    """Whether eq. 6 measures the landmark lift too (``NetDims.landmark_lift``; True, what every
    shipped net trained with), or only what ModelNet's decoder predicts (False).  The lift has
    no weights, so on the sum eq. 6 can only train the decoder, to smooth the lift.  Measured
    in session 7 (session 6's nets, 24 held-out identities): D_S's Delta_0^S is the same for
    every identity (0.02-0.03 mm per identity, against a 2.5-4 mm common offset, mostly a
    translation), and removing it while keeping the lift made the frame error better (row B
    1.539 -> 1.505 mm, final 1.491 -> 1.438).  But retraining rows B-final with False (same
    schedule, 50 x 8 held-out) gave B 1.541 and C 1.525 mm (session 6: 1.546, 1.533) with a
    worse model error (B 1.139 against 1.096), and made eq. 5 hurt: D 1.617, final 1.574 mm
    (session 6: 1.549, 1.500).  Without eq. 6 on the sum, nothing holds back the deformation
    eq. 5 pushes the identity into.  So True stays; False is kept for the record."""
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
    trains both jointly; 1.0 is its full gradient).  Why 0: a dynamic albedo map that is
    always switched on acts as a second static albedo, so the photometric loss rewards turning
    every weight up, which trains the map further -- a loop.  Measured in session 4's Table 1
    runs (held-out probe, 6 identities): with albedo corrections and no eq. 7, the mean
    predicted weight rose from 0.03 (the truth's 0.034) to 0.09, and then the unconstrained
    blendshape corrections grew to 13-23 cm (rows C and D; row B, without albedo corrections,
    stayed at 0.03 and 1 cm).  With 0 the weights learn from the geometry (landmarks, shading,
    parsing) only, and the albedo maps still learn from the weights they are given."""
    parsing_to_weights: float = 0.0
    """Scale of the gradient that eq. 5 (the parsing loss) sends to TrackNet's expression
    weights; the pose and the shape corrections get all of it, and the forward pass is
    unchanged (not in the paper; 1.0 is its full gradient).  Why 0: in session 5's Table 1
    (50 x 8 held-out identities) adding eq. 5 made the 3D frame error 0.108 +- 0.032 mm worse
    and the expression error 0.0443 -> 0.0473, and a gradient probe of that row found eq. 5's
    descent direction raising the weights, even of blendshapes that are truly off, while the
    landmark loss and the L1 lowered them.  The rendered parsing map is then built from a
    second copy of the frame meshes with the weights' gradient scaled
    (``JointModel._parsing_vertices``): one more barycentric pass per step."""
    parsing_to_identity: float = 1.0
    """Scale of the gradient that eq. 5 sends to the identity correction Delta_0^S (not in the
    paper; 1.0 is its full gradient, the default).  The pose, the weights (as
    ``parsing_to_weights`` says) and the blendshape corrections keep theirs; the forward pass
    is unchanged.  Why it exists: session 7's probe (session 6's final row, 12 training-seed
    identities) found eq. 5's descent direction pointing along the common deformation that D_S
    adds to every identity, the one whose removal makes the frame error better (1.491 ->
    1.438 mm on 24 held-out identities), while the landmark term pushed against it.  Applied
    through the same second copy of the frame meshes as ``parsing_to_weights``.  Measured with
    0 (rows D and final retrained on the shipped schedule, 50 x 8 held-out): the final row
    reached 1.460 mm (shipped: 1.500), but row D stayed worse than C (+0.079 +- 0.005 mm), so
    eq. 5's harm in D is elsewhere.  On the Cycles renders (true landmarks) that final row was no
    better than the shipped one (1.777 against 1.774 mm), so 1.0 stays the default."""
    parsing_to_blendshapes: float = 1.0
    """Scale of the gradient that eq. 5 sends to the blendshape corrections F(A_i Delta_i^S)
    (not in the paper; 1.0 is its full gradient, the default).  The pose, the identity and the
    weights keep what their own fields say; the forward pass is unchanged.  Why it exists: in
    session 7's rows, turning eq. 5's identity gradient off left row D's model error at
    1.254 mm against C's 1.101 (frame error +0.079 +- 0.005 mm), so eq. 5 harms row D through
    the only other shape it trains, the blendshape corrections, which row D (no eq. 7) leaves
    free to bend toward each frame's parsing boundaries.  Applied through the same second copy
    of the frame meshes as ``parsing_to_weights``.  Measured with 0 (session 8, rows D and final
    retrained on the shipped schedule, 50 x 8 held-out): D 1.553 mm (+0.020 +- 0.017 against C;
    session 6's D: 1.549), model error 1.160 (1.109), expression error 0.0469 (0.0437), and the
    final row 1.538 (1.500).  Eq. 5 on either shape path alone is worse than on both, so 1.0
    stays the default."""
    parsing_min_facing: float = 0.0
    """Eq. 5 leaves out the pixels whose rendered surface faces the camera less than this
    (cosine of the normal with the direction to the camera; ``RenderOutput.facing``; not in the
    paper: 0 keeps every pixel, the default).  Why it exists: the rendered parsing map has no
    visibility gradient, so at occlusion contours (the face outline, the nose, the chin seen
    from above) eq. 5 moves the grazing surface's vertices instead of the contour; session 8
    found row D's cost per identity correlating with the frames' head pitch (+0.26,
    ``bench/probe_row_change.py``).  0.3 leaves out 4-5 % of the face's pixels.  Measured with
    0.3 (session 8, rows D and final retrained on the shipped schedule, 50 x 8 held-out): D
    1.566 mm (+0.033 +- 0.015 against C) and final 1.504, no better than every pixel (1.549,
    1.500); the same identities lead D's change and it still tracks pitch (+0.21), so the
    contours are not the cause, and 0 stays the default."""
    parsing_at_refit_pose: bool = True
    """Whether eq. 5 renders its parsing map at each frame's refitted pose (the rigid pose that
    best fits the frame's landmarks, ``ml_backend.train.pose_refit``; held fixed unless
    ``parsing_refit_follows_shape``) instead of TrackNet's (False, the paper's).  Eq. 5 then trains the shapes only (at the
    scales the ``parsing_to_*`` fields give); TrackNet's pose learns from the landmark terms and
    the photometric ones.  Why it exists: the same split as ``landmark_refit``.  At TrackNet's
    pose the frames keep several pixels of pose error (session 6's rows: ~2 px RMS landmark
    error at TrackNet's pose against ~0.5 px at the refitted one), and eq. 5's shape gradient
    tries to fix that misalignment with the face's shape; session 8 found row D's cost per
    identity tracking head pitch, the pose TrackNet learns slowest.  Session 9's probe
    (``bench/probe_parsing_pose.py``, at the warm-up) found eq. 5's push on the identity three
    times better aligned with the true identity at the refitted pose (cosine 0.079 against
    0.027).  Costs one more rasterization per frame and step (``FaceRenderer.parsing_map``).
    Measured with True (session 9, float32, rows C and D retrained from one warm-up on the
    shipped schedule, 50 x 8 held-out): D 1.526 mm against C 1.529 (-0.003 +- 0.015; D at
    TrackNet's pose: 1.562, +0.033 +- 0.023), the first variant of eq. 5 that keeps row D level
    with C, but the model error rose (1.198 mm against 1.127 and C's 1.093).  The final row with
    it (session 10, float32, same warm-up and schedule) is worse than without: 1.570 mm against
    1.497 on the synthetic set, and on the Cycles renders 1.841 against 1.774 (true landmarks)
    and 2.929 against 2.901 (FaceMesh's); row D with it is no better than without on those
    renders either (1.847 against 1.834, 2.936 against 2.920).  The cause was the fixed pose,
    and ``parsing_refit_follows_shape`` removes it; with both (session 11) the Table 1 rows are
    monotone on every held-out set, so True is the default, and the shipped nets train with it."""
    parsing_refit_follows_shape: bool = True
    """With ``parsing_at_refit_pose``: whether eq. 5's refitted pose follows the shapes to first
    order (``ml_backend.train.pose_refit.refit_pose_response``: one Gauss-Newton step in the
    graph) instead of being held fixed (False).  Why it exists: with the pose held fixed, eq. 5's
    shape gradient keeps its rigid part, which a pose change would absorb, and session 10 found
    the shapes of rows D and final at the refitted pose drifted rigidly by about 1 cm (frame
    shapes' unaligned offset from the truth y -10 to -11 mm, z -8 to -14 mm, against 1-2 mm at
    TrackNet's pose; ``bench/probe_training.py``), with TrackNet's translation following.  With
    the pose following, eq. 5 has no gradient along a rigid move of the shapes.  Measured
    (session 10, float32, row D from the shared warm-up on the shipped schedule, 50 x 8
    held-out): D 1.497 mm against C 1.529 (-0.032 +- 0.003), model error 1.119, the drift gone
    (y -1.85 mm); on the Cycles renders D is better than C on both sets (-0.036 +- 0.007 and
    -0.021 +- 0.006 mm).  The final row with both (session 11, same warm-up and schedule): 1.470
    mm against 1.497 at TrackNet's pose (-0.027 +- 0.018), so every row of Table 1 is better than
    the one above (final -0.027 +- 0.003 against D); on the Cycles renders 1.796 against 1.774
    (+0.022 +- 0.023, true landmarks) and 2.908 against 2.904 (FaceMesh's, each row through its
    own calibration), and there too every row is better than the one above.  True, the
    default: the shipped nets are that final row."""
    albedo_correction_to_geometry: float = 0.0
    """Scale of the gradient the photometric terms send to the geometry (pose, shapes, weights)
    through the spatial gradient of the albedo *corrections* Delta_0^R and Delta_i^R, that is
    the pull to slide the mesh until the image lines up with them (not in the paper; 1.0 is
    its full gradient).  The prior R_0^t keeps that pull in full, and the shading's gradient
    is untouched.  Why 0: the corrections are fitted to the images through the current
    geometry, so lining the geometry up with them is circular -- it pulls the mesh toward
    wherever it already was when the texture was learned -- while R_0^t, shared by every
    face, says where the lips and brows are on the template.  Measured in session 6's Table 1
    (50 x 8 held-out identities) with the encoder already protected
    (``albedo_to_encoder``): row C was 0.030 +- 0.004 mm worse than row B in frame error
    (model error 1.096 -> 1.119 mm, expression error 0.0441 -> 0.0450) although its
    photometric error was lower.  The renderer samples the corrections a second time
    (``FaceRenderer.forward``'s ``albedo_detail_uv``)."""
    albedo_to_encoder: float = 0.0
    """Scale of the gradient the albedo decoder D_R sends into ModelNet's shared encoder (not
    in the paper, which trains both decoders through it; 1.0 is its full gradient).  Why 0:
    in session 5's Table 1 adding the albedo corrections (row C) made the personalized
    neutral and blendshapes 0.037 mm worse (1.096 -> 1.133 mm) and the frame error 0.017 +-
    0.004 mm worse, while the photometric error did not improve: the photometric loss's
    direct gradient through D_R steered the features the shape decoder reads.  With 0 the
    encoder learns from the shape losses only; D_R reads those features and trains at full
    strength."""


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
    """How eq. 5's targets are made (:data:`PARSING_TARGETS`).  "warped" (what every net up to
    session 8 trained with): the source frame's parsing map, resampled into the crop like the
    image.  "crop_render": the true mesh's parsing map drawn by the training renderer in the crop
    camera, at the rigid pose refitted to the true landmarks, so eq. 5 is 0 at the true face.
    Why: session 8's probe (``bench/probe_parsing_at_truth.py``) found the warped target leaves
    eq. 5 at 0.06-0.08 at the true face and pose, with a gradient of norm 1.5-3.4 there that is
    mostly per-frame edge noise, ten times its slope along the true identity direction (0.13-
    0.20 at the template).  Measured with "crop_render" (session 8, rows D and final retrained
    on the shipped schedule, 50 x 8 held-out): D 1.568 mm (+0.035 +- 0.013 against C) and final
    1.512, both worse than with "warped" (1.549, 1.500), so "warped" stays the default."""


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
    corpus renders, both nets, differentiable render, eq. 7) measured 1.15 s on two threads with
    the 2-core CPU quiet (steps 180-280 of the session's 350-step run; 6-30 s while four other
    jobs shared it), so 4800 + 1200 steps fill the ~2 h budget of ``make train``;
    ``--time-budget-min`` is the hard stop."""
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
        return _to_plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainingConfig:
        """Inverse of :meth:`to_dict`; raises :class:`FormatError` on unknown or missing keys."""
        return _build(cls, data, "config")


OLDEST_READABLE_CONFIG = 2
"""Configs from this version on can be upgraded (older ones predate the 468-point L_lm)."""


def upgrade_config(data: dict[str, Any], version: int) -> dict[str, Any]:
    """A config dict written at ``version`` as a :data:`CONFIG_VERSION` dict (a new dict).

    Version 2 had no landmark refit: its two weights read as 0, which trains as version 2 did.
    Versions 2-3 had no landmark lift: ``dims.landmark_lift`` reads as False.
    Versions 2-4 trained eq. 2's full gradient into the weights: ``loss.dynamic_albedo_to_weights``
    reads as 1.0.
    Versions 2-5 trained eq. 5's full gradient into the weights, D_R's into the encoder and
    the albedo corrections' into the geometry: ``loss.parsing_to_weights``,
    ``loss.albedo_to_encoder`` and ``loss.albedo_correction_to_geometry`` read as 1.0.
    Versions 4-6 applied eq. 6 to the lift as well: ``loss.smoothness_includes_lift`` reads as True.
    Versions 2-7 trained eq. 5's full gradient into the identity: ``loss.parsing_to_identity`` reads as 1.0.
    Versions 2-8 trained it into the blendshape corrections: ``loss.parsing_to_blendshapes`` reads as 1.0.
    Versions 2-9 drew eq. 5's targets from the source frame: ``corpus.parsing_target`` reads as "warped".
    Versions 2-10 applied eq. 5 to every pixel: ``loss.parsing_min_facing`` reads as 0.
    Versions 2-11 rendered eq. 5 at TrackNet's pose: ``loss.parsing_at_refit_pose`` reads as False.
    Versions 2-12 held eq. 5's refitted pose fixed: ``loss.parsing_refit_follows_shape`` reads as False.
    Raises :class:`FormatError` for versions that cannot be upgraded.
    """
    if not OLDEST_READABLE_CONFIG <= version <= CONFIG_VERSION:
        raise FormatError(
            f"config version {version} cannot be read (this FacePersona reads {OLDEST_READABLE_CONFIG} to "
            f"{CONFIG_VERSION}); retrain the model"
        )
    out = {**data}
    if version < 3 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "landmark_refit": 0.0, "pose_refit": 0.0}
    if version < 4 and isinstance(out.get("dims"), dict):
        out["dims"] = {**out["dims"], "landmark_lift": False}
    if version < 5 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "dynamic_albedo_to_weights": 1.0}
    if version < 6 and isinstance(out.get("loss"), dict):
        routed = ("parsing_to_weights", "albedo_to_encoder", "albedo_correction_to_geometry")
        out["loss"] = {**out["loss"], **dict.fromkeys(routed, 1.0)}
    if version < 7 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "smoothness_includes_lift": True}
    if version < 8 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_to_identity": 1.0}
    if version < 9 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_to_blendshapes": 1.0}
    if version < 10 and isinstance(out.get("corpus"), dict):
        out["corpus"] = {**out["corpus"], "parsing_target": "warped"}
    if version < 11 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_min_facing": 0.0}
    if version < 12 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_at_refit_pose": False}
    if version < 13 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_refit_follows_shape": False}
    return out


def _to_plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_plain(v) for v in value]
    return value


def _build(kind: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise FormatError(f"{where}: expected an object, got {type(data).__name__}; re-export the model")
    fields = {f.name: f for f in dataclasses.fields(kind)}
    unknown = set(data) - set(fields)
    missing = set(fields) - set(data)
    if unknown or missing:
        raise FormatError(
            f"{where}: unknown keys {sorted(unknown)}, missing keys {sorted(missing)}; the file was "
            "written by another version of FacePersona: retrain or re-export it"
        )
    values: dict[str, Any] = {}
    for name in fields:
        raw = data[name]
        sub = _NESTED.get(name)
        if sub is not None:
            values[name] = _build(sub, raw, f"{where}.{name}")
        elif isinstance(raw, list):
            values[name] = tuple(raw)
        else:
            values[name] = raw
    return kind(**values)


_NESTED: dict[str, type] = {
    "dims": NetDims,
    "loss": LossWeights,
    "ablation": Ablation,
    "corpus": CorpusConfig,
    "optim": OptimConfig,
}

DEG = math.pi / 180.0
"""Radians per degree."""
