"""The landmark lift: 2D landmark residuals of N posed frames -> a 3D identity offset (numpy + torch twin)."""

from __future__ import annotations

import numpy as np
import pytest

from ml_backend.errors import InputError
from ml_backend.geometry.alignment import rigid_align
from ml_backend.geometry.fitting import refit_rigid
from ml_backend.geometry.landmark_lift import (
    camera_rotations,
    lift_identity,
    lift_offsets,
    lift_to_uv,
    uv_spread_matrix,
)
from ml_backend.model.camera import CROP_SIZE, DEFAULT_DISTANCE_M, intrinsics, project
from ml_backend.template import load as load_template

YAWS_RAD = (-0.6, -0.3, 0.0, 0.3, 0.6)
OFFSET_M = 0.002


def _scene(yaws: tuple[float, ...] = YAWS_RAD) -> dict[str, np.ndarray]:
    """The template's landmark vertices with a smooth known offset, seen from several yaws."""
    template = load_template()
    points = template.neutral[template.landmarks468].astype(np.float64)
    phase = points / 0.03
    offsets = OFFSET_M * np.stack([np.sin(phase[:, 1]), np.cos(phase[:, 2]), np.sin(phase[:, 0] + 1.0)], 1)
    euler = np.array([[0.1, 0.0, yaw] for yaw in yaws])
    shift = np.tile([0.003, -0.002, DEFAULT_DISTANCE_M], (len(yaws), 1))
    k = intrinsics(CROP_SIZE)
    cam = np.einsum("fij,vj->fvi", camera_rotations(euler), points + offsets) + shift[:, None]
    target = project(cam, k)
    frames = np.repeat(points[None], len(yaws), axis=0)
    return {"points": frames, "offsets": offsets, "euler": euler, "shift": shift, "target": target, "k": k}


def _exact_pose(
    points: np.ndarray, euler: np.ndarray, shift: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A PoseRefit that keeps the given (true) poses."""
    return euler, shift


def _aligned_rms(a: np.ndarray, b: np.ndarray) -> float:
    rotation, shift = rigid_align(a, b)
    return float(np.sqrt(((a @ rotation.T + shift - b) ** 2).sum(1).mean()))


def test_known_poses_recover_the_offset_from_several_views() -> None:
    s = _scene()
    lifted = lift_identity(s["points"], s["euler"], s["shift"], s["target"], s["k"], _exact_pose)
    error = np.sqrt(((lifted - s["offsets"]) ** 2).sum(1).mean())
    truth = np.sqrt((s["offsets"] ** 2).sum(1).mean())
    assert error < 0.02 * truth, (error, truth)


def test_one_frontal_view_lifts_no_depth() -> None:
    s = _scene(yaws=(0.0,))
    d = lift_offsets(s["points"], s["euler"], s["shift"], s["target"], s["k"])
    view = camera_rotations(s["euler"])[0][2]  # the camera's viewing axis in the model frame
    along = d @ view
    across = d - along[:, None] * view
    true_across = s["offsets"] - (s["offsets"] @ view)[:, None] * view
    assert np.abs(along).max() < 0.1 * OFFSET_M
    assert np.sqrt(((across - true_across) ** 2).sum(1).mean()) < 0.2 * OFFSET_M


def test_refitting_from_wrong_poses_still_recovers_the_non_rigid_offset() -> None:
    s = _scene()
    euler = s["euler"] + np.array([0.04, -0.03, 0.05])
    shift = s["shift"] + np.array([0.004, 0.003, 0.02])
    lifted = lift_identity(s["points"], euler, shift, s["target"], s["k"], refit_rigid)
    base = s["points"][0]
    before = _aligned_rms(base, base + s["offsets"])
    after = _aligned_rms(base + lifted, base + s["offsets"])
    assert after < 0.25 * before, (after, before)


def test_the_training_lift_matches_the_run_time_lift() -> None:
    torch = pytest.importorskip("torch")
    from ml_backend.train.lift import LandmarkLift

    template = load_template()
    s = _scene()
    euler = s["euler"] + 0.02
    shift = s["shift"] + np.array([0.002, 0.0, 0.01])
    runtime = lift_identity(s["points"], euler, shift, s["target"], s["k"], refit_rigid)
    uv = 32
    lift = LandmarkLift(
        template, torch.as_tensor(np.array(template.landmarks468)), torch.as_tensor(s["k"]), uv
    )
    zero_weights = torch.zeros(1, len(YAWS_RAD), template.num_blendshapes)
    maps = lift(
        zero_weights, torch.as_tensor(euler), torch.as_tensor(shift), torch.as_tensor(s["target"])[None]
    )
    expected = lift_to_uv(runtime, uv_spread_matrix(template.uv[template.landmarks468], uv))
    assert maps.shape == (1, 3, uv, uv)
    np.testing.assert_allclose(maps[0].numpy(), expected, atol=2e-5)


def test_the_uv_spread_is_a_normalised_interpolation() -> None:
    template = load_template()
    uv = template.uv[template.landmarks468]
    matrix = uv_spread_matrix(uv, 32)
    assert matrix.shape == (32 * 32, len(uv))
    np.testing.assert_allclose(matrix.sum(1), 1.0, rtol=1e-5)
    constant = np.tile([0.001, -0.002, 0.003], (len(uv), 1))
    np.testing.assert_allclose(
        lift_to_uv(constant, matrix), np.broadcast_to(constant[0][:, None, None], (3, 32, 32)), rtol=1e-5
    )
    with pytest.raises(InputError, match="do not match a spread matrix"):
        lift_to_uv(constant[:-1], matrix)


def test_bad_frames_are_refused_with_the_fix() -> None:
    s = _scene()
    target = s["target"].copy()
    target[1, 5] = np.nan
    with pytest.raises(InputError, match="drop those frames"):
        lift_offsets(s["points"], s["euler"], s["shift"], target, s["k"])
    behind = s["shift"].copy()
    behind[:, 2] = -1.0
    with pytest.raises(InputError, match="behind the camera"):
        lift_offsets(s["points"], s["euler"], behind, s["target"], s["k"])
    with pytest.raises(InputError, match=r"need points \(F, V, 3\)"):
        lift_offsets(s["points"], s["euler"][:2], s["shift"], s["target"], s["k"])


def test_debiased_landmarks_are_those_of_the_face_without_the_shared_error() -> None:
    torch = pytest.importorskip("torch")
    from ml_backend.train.lift import LandmarkLift, debias_landmarks

    template = load_template()
    s = _scene()  # landmarks of the template moved by a known offset: here, the "shared error"
    lift = LandmarkLift(
        template, torch.as_tensor(np.array(template.landmarks468)), torch.as_tensor(s["k"]), 32
    )
    weights = torch.zeros(len(YAWS_RAD), template.num_blendshapes, dtype=torch.float64)
    debiased = debias_landmarks(
        lift,
        weights,
        torch.as_tensor(s["euler"] + 0.01),
        torch.as_tensor(s["shift"]),
        torch.as_tensor(s["target"]),
        torch.as_tensor(s["offsets"]),
    ).numpy()
    cam = np.einsum("fij,fvj->fvi", camera_rotations(s["euler"]), s["points"]) + s["shift"][:, None]
    unbiased = project(cam, s["k"])
    before = np.sqrt(((s["target"] - unbiased) ** 2).sum(-1).mean())
    after = np.sqrt(((debiased - unbiased) ** 2).sum(-1).mean())
    assert after < 0.1 * before, (after, before)
