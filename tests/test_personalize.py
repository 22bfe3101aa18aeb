"""personalize: ModelNet (ONNX, exported here from fresh nets) over selected frames -> Persona."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from video_synth import jittered_video

from ml_backend.errors import FormatError, InputError, NoFaceError
from ml_backend.model.uvmap import sample_uv_map
from ml_backend.personalize.feedforward import personalize
from ml_backend.template import load as load_template
from ml_backend.video import load_analysis

IDENTITY_SHIFT_M = (0.005, 0.0, -0.002)
JAW_CORRECTION_M = (0.0, 0.0, -0.004)
ALBEDO_GAIN = 0.1


def export_nets(out_dir: Path, biased: bool = False, landmark_lift: bool = False) -> Path:
    """Export freshly initialised ModelNet / TrackNet to ``out_dir`` (the training engineer's export).

    ``biased``: the decoder heads output constant corrections (an identity shift, a jawOpen
    correction and a brighter albedo), so the persona's arithmetic can be checked exactly.
    ``landmark_lift``: the nets' config says Delta_0^S includes the landmark lift.
    """
    from dataclasses import replace

    import torch

    from ml_backend.nets.config import TrainingConfig
    from ml_backend.nets.export import export_models
    from ml_backend.train.loop import build_nets

    template = load_template()
    default = TrainingConfig()
    config = replace(default, dims=replace(default.dims, landmark_lift=landmark_lift))
    modelnet, tracknet = build_nets(config, template)
    if biased:
        scale = config.dims.shape_scale_m
        jaw = template.index("jawOpen")
        with torch.no_grad():
            shape_bias = modelnet.decoder.shape_decoder.head.bias
            shape_bias[:3] = torch.tensor(IDENTITY_SHIFT_M) / scale
            shape_bias[3 + 3 * jaw : 6 + 3 * jaw] = torch.tensor(JAW_CORRECTION_M) / scale
            modelnet.decoder.albedo_decoder.head.bias[:3] = ALBEDO_GAIN / config.dims.albedo_scale
    export_models(
        modelnet,
        tracknet,
        template.masks,
        config,
        out_dir,
        template_id=template.template_id,
        blendshape_names=template.names,
        record={"note": "freshly initialised, for tests"},
    )
    return out_dir


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ml_backend.video import analyze

    root = tmp_path_factory.mktemp("pers")
    video, _ = jittered_video(root / "astro.mp4", 10, seed=2)
    analyze(video, root / "work", select=4)
    return root / "work"


@pytest.fixture(scope="module")
def biased_models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_nets(tmp_path_factory.mktemp("models"), biased=True)


def test_personalize_applies_eq1_and_eq2_to_the_decoder_maps(workdir: Path, biased_models: Path) -> None:
    template = load_template()
    persona = personalize(workdir, models_dir=biased_models, texture="model")
    shift = np.asarray(IDENTITY_SHIFT_M, np.float32)
    np.testing.assert_allclose(persona.neutral, template.neutral + shift, atol=1e-6)
    jaw = template.index("jawOpen")
    mask_at_vertices = sample_uv_map(template.masks[jaw], template.uv)
    expected_jaw = (
        template.blendshapes[jaw] + shift + mask_at_vertices[:, None] * np.asarray(JAW_CORRECTION_M)
    )
    np.testing.assert_allclose(persona.blendshapes[jaw], expected_jaw, atol=1e-6)
    other = template.index("browInnerUp")
    np.testing.assert_allclose(persona.blendshapes[other], template.blendshapes[other] + shift, atol=1e-6)
    np.testing.assert_allclose(persona.albedo, np.clip(template.albedo + ALBEDO_GAIN, 0, 1), atol=1e-5)
    assert persona.metadata["frames_used"] == [int(f) for f in load_analysis(workdir).selected]
    assert "UNTRAINED" in persona.metadata["model"]
    assert persona.template_id == template.template_id


def test_personalize_any_frames_and_without_nets(workdir: Path, biased_models: Path) -> None:
    one = personalize(workdir, frames=[3], models_dir=biased_models)
    assert one.metadata["frames_used"] == [3]
    prior = personalize(workdir, models_dir=Path("/nonexistent-models"))
    template = load_template()
    np.testing.assert_array_equal(prior.neutral, template.neutral)
    assert prior.metadata["model"].startswith("template prior")


def test_personalize_textures_the_persona_from_its_frames(workdir: Path, biased_models: Path) -> None:
    """By default the static albedo is baked from the frames the persona is made from (finer than
    the net's maps), and the report says how much of the skin they showed."""
    persona = personalize(workdir, models_dir=biased_models)
    texture = persona.metadata["texture"]
    assert texture["source"] == "frames" and texture["frames"] == persona.metadata["frames_used"]
    assert persona.albedo.shape == (512, 512, 3)
    assert persona.albedo_dynamic.shape[1:3] == load_template().masks.shape[1:]
    assert 0.2 < texture["skin_coverage"] <= 1.0
    small = personalize(workdir, models_dir=biased_models, texture_size=256)
    assert small.albedo.shape == (256, 256, 3)
    with pytest.raises(InputError, match="texture"):
        personalize(workdir, models_dir=biased_models, texture="paint")


def test_personalize_rejects_bad_frames(workdir: Path, biased_models: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not analyzed"):
        personalize(workdir, frames=[999], models_dir=biased_models)
    assert load_analysis(workdir).found.all()  # every astronaut frame has a face; a faceless selection:
    import shutil

    copy = tmp_path / "work"
    shutil.copytree(workdir, copy)
    data_dir = load_analysis(copy).data_dir
    arrays = dict(np.load(data_dir / "analysis.npz"))
    arrays["found"] = np.zeros_like(arrays["found"])
    np.savez(data_dir / "analysis.npz", **arrays)
    with pytest.raises(NoFaceError):
        personalize(copy, models_dir=biased_models)


def _landmark_rms_after_refit(workdir: Path, models: Path, neutral: np.ndarray) -> float:
    """RMS px of the analysis's FaceMesh landmarks against ``neutral`` with TrackNet's expressions,
    each frame's rigid pose refitted."""
    from ml_backend.geometry.fitting import refit_rigid
    from ml_backend.geometry.landmark_lift import camera_rotations
    from ml_backend.model.camera import CROP_SIZE, intrinsics, project
    from ml_backend.personalize.feedforward import usable_positions
    from ml_backend.runtime.nets import FaceNets, prepare_images
    from ml_backend.video import load_analysis

    template = load_template()
    analysis = load_analysis(workdir)
    positions = usable_positions(analysis, None)
    nets = FaceNets(models)
    track = nets.track(prepare_images(np.asarray(analysis.crops[positions]), nets.info.image_px))
    target = np.asarray(analysis.crop_landmarks[positions], np.float64)
    idx = template.landmarks468
    points = neutral[idx][None] + np.einsum("fk,kvc->fvc", track.weights, template.deltas[:, idx])
    euler, shift = refit_rigid(points, track.euler_rad, track.translation_m, target)
    cam = np.einsum("fij,fvj->fvi", camera_rotations(euler), points) + shift[:, None]
    k = intrinsics(CROP_SIZE)
    pixels = project(cam, k)
    return float(np.sqrt(((pixels - target) ** 2).sum(-1).mean()))


def test_the_landmark_lift_fits_the_persona_to_the_persons_landmarks(workdir: Path, tmp_path: Path) -> None:
    from ml_backend.formats.nets_info import read_info
    from ml_backend.geometry.lift_calibration import LiftCalibration
    from ml_backend.geometry.lift_calibration import load as load_calibration

    template = load_template()
    models = export_nets(tmp_path / "models", landmark_lift=True)
    assert read_info(models).landmark_lift
    uncorrected = LiftCalibration.constant(np.zeros((468, 3)), 1.0, template.template_id)
    persona = personalize(workdir, models_dir=models, lift_calibration=uncorrected)
    assert persona.metadata["landmark_lift"].startswith(f"{len(persona.metadata['frames_used'])} frames")
    before = _landmark_rms_after_refit(workdir, models, template.neutral)
    after = _landmark_rms_after_refit(workdir, models, persona.neutral)
    assert after < 0.6 * before, (after, before)
    # The shipped calibration scales and shifts the same lift.
    shipped = load_calibration()
    calibrated = personalize(workdir, models_dir=models)
    used = len(calibrated.metadata["frames_used"])
    assert shipped.describe(used) in calibrated.metadata["landmark_lift"]
    lifted = persona.neutral - template.neutral
    if shipped.at(used)[1] == 0.0:
        np.testing.assert_allclose(calibrated.neutral, template.neutral, atol=1e-6)
    else:
        assert not np.allclose(calibrated.neutral - template.neutral, lifted, atol=1e-5)
    wrong = LiftCalibration.constant(np.zeros((468, 3)), 1.0, "another-template")
    with pytest.raises(FormatError, match=r"made for template 'another-template'"):
        personalize(workdir, models_dir=models, lift_calibration=wrong)
    plain = personalize(workdir, models_dir=export_nets(tmp_path / "plain"))
    assert "landmark_lift" not in plain.metadata
    np.testing.assert_allclose(plain.neutral, template.neutral, atol=1e-6)
