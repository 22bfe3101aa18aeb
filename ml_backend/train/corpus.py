"""Synthetic training corpus: personalized identities rendered in N frames, deterministic from a seed.

Each sample is one identity made from the template (paper section 3.2's model family):

* a smooth random identity correction Delta_0^S (UV field, ``CorpusConfig.identity_grid`` control
  points, mapped to vertices with F);
* per-blendshape corrections: a per-person intensity gain of the template displacement plus a
  smooth free-form field inside the attention mask A_i;
* albedo: the template's R_0 times a skin tone plus a smooth variation (static), and for a
  fraction of the blendshapes wrinkle-like stripes inside A_i (dynamic, eq. 2);

and N frames of it with sparse random expressions, head poses (yaw up to +-60 deg), SH
lighting and random smooth backgrounds, rendered by the project's renderer into a source frame
and cut out with the shared crop convention (``ml_backend.video.crops``) plus crop jitter.
Sample ``i`` of seed ``s`` depends only on ``(s, i)``.  Ground truth (weights, pose, personalized
neutral and blendshapes, albedo, per-frame meshes, landmarks) is kept for evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ..errors import InputError
from ..model.regions import NUM_REGIONS
from ..model.uvmap import bilinear_stencil
from ..nets.config import DEG, PARSING_TARGETS, CorpusConfig, NetDims
from ..render.pose import pose_to_camera
from ..render.projection import project
from ..render.renderer import FaceRenderer
from ..template import Template
from ..video.crops import apply_crop, compose, crop_transform, transform_points
from .pose_refit import refit_pose

MAX_ACTIVE_BLENDSHAPES = 8
"""At most this many blendshapes are active in one frame (the Poisson draw is clipped)."""
WRINKLE_SHARPNESS = 4.0
"""Stripes are ``((1 + sin) / 2) ** sharpness``: thin dark lines rather than a sine wave."""
WRINKLE_TINT = (1.0, 1.15, 1.3)
"""Wrinkles darken blue and green a little more than red (blood-rich folds)."""
TRANSLATION_XY_M = 0.02
"""Half-range of the face's lateral offset in the source frame (meters)."""
BACKGROUND_GRID = 4
"""Control grid of the smooth random backgrounds."""
CROP_REFIT_ITERATIONS = 12
"""Levenberg-Marquardt iterations of the crop-camera pose behind "crop_render" parsing targets
(``CorpusConfig.parsing_target``).  From the source camera's pose, 8 iterations brought 160
frames of 40 identities (yaw up to 60 degrees) to a mean landmark residual of at most 0.19 px
(median 0.04; 4 iterations: up to 1.4 px); 12 leave a margin.  The refit is most of the cost
(~0.04 s per identity of 4 frames)."""
CROP_REFIT_MAX_PX = 0.5
"""A frame whose refitted pose leaves a larger mean landmark residual (px) keeps the warped
parsing target instead (a non-converged refit would draw the face in the wrong place)."""
BACKGROUND_VARIATION = 0.35
"""Amplitude of the background's smooth variation around its base color."""


@dataclass(frozen=True)
class Identity:
    """Ground truth of one synthetic person (numpy, float32).

    neutral: (V, 3) m, personalized neutral S_0 + F(Delta_0^S).
    blendshapes: (K, V, 3) m, personalized absolute blendshapes S_i + F(Delta_0^S) + correction.
    albedo: (U, U, 3) static albedo in [0, 1]; dynamic: (K, U, U, 3) Delta_i^R (signed).
    """

    neutral: np.ndarray
    blendshapes: np.ndarray
    albedo: np.ndarray
    dynamic: np.ndarray


@dataclass(frozen=True)
class Sample:
    """One identity in N frames: network inputs, training targets and ground truth.

    images: (N, P, P, 3) crops in [0, 1]; landmarks468: (N, 468, 2) crop pixels (the MediaPipe
    vertices, targets of L_lm); landmarks68: (N, 68, 2) crop pixels (iBUG, for NME only);
    parsing: (N, R, P, P) per-region probabilities (targets of eq. 5);
    weights: (N, K); euler_rad: (N, 3); translation_m: (N, 3) source-camera frame;
    sh: (N, 27); crops: (N, 2, 3) source px -> crop px; vertices: (N, V, 3) m unposed
    per-frame meshes (Blender frame); identity: :class:`Identity`.
    """

    images: np.ndarray
    landmarks468: np.ndarray
    landmarks68: np.ndarray
    parsing: np.ndarray
    weights: np.ndarray
    euler_rad: np.ndarray
    translation_m: np.ndarray
    sh: np.ndarray
    crops: np.ndarray
    vertices: np.ndarray
    identity: Identity


def smooth_field(rng: np.random.Generator, grid: int, size: int, channels: int) -> np.ndarray:
    """A smooth random field (size, size, channels) with max |value| = 1 (bicubic control grid)."""
    control = rng.standard_normal((grid, grid, channels)).astype(np.float32)
    field = cv2.resize(control, (size, size), interpolation=cv2.INTER_CUBIC).reshape(size, size, channels)
    return field / max(float(np.abs(field).max()), 1e-6)


def _wrinkles(rng: np.random.Generator, size: int, cycles: tuple[float, float]) -> np.ndarray:
    """Oriented thin stripes (size, size) in [0, 1]."""
    u, v = np.meshgrid((np.arange(size) + 0.5) / size, (np.arange(size) + 0.5) / size)
    angle = rng.uniform(0.0, np.pi)
    frequency = rng.uniform(*cycles)
    phase = rng.uniform(0.0, 2.0 * np.pi)
    wave = np.sin(2.0 * np.pi * frequency * (u * np.cos(angle) + v * np.sin(angle)) + phase)
    return (0.5 * (1.0 + wave)) ** WRINKLE_SHARPNESS


def uv_sampler(template: Template) -> tuple[np.ndarray, np.ndarray]:
    """F's stencil for the template: texel indices (V, 4) and weights (V, 4) (``uvmap.bilinear_stencil``)."""
    size = template.albedo.shape[0]
    index, weight = bilinear_stencil(template.uv, size, size)
    return index, weight.astype(np.float32)


def apply_uv_sampler(maps: np.ndarray, sampler: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """F on a stack of maps (..., U, U, C) -> (..., V, C) with a precomputed stencil."""
    index, weight = sampler
    flat = maps.reshape(*maps.shape[:-3], -1, maps.shape[-1])
    return np.einsum("...vkc,vk->...vc", flat[..., index, :], weight)


def make_identity(
    template: Template, cfg: CorpusConfig, rng: np.random.Generator, sampler: tuple[np.ndarray, np.ndarray]
) -> Identity:
    """Draw one person's ground-truth model from the template (see the module docstring).

    ``sampler``: :func:`uv_sampler` of the template.
    """
    k = template.num_blendshapes
    size = template.albedo.shape[0]
    shape0 = smooth_field(rng, cfg.identity_grid, size, 3) * cfg.identity_shape_m
    neutral = template.neutral + apply_uv_sampler(shape0, sampler)
    gains = rng.normal(0.0, cfg.blendshape_gain_sd, size=k).astype(np.float32)
    noise = (
        np.stack([smooth_field(rng, cfg.identity_grid, size, 3) for _ in range(k)]) * cfg.blendshape_noise_m
    )
    local = apply_uv_sampler(noise * template.masks[..., None], sampler)
    blendshapes = (neutral[None] + (1.0 + gains[:, None, None]) * template.deltas + local).astype(np.float32)
    tone = rng.normal(1.0, cfg.skin_tone_sd, size=3).astype(np.float32)
    variation = smooth_field(rng, cfg.identity_grid, size, 3) * cfg.albedo_noise
    albedo = np.clip(template.albedo * tone + variation, 0.0, 1.0).astype(np.float32)
    dynamic = np.zeros((k, size, size, 3), np.float32)
    tint = np.asarray(WRINKLE_TINT, np.float32)
    for i in np.flatnonzero(rng.random(k) < cfg.wrinkle_fraction):
        stripes = _wrinkles(rng, size, cfg.wrinkle_cycles) * template.masks[i]
        dynamic[i] = -cfg.wrinkle_depth * stripes[..., None] * tint
    return Identity(neutral, blendshapes, albedo, dynamic)


def sparse_weights(rng: np.random.Generator, k: int, cfg: CorpusConfig) -> np.ndarray:
    """(K,) sparse expression weights: Poisson many active, each uniform in ``weight_range``."""
    weights = np.zeros(k, np.float32)
    active = min(int(rng.poisson(cfg.mean_active_blendshapes)), MAX_ACTIVE_BLENDSHAPES, k)
    chosen = rng.choice(k, size=active, replace=False)
    weights[chosen] = rng.uniform(*cfg.weight_range, size=active)
    return weights


def random_sh(rng: np.random.Generator, cfg: CorpusConfig) -> np.ndarray:
    """(27,) channel-major SH lighting: bright ambient, a directional band 1, a weak band 2."""
    sh = np.zeros((3, 9), np.float32)
    sh[:, 0] = rng.uniform(*cfg.ambient_range) + rng.normal(0.0, cfg.light_color_sd, size=3)
    sh[:, 1:4] = rng.normal(0.0, cfg.directional_sd, size=3)
    sh[:, 4:] = rng.normal(0.0, cfg.band2_sd, size=5)
    return sh.reshape(-1)


def random_pose(rng: np.random.Generator, cfg: CorpusConfig) -> tuple[np.ndarray, np.ndarray]:
    """Blender 'XYZ' Euler (pitch about X, roll about Y, yaw about Z) rad and camera translation m."""
    euler = np.array(
        [
            rng.uniform(-cfg.pitch_max_deg, cfg.pitch_max_deg) * DEG,
            rng.uniform(-cfg.roll_max_deg, cfg.roll_max_deg) * DEG,
            rng.uniform(-cfg.yaw_max_deg, cfg.yaw_max_deg) * DEG,
        ],
        np.float32,
    )
    translation = np.array(
        [
            rng.uniform(-TRANSLATION_XY_M, TRANSLATION_XY_M),
            rng.uniform(-TRANSLATION_XY_M, TRANSLATION_XY_M),
            rng.uniform(*cfg.depth_range_m),
        ],
        np.float32,
    )
    return euler, translation


def random_background(rng: np.random.Generator, size: int) -> np.ndarray:
    """(size, size, 3) smooth random background in [0, 1]."""
    base = rng.uniform(0.05, 0.95, size=3).astype(np.float32)
    field = smooth_field(rng, BACKGROUND_GRID, size, 3) * BACKGROUND_VARIATION
    return np.clip(base + field, 0.0, 1.0)


def jitter(rng: np.random.Generator, cfg: CorpusConfig, size: int) -> np.ndarray:
    """(2, 3) similarity about the crop center: scale jitter and shift jitter (crop px)."""
    scale = float(np.exp(rng.normal(0.0, cfg.crop_jitter_scale)))
    shift = rng.uniform(-cfg.crop_jitter_shift, cfg.crop_jitter_shift, size=2) * size
    center = size / 2.0
    return np.array(
        [[scale, 0.0, center - scale * center + shift[0]], [0.0, scale, center - scale * center + shift[1]]]
    )


class SyntheticCorpus:
    """Deterministic synthetic samples: ``corpus[i]`` is the same :class:`Sample` for a given seed.

    Args:
        template: the prior (``ml_backend.template.load()``).
        corpus: corpus settings; dims: ``image_px`` is the crop size fed to the nets.
        seed: corpus seed; held-out sets must use a seed never used for training.
        frames: frames per identity (default ``corpus.frames_per_identity``).
    """

    def __init__(
        self, template: Template, corpus: CorpusConfig, dims: NetDims, seed: int, frames: int | None = None
    ) -> None:
        if template.num_blendshapes != dims.num_blendshapes:
            raise InputError(
                f"corpus: template has {template.num_blendshapes} blendshapes, the nets expect "
                f"{dims.num_blendshapes}; set NetDims.num_blendshapes to match"
            )
        self.template = template
        self.cfg = corpus
        self.crop_px = dims.image_px
        self.seed = int(seed)
        self.frames = corpus.frames_per_identity if frames is None else int(frames)
        if self.frames < 1:
            raise InputError(f"corpus: frames per identity must be >= 1, got {self.frames}")
        if corpus.parsing_target not in PARSING_TARGETS:
            raise InputError(
                f"corpus: parsing_target {corpus.parsing_target!r} is not one of {PARSING_TARGETS}"
            )
        self.sampler = uv_sampler(template)
        self.renderer = FaceRenderer.from_template(template, size_px=corpus.source_px)
        self.crop_renderer = None
        if corpus.parsing_target == "crop_render":
            self.crop_renderer = FaceRenderer.from_template(template, size_px=self.crop_px)

    def __getitem__(self, index: int) -> Sample:
        rng = np.random.default_rng([self.seed, int(index)])
        identity = make_identity(self.template, self.cfg, rng, self.sampler)
        k = self.template.num_blendshapes
        n = self.frames
        weights = np.stack([sparse_weights(rng, k, self.cfg) for _ in range(n)])
        poses = [random_pose(rng, self.cfg) for _ in range(n)]
        euler = np.stack([p[0] for p in poses])
        translation = np.stack([p[1] for p in poses])
        sh = np.stack([random_sh(rng, self.cfg) for _ in range(n)])
        deltas = identity.blendshapes - identity.neutral[None]
        vertices = identity.neutral[None] + np.einsum("nk,kvc->nvc", weights, deltas)  # eq. 1, ground truth
        albedo = np.clip(identity.albedo[None] + np.einsum("nk,khwc->nhwc", weights, identity.dynamic), 0, 1)
        source = self.cfg.source_px
        backgrounds = np.stack([random_background(rng, source) for _ in range(n)])
        with torch.no_grad():
            cam = pose_to_camera(
                torch.from_numpy(vertices), torch.from_numpy(euler), torch.from_numpy(translation)
            )
            out = self.renderer(
                cam,
                torch.from_numpy(albedo).permute(0, 3, 1, 2),
                torch.from_numpy(sh),
                background=torch.from_numpy(backgrounds).permute(0, 3, 1, 2),
            )
        frames = out.image.clamp(0.0, 1.0).permute(0, 2, 3, 1).numpy()
        parsing_src = out.parsing.permute(0, 2, 3, 1).numpy()
        lm468 = out.landmarks468.numpy()
        lm68 = out.landmarks68.numpy()
        images, parsing, landmarks, dense, crops = [], [], [], [], []
        for f in range(n):
            matrix = compose(jitter(rng, self.cfg, self.crop_px), crop_transform(lm468[f], self.crop_px))
            images.append(apply_crop(np.ascontiguousarray(frames[f]), matrix, self.crop_px))
            warped = apply_crop(np.ascontiguousarray(parsing_src[f]), matrix, self.crop_px)
            outside = warped.sum(-1) < 1.0 - 1e-3  # texels the source does not cover: background
            warped[outside, 0] += 1.0 - warped[outside].sum(-1)
            parsing.append(warped.reshape(self.crop_px, self.crop_px, NUM_REGIONS).transpose(2, 0, 1))
            landmarks.append(transform_points(lm68[f], matrix))
            dense.append(transform_points(lm468[f], matrix))
            crops.append(matrix)
        if self.crop_renderer is not None:
            parsing = self._crop_parsing(vertices, euler, translation, np.stack(dense), parsing)
        return Sample(
            images=np.stack(images).astype(np.float32),
            landmarks468=np.stack(dense).astype(np.float32),
            landmarks68=np.stack(landmarks).astype(np.float32),
            parsing=np.stack(parsing).astype(np.float32),
            weights=weights,
            euler_rad=euler,
            translation_m=translation,
            sh=sh,
            crops=np.stack(crops),
            vertices=vertices.astype(np.float32),
            identity=identity,
        )

    def _crop_parsing(
        self,
        vertices: np.ndarray,
        euler: np.ndarray,
        translation: np.ndarray,
        landmarks_px: np.ndarray,
        warped: list[np.ndarray],
    ) -> list[np.ndarray]:
        """Eq. 5's targets drawn in the crop camera ("crop_render", ``CorpusConfig.parsing_target``).

        Args:
            vertices: (N, V, 3) m true unposed frames; euler, translation: (N, 3) source-camera
                poses (the refit's start); landmarks_px: (N, 468, 2) true crop landmarks;
                warped: N (R, P, P) warped targets, kept for frames whose refit does not converge.

        Returns:
            N (R, P, P) float32 parsing maps: the crop renderer's, at the pose that puts the true
            mesh's landmark vertices on ``landmarks_px``.
        """
        renderer = self.crop_renderer
        points = torch.from_numpy(vertices).double()
        target = torch.from_numpy(landmarks_px).double()
        fit_e, fit_t = refit_pose(
            points[:, renderer.landmarks468_idx],
            torch.from_numpy(euler).double(),
            torch.from_numpy(translation).double(),
            target,
            renderer.k.double(),
            iterations=CROP_REFIT_ITERATIONS,
        )
        with torch.no_grad():
            cam = pose_to_camera(points, fit_e, fit_t)
            residual = (project(cam[:, renderer.landmarks468_idx], renderer.k.double()) - target).norm(dim=-1)
            albedo = torch.full((3, 2, 2), 0.5)  # unused: the parsing map only
            out = renderer(cam.float(), albedo, torch.zeros(len(vertices), 27))
        drawn = out.parsing.numpy().astype(np.float32)
        converged = residual.mean(dim=-1).numpy() <= CROP_REFIT_MAX_PX
        return [drawn[f] if converged[f] else warped[f] for f in range(len(vertices))]


@dataclass(frozen=True)
class Batch:
    """B samples as torch tensors for training: images (B, N, 3, P, P), landmarks468 (B, N, 468, 2)
    (the dense MediaPipe landmarks, what the front end's FaceMesh gives at run time), parsing
    (B, N, R, P, P)."""

    images: torch.Tensor
    landmarks468: torch.Tensor
    parsing: torch.Tensor


def collate(samples: list[Sample], device: torch.device) -> Batch:
    """Stack samples into a training :class:`Batch` on ``device`` (targets only, no ground truth)."""
    images = torch.from_numpy(np.stack([s.images for s in samples])).permute(0, 1, 4, 2, 3)
    return Batch(
        images=images.contiguous().to(device),
        landmarks468=torch.from_numpy(np.stack([s.landmarks468 for s in samples])).to(device),
        parsing=torch.from_numpy(np.stack([s.parsing for s in samples])).to(device),
    )
