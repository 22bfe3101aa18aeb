"""Corpus, composition (eq. 1 / 2 / 7 helpers) and the training loop: determinism, resume, logs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from ml_backend.errors import FormatError
from ml_backend.nets.config import ABLATION_ROWS, CorpusConfig, NetDims, OptimConfig, TrainingConfig
from ml_backend.template import load
from ml_backend.train import loop, losses
from ml_backend.train.checkpoint import read_metadata
from ml_backend.train.compose import FaceModelTensors, frame_albedo, frame_shapes, personalize
from ml_backend.train.corpus import SyntheticCorpus
from ml_backend.train.geometry import deformation_gradients, rest_frame_inverse
from ml_backend.train.logs import read_log

TINY_DIMS = NetDims(
    image_px=64,
    model_channels=(8, 8, 8, 8, 8),
    decoder_channels=(8, 8, 8, 8, 8),
    track_widths=(8, 8, 16, 16),
    track_fc_hidden=16,
)


def tiny_config(stage1: int = 2, stage2: int = 1) -> TrainingConfig:
    """A CPU-cheap configuration for tests: 64 px, thin nets, 1 identity x 2 frames per step."""
    return TrainingConfig(
        dims=TINY_DIMS,
        corpus=CorpusConfig(frames_per_identity=2, source_px=96),
        optim=OptimConfig(
            stage1_steps=stage1,
            stage2_steps=stage2,
            identities_per_step=1,
            checkpoint_every=1,
            log_every=1,
            gradient_loss_blendshapes=4,
            bf16_autocast=False,
        ),
        seed=5,
    )


@pytest.fixture(scope="module")
def template():
    return load()


def test_corpus_is_deterministic_and_consistent(template) -> None:
    config = tiny_config()
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=11)
    a, b = corpus[3], corpus[3]
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.identity.neutral, b.identity.neutral)
    other = SyntheticCorpus(template, config.corpus, config.dims, seed=12)[3]
    assert not np.allclose(a.images, other.images)
    assert a.images.shape == (2, 64, 64, 3) and a.images.min() >= 0.0 and a.images.max() <= 1.0
    assert a.parsing.shape == (2, 8, 64, 64)
    np.testing.assert_allclose(a.parsing.sum(1), 1.0, atol=1e-3)
    assert (a.landmarks68 > 0).all() and (a.landmarks68 < 64).all()  # the crop frames the face
    # ground truth follows eq. 1 with the personalized model
    deltas = a.identity.blendshapes - a.identity.neutral
    np.testing.assert_allclose(
        a.vertices[1], a.identity.neutral + np.tensordot(a.weights[1], deltas, 1), atol=1e-6
    )
    offset = a.identity.neutral - template.neutral
    assert 1e-4 < np.abs(offset).max() < 0.02  # a visible but face-sized identity change
    assert np.abs(a.euler_rad[:, 2]).max() <= math.radians(60.0) + 1e-6


def test_deformation_gradients() -> None:
    gen = torch.Generator().manual_seed(0)
    rest = torch.rand(6, 3, generator=gen, dtype=torch.float64) * 0.05
    faces = torch.tensor([[0, 1, 2], [1, 3, 2], [3, 4, 5]])
    inv = rest_frame_inverse(rest, faces)
    eye = torch.eye(3, dtype=torch.float64).expand(3, 3, 3)
    torch.testing.assert_close(deformation_gradients(rest, faces, inv), eye)
    torch.testing.assert_close(deformation_gradients(rest + 0.3, faces, inv), eye)  # translation-free
    angle = 0.4
    rot = torch.tensor(
        [[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0], [0.0, 0.0, 1.0]],
        dtype=torch.float64,
    )
    torch.testing.assert_close(deformation_gradients(rest @ rot.T, faces, inv), rot.expand(3, 3, 3))
    stretched = rest * torch.tensor([2.0, 1.0, 1.0], dtype=torch.float64)
    assert not torch.allclose(deformation_gradients(stretched, faces, inv), eye)


def test_personalize_follows_eq1_eq2_and_ablation(template) -> None:
    config = tiny_config()
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    mean_albedo = torch.as_tensor(np.array(template.albedo)).permute(2, 0, 1)
    gen = torch.Generator().manual_seed(1)
    from ml_backend.nets.modelnet import Corrections

    k, u = template.num_blendshapes, 128
    corr = Corrections(
        shape0=torch.randn(1, 3, u, u, generator=gen) * 1e-3,
        shape=torch.randn(1, k, 3, u, u, generator=gen) * 1e-3,
        albedo0=torch.randn(1, 3, u, u, generator=gen) * 0.01,
        albedo=torch.randn(1, k, 3, u, u, generator=gen) * 0.01,
    )
    weights = torch.zeros(1, 2, k)
    weights[0, 1, 17] = 0.7
    model = personalize(corr, mean_albedo, face, ABLATION_ROWS["final"], 1)
    shapes = frame_shapes(model, weights)
    torch.testing.assert_close(shapes[0], model.neutral[0])
    expected = model.neutral[0] + 0.7 * model.offsets[0, 17]
    torch.testing.assert_close(shapes[1], expected)
    # the corrections live inside the attention mask: outside it the blendshape is the template's
    outside = face.to_vertices(face.masks[17:18])[0, :, 0] == 0
    assert 100 < int(outside.sum()) < template.num_vertices
    torch.testing.assert_close(model.offsets[0, 17, outside], face.deltas[17, outside])
    assert not torch.allclose(model.offsets[0, 17, ~outside], face.deltas[17, ~outside])
    albedo = frame_albedo(model, weights)
    torch.testing.assert_close(albedo[1], model.albedo[0] + 0.7 * model.dynamic[0, 17])
    prior = personalize(corr, mean_albedo, face, ABLATION_ROWS["A_prior"], 1)
    torch.testing.assert_close(prior.neutral[0], face.neutral)
    assert prior.dynamic.abs().max() == 0
    shape_only = personalize(corr, mean_albedo, face, ABLATION_ROWS["B_blendshapes"], 1)
    torch.testing.assert_close(shape_only.albedo[0], mean_albedo)
    assert not torch.allclose(shape_only.neutral[0], face.neutral)


def _params(out: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return {k: v for k, v in load_file(str(out / loop.CHECKPOINT_NAME)).items() if not k.startswith("optim.")}


def test_training_runs_resumes_exactly_and_logs(template, tmp_path: Path) -> None:
    config = tiny_config(stage1=2, stage2=1)
    device = torch.device("cpu")
    straight = tmp_path / "straight"
    seen: list[float] = []
    state = loop.train(config, template, straight, device=device, progress=lambda f, m: seen.append(f))
    assert state.step == 3 and state.stage == 2 and seen[-1] == 1.0
    rows = read_log(straight / loop.CSV_NAME)
    assert [int(r["step"]) for r in rows] == [1, 2, 3] and rows[-1]["stage"] == "2"
    weights = config.loss
    for row in rows:  # the logged total is eq. 3, without L_reg in stage 2
        reg = {"weights_l1", "lighting"} if row["stage"] == "2" else set()
        terms = [n for n in losses.LOSS_TERMS if row[n] and n not in reg]
        expected = sum(getattr(weights, n) * float(row[n]) for n in terms)
        assert float(row["total"]) == pytest.approx(expected, rel=1e-4)
    assert (straight / loop.PNG_NAME).stat().st_size > 1000
    record = json.loads((straight / loop.RECORD_NAME).read_text())
    assert record["finished"] and record["seed"] == 5 and "photometric" in record["final_losses"]

    interrupted = tmp_path / "interrupted"
    first = loop.train(config, template, interrupted, device=device, time_budget_s=0.0)
    assert first.step == 1
    resumed = loop.train(config, template, interrupted, device=device)
    assert resumed.step == 3
    a, b = _params(straight), _params(interrupted)
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], msg=key)
    assert len(read_log(interrupted / loop.CSV_NAME)) == 3
    stored, state_json = read_metadata(interrupted / loop.CHECKPOINT_NAME)
    assert stored == config and state_json["stage"] == 2

    with pytest.raises(FormatError):  # another configuration must not resume this run
        loop.train(dataclasses.replace(config, seed=6), template, interrupted, device=device)
    broken = tmp_path / "broken" / loop.CHECKPOINT_NAME
    broken.parent.mkdir()
    broken.write_bytes(b"not a checkpoint")
    with pytest.raises(FormatError):
        read_metadata(broken)
