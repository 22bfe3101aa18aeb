"""Landmark pose refit: recovers a known pose, never worsens a start, splits L_lm's gradient."""

from __future__ import annotations

import math

import pytest
import torch

from ml_backend.errors import FormatError, InputError
from ml_backend.nets.config import CONFIG_VERSION, LossWeights, TrainingConfig, upgrade_config
from ml_backend.render.pose import pose_to_camera
from ml_backend.render.projection import intrinsics_tensor, project
from ml_backend.train import losses
from ml_backend.train.pose_refit import refit_pose, refit_pose_response, reprojection_residuals

SIZE_PX = 128
DISTANCE_M = 1.2


def _face_points(count: int = 60) -> torch.Tensor:
    """(1, L, 3) points on a face-sized ellipsoid cap (Blender frame: -Y toward the camera)."""
    gen = torch.Generator().manual_seed(3)
    u = torch.rand(count, generator=gen) * 2 - 1
    v = torch.rand(count, generator=gen) * 2 - 1
    depth = 0.04 * (1 - 0.5 * (u * u + v * v))
    return torch.stack([0.07 * u, -depth, 0.09 * v], dim=-1).unsqueeze(0)


def _pose(euler: list[float], shift: list[float]) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.tensor([euler]), torch.tensor([shift])


def test_refit_recovers_a_known_pose_from_a_wrong_start() -> None:
    k = intrinsics_tensor(SIZE_PX, device=torch.device("cpu"), dtype=torch.float32)
    points = _face_points()
    true_euler, true_shift = _pose([0.25, -0.1, 0.4], [0.01, -0.02, DISTANCE_M])
    target = project(pose_to_camera(points, true_euler, true_shift), k)
    start_euler, start_shift = _pose([0.0, 0.0, 0.2], [0.0, 0.0, DISTANCE_M + 0.1])
    euler, shift = refit_pose(points, start_euler, start_shift, target, k, iterations=30)
    assert torch.allclose(euler, true_euler, atol=2e-3)
    assert torch.allclose(shift, true_shift, atol=2e-3)
    assert not euler.requires_grad


def test_refit_pose_response_answers_a_rigid_move_of_the_points() -> None:
    """The followed pose equals the refit, and what is rendered at it does not see a rigid move
    of the points (the fixed pose does); a non-rigid change still has a gradient."""
    k = intrinsics_tensor(SIZE_PX, device=torch.device("cpu"), dtype=torch.float64)
    points = _face_points().double()
    noise = torch.randn(
        (*points.shape[:2], 2), generator=torch.Generator().manual_seed(5), dtype=torch.float64
    )
    true_euler, true_shift = (t.double() for t in _pose([0.25, -0.1, 0.4], [0.01, -0.02, DISTANCE_M]))
    target = project(pose_to_camera(points, true_euler, true_shift), k) + 0.5 * noise
    euler, shift = refit_pose(points, true_euler, true_shift, target, k, iterations=30)
    probe = torch.randn(
        (*points.shape[:2], 2), generator=torch.Generator().manual_seed(6), dtype=torch.float64
    )

    def rendered_gradient(follow: bool, direction: torch.Tensor) -> float:
        amount = torch.zeros((), dtype=torch.float64, requires_grad=True)
        moved = points + amount * direction
        pose = refit_pose_response(moved, euler, shift, target, k) if follow else (euler, shift)
        (project(pose_to_camera(moved, *pose), k) * probe).sum().backward()
        return float(amount.grad)

    followed = refit_pose_response(points, euler, shift, target, k)
    torch.testing.assert_close(followed[0], euler)
    torch.testing.assert_close(followed[1], shift)
    centre = points.mean(1, keepdim=True)
    spin = torch.linalg.cross(
        torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand_as(points), points - centre
    )
    for rigid in (torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand_as(points), spin):
        fixed, follows = rendered_gradient(False, rigid), rendered_gradient(True, rigid)
        assert abs(follows) < 1e-3 * abs(fixed), (fixed, follows)
    bulge = torch.zeros_like(points)
    bulge[..., 1] = -((points[..., 0] / 0.07) ** 2)  # the cheeks forward, the middle not
    assert abs(rendered_gradient(True, bulge)) > 1e-2 * abs(rendered_gradient(False, bulge))
    with pytest.raises(InputError, match="refit_pose_response"):
        refit_pose_response(points, euler, shift, target[:, :3], k)


def test_refit_never_worsens_the_start_and_checks_shapes() -> None:
    k = intrinsics_tensor(SIZE_PX, device=torch.device("cpu"), dtype=torch.float32)
    points = _face_points()
    euler0, shift0 = _pose([0.1, 0.0, 0.0], [0.0, 0.0, DISTANCE_M])
    target = project(pose_to_camera(points, euler0, shift0), k)
    noisy = target + torch.randn(target.shape, generator=torch.Generator().manual_seed(1))
    start = torch.cat([euler0, shift0], 1)
    before = reprojection_residuals(points, start, noisy, k).square().sum()
    euler, shift = refit_pose(points, euler0, shift0, noisy, k, iterations=1)
    after = reprojection_residuals(points, torch.cat([euler, shift], 1), noisy, k).square().sum()
    assert after <= before
    with pytest.raises(InputError):
        refit_pose(points, euler0, shift0, noisy[:, :5], k)


def test_pose_refit_loss_units() -> None:
    euler, shift = _pose([0.0, 0.0, 0.0], [0.0, 0.0, DISTANCE_M])
    tilted, _ = _pose([losses.POSE_UNIT_RAD, 0.0, 0.0], [0.0, 0.0, 0.0])
    moved = shift + torch.tensor([[0.0, losses.POSE_UNIT_M, 0.0]])
    assert losses.pose_refit_l2(tilted, shift, euler, shift).item() == pytest.approx(1.0)
    assert losses.pose_refit_l2(euler, moved, euler, shift).item() == pytest.approx(1.0)
    with pytest.raises(InputError):
        losses.pose_refit_l2(euler, shift[:, :2], euler, shift)


def test_total_loss_skips_refit_terms_whose_weight_is_zero() -> None:
    paper = LossWeights(landmark_refit=0.0, pose_refit=0.0)
    terms = {n: torch.tensor(1.0) for n in losses.LOSS_TERMS if n not in losses.OPTIONAL_TERMS}
    from ml_backend.nets.config import ABLATION_ROWS

    total = losses.total_loss(terms, paper, ABLATION_ROWS["final"])
    lambdas = losses.loss_lambdas(paper)
    assert total.item() == pytest.approx(sum(lambdas[n] for n in terms), rel=1e-6)
    with pytest.raises(InputError):
        losses.total_loss(terms, LossWeights(), ABLATION_ROWS["final"])


def test_version2_config_upgrades_to_the_paper_landmark_loss() -> None:
    current = TrainingConfig().to_dict()
    old = {
        **current,
        "loss": {k: v for k, v in current["loss"].items() if k not in ("landmark_refit", "pose_refit")},
    }
    old["loss"].pop("dynamic_albedo_to_weights")
    old["dims"] = {k: v for k, v in current["dims"].items() if k != "landmark_lift"}
    config = TrainingConfig.from_versioned_dict(old, 2)
    assert config.loss.landmark_refit == 0.0 and config.loss.pose_refit == 0.0
    assert not config.dims.landmark_lift and TrainingConfig().dims.landmark_lift
    version3 = {**current, "dims": old["dims"]}
    assert not TrainingConfig.from_versioned_dict(version3, 3).dims.landmark_lift
    version4 = {
        **current,
        "loss": {k: v for k, v in current["loss"].items() if k != "dynamic_albedo_to_weights"},
    }
    assert TrainingConfig.from_versioned_dict(version4, 4).loss.dynamic_albedo_to_weights == 1.0
    assert TrainingConfig().loss.dynamic_albedo_to_weights == 0.0
    routing = ("parsing_to_weights", "albedo_to_encoder", "albedo_correction_to_geometry")
    version5 = {**current, "loss": {k: v for k, v in current["loss"].items() if k not in routing}}
    upgraded = TrainingConfig.from_versioned_dict(version5, 5).loss
    assert all(getattr(upgraded, name) == 1.0 for name in routing)
    assert all(getattr(LossWeights(), name) == 0.0 for name in routing)
    version6 = {
        **current,
        "loss": {k: v for k, v in current["loss"].items() if k != "smoothness_includes_lift"},
    }
    assert TrainingConfig.from_versioned_dict(version6, 6).loss.smoothness_includes_lift
    assert LossWeights().smoothness_includes_lift
    version7 = {**current, "loss": {k: v for k, v in current["loss"].items() if k != "parsing_to_identity"}}
    assert TrainingConfig.from_versioned_dict(version7, 7).loss.parsing_to_identity == 1.0
    version8 = {
        **current,
        "loss": {k: v for k, v in current["loss"].items() if k != "parsing_to_blendshapes"},
    }
    assert TrainingConfig.from_versioned_dict(version8, 8).loss.parsing_to_blendshapes == 1.0
    version9 = {**current, "corpus": {k: v for k, v in current["corpus"].items() if k != "parsing_target"}}
    assert TrainingConfig.from_versioned_dict(version9, 9).corpus.parsing_target == "warped"
    version10 = {**current, "loss": {k: v for k, v in current["loss"].items() if k != "parsing_min_facing"}}
    assert TrainingConfig.from_versioned_dict(version10, 10).loss.parsing_min_facing == 0.0
    version12 = {
        **current,
        "loss": {k: v for k, v in current["loss"].items() if k != "parsing_refit_follows_shape"},
    }
    assert TrainingConfig.from_versioned_dict(version12, 12).loss.parsing_refit_follows_shape is False
    assert TrainingConfig.from_versioned_dict(current, CONFIG_VERSION) == TrainingConfig()
    with pytest.raises(FormatError):
        upgrade_config(old, 1)
    with pytest.raises(FormatError):
        TrainingConfig.from_dict(old)  # unversioned reads stay strict
    assert math.isfinite(LossWeights().pose_refit)
