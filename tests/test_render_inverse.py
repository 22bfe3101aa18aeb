"""Inverse rendering: a random head pose and SH lighting recovered from a rendered image.

The template face is rendered at a random pose and lighting; pose and SH are then fitted by
gradient descent (Adam) on the photometric error alone, starting from the default frontal
pose and neutral light.  Visibility is not differentiable, so the gradients come from the
shading and texture inside the face only.  SH coefficients are identifiable only through
the normals the face shows (a frontal hemisphere), so lighting is checked on the shading it
produces, not coefficient by coefficient.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("numba")

from ml_backend import template  # noqa: E402
from ml_backend.model.camera import DEFAULT_DISTANCE_M  # noqa: E402
from ml_backend.render.pose import pose_to_camera  # noqa: E402
from ml_backend.render.renderer import FaceRenderer  # noqa: E402
from ml_backend.render.shading import neutral_sh  # noqa: E402

SIZE = 64
STEPS = 200
ROTATION_TOL_RAD = 0.01
TRANSLATION_XY_TOL_M = 0.001
TRANSLATION_Z_TOL_M = 0.005
LANDMARK_WEIGHT = 1e-3
"""Weight of the mean squared landmark error (pixels^2) relative to the photometric term."""
SHADING_MEAN_TOL = 0.015
SHADING_P95_TOL = 0.04
"""Mean and 95th-percentile absolute error of the fitted shading (irradiance) inside the mask
(the target shading spans about +-0.6 around its mean)."""


def _fit(seed: int, max_rotation_rad: float, steps: int = STEPS, landmark_weight: float = 0.0) -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # OpenMP spin-waiting slows small ops on a busy 2-core CPU
    try:
        _fit_and_check(seed, max_rotation_rad, steps, landmark_weight)
    finally:
        torch.set_num_threads(threads)


def test_pose_and_lighting_recovered_by_gradient_descent() -> None:
    _fit(seed=3, max_rotation_rad=0.25)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [11, 17, 23, 29])
def test_pose_and_lighting_recovered_more_seeds(seed: int) -> None:
    # Photometric error alone leaves pitch and vertical translation nearly degenerate for
    # some seeds (seed 17 stalls at 0.02 rad); the 68 projected landmarks, as in the
    # paper's L_lm, remove that.
    _fit(seed=seed, max_rotation_rad=0.25, steps=STEPS, landmark_weight=LANDMARK_WEIGHT)


def _fit_and_check(seed: int, max_rotation_rad: float, steps: int, landmark_weight: float) -> None:
    face = template.load()
    renderer = FaceRenderer.from_template(face, size_px=SIZE)
    vertices = torch.as_tensor(np.array(face.neutral))[None]
    albedo = torch.as_tensor(np.array(face.albedo)).permute(2, 0, 1)
    gen = torch.Generator().manual_seed(seed)
    euler_true = (torch.rand(1, 3, generator=gen) * 2 - 1) * max_rotation_rad
    offset = (torch.rand(1, 3, generator=gen) * 2 - 1) * torch.tensor([0.01, 0.01, 0.05])
    translation_true = torch.tensor([[0.0, 0.0, DEFAULT_DISTANCE_M]]) + offset
    sh_true = (
        neutral_sh(1, device="cpu", dtype=torch.float32) + (torch.rand(1, 27, generator=gen) * 2 - 1) * 0.2
    )
    with torch.no_grad():
        target = renderer(pose_to_camera(vertices, euler_true, translation_true), albedo, sh_true)

    euler = torch.zeros(1, 3, requires_grad=True)
    translation = torch.tensor([[0.0, 0.0, DEFAULT_DISTANCE_M]], requires_grad=True)
    sh = neutral_sh(1, device="cpu", dtype=torch.float32).requires_grad_()
    optimizer = torch.optim.Adam(
        [
            {"params": [euler], "lr": 0.01},
            {"params": [translation], "lr": 0.002},
            {"params": [sh], "lr": 0.01},
        ]
    )
    schedule = torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=[steps * 3 // 4], gamma=0.2)
    for _ in range(steps):
        optimizer.zero_grad()
        out = renderer(pose_to_camera(vertices, euler, translation), albedo, sh)
        loss = (out.image - target.image).square().sum(1).mean()
        if landmark_weight:
            loss = loss + landmark_weight * (out.landmarks68 - target.landmarks68).square().sum(-1).mean()
        loss.backward()
        optimizer.step()
        schedule.step()

    assert (euler - euler_true).abs().max() < ROTATION_TOL_RAD
    assert (translation - translation_true)[0, :2].abs().max() < TRANSLATION_XY_TOL_M
    assert (translation - translation_true)[0, 2].abs() < TRANSLATION_Z_TOL_M
    with torch.no_grad():
        fitted = renderer(pose_to_camera(vertices, euler, translation), albedo, sh)
    both = (fitted.mask * target.mask).bool().expand(-1, 3, -1, -1)
    assert both.sum() > 0.5 * target.mask.sum() * 3
    error = (fitted.shading - target.shading)[both].abs()
    assert error.mean() < SHADING_MEAN_TOL
    assert error.quantile(0.95) < SHADING_P95_TOL
