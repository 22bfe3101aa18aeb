"""Eq. 1 and eq. 2: numpy and torch agree with a literal evaluation of the paper's formulas."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ml_backend.errors import InputError
from ml_backend.model.facemodel_np import (
    face_albedo,
    face_shape,
    personalized_blendshapes,
    sample_shape_corrections,
)
from ml_backend.model.uvmap import sample_uv_map
from ml_backend.render.meshes import uv_sphere

K = 4
TEX = 8


@pytest.fixture
def model():
    rng = np.random.default_rng(1)
    mesh = uv_sphere(6, 8, 0.1)
    neutral = mesh.vertices
    blendshapes = neutral + rng.normal(scale=0.01, size=(K, *neutral.shape))
    masks = rng.uniform(size=(K, TEX, TEX))
    masks[0] = 0.0  # a blendshape whose attention mask is empty
    return {
        "uv": mesh.uv,
        "neutral": neutral,
        "blendshapes": blendshapes,
        "masks": masks,
        "delta0": rng.normal(scale=0.005, size=(TEX, TEX, 3)),
        "deltas": rng.normal(scale=0.005, size=(K, TEX, TEX, 3)),
        "albedo0": rng.uniform(size=(TEX, TEX, 3)),
        "albedo_delta0": rng.normal(scale=0.05, size=(TEX, TEX, 3)),
        "albedo_deltas": rng.normal(scale=0.05, size=(K, TEX, TEX, 3)),
        "weights": rng.uniform(0, 0.5, size=(3, K)),
    }


def _literal_eq1(m, w):
    """S = w0 S0 + F(D0) + sum_i w_i [S_i + F(A_i D_i)], one F call per map, w0 = 1 - sum w."""
    shape = (1.0 - w.sum()) * m["neutral"] + sample_uv_map(m["delta0"], m["uv"])
    for i in range(K):
        shape = shape + w[i] * (
            m["blendshapes"][i] + sample_uv_map(m["masks"][i, ..., None] * m["deltas"][i], m["uv"])
        )
    return shape


def _literal_eq2(m, w):
    albedo = m["albedo0"] + m["albedo_delta0"]
    for i in range(K):
        albedo = albedo + w[i] * m["masks"][i, ..., None] * m["albedo_deltas"][i]
    return albedo


def _np_shape(m, w):
    identity, corrections = sample_shape_corrections(m["delta0"], m["deltas"], m["masks"], m["uv"])
    return face_shape(m["neutral"], m["blendshapes"], w, identity, corrections)


def test_numpy_eq1_matches_literal_formula(model) -> None:
    batched = _np_shape(model, model["weights"])
    assert batched.shape == (3, len(model["neutral"]), 3)
    for b, w in enumerate(model["weights"]):
        np.testing.assert_allclose(batched[b], _literal_eq1(model, w), atol=1e-12)
    np.testing.assert_allclose(_np_shape(model, model["weights"][0]), batched[0], atol=1e-15)


def test_eq1_without_corrections_is_the_template_mix_and_masks_gate_corrections(model) -> None:
    w = model["weights"][0]
    zero = dict(model, delta0=np.zeros_like(model["delta0"]), deltas=np.zeros_like(model["deltas"]))
    mix = (1 - w.sum()) * model["neutral"] + np.einsum("k,kvc->vc", w, model["blendshapes"])
    np.testing.assert_allclose(_np_shape(zero, w), mix, atol=1e-12)
    # Blendshape 0 has an all-zero mask: its correction cannot move anything.
    only0 = dict(zero, deltas=np.zeros_like(model["deltas"]))
    only0["deltas"][0] = 1.0
    np.testing.assert_allclose(_np_shape(only0, w), mix, atol=1e-12)
    # A constant identity correction translates every vertex (F of a constant map is that constant).
    shifted = dict(zero, delta0=np.broadcast_to([0.0, 0.01, 0.0], model["delta0"].shape))
    np.testing.assert_allclose(
        _np_shape(shifted, w) - mix, np.broadcast_to([0.0, 0.01, 0.0], mix.shape), atol=1e-12
    )


def test_personalized_blendshapes_reproduce_eq1(model) -> None:
    identity, corrections = sample_shape_corrections(
        model["delta0"], model["deltas"], model["masks"], model["uv"]
    )
    neutral, keys = personalized_blendshapes(model["neutral"], model["blendshapes"], identity, corrections)
    for w in model["weights"]:
        rig = neutral + np.einsum("k,kvc->vc", w, keys - neutral)
        np.testing.assert_allclose(rig, _literal_eq1(model, w), atol=1e-12)


def test_numpy_eq2_matches_literal_formula(model) -> None:
    albedo = face_albedo(
        model["albedo0"], model["albedo_delta0"], model["albedo_deltas"], model["masks"], model["weights"]
    )
    assert albedo.shape == (3, TEX, TEX, 3)
    for b, w in enumerate(model["weights"]):
        np.testing.assert_allclose(albedo[b], _literal_eq2(model, w), atol=1e-12)


def test_bad_shapes_raise(model) -> None:
    with pytest.raises(InputError, match=r"\(K,\) or \(B, K\)"):
        face_shape(
            model["neutral"], model["blendshapes"], np.ones(K + 1), model["neutral"] * 0, model["blendshapes"]
        )
    with pytest.raises(InputError, match="share H x W"):
        sample_shape_corrections(model["delta0"], model["deltas"][:, :4], model["masks"], model["uv"])
    with pytest.raises(InputError, match="match the albedo"):
        face_albedo(
            model["albedo0"],
            model["albedo_delta0"],
            model["albedo_deltas"][:, :4],
            model["masks"],
            model["weights"],
        )


def test_torch_matches_numpy_and_is_differentiable(model) -> None:
    torch = pytest.importorskip("torch")
    from ml_backend.model.facemodel import FaceModel
    from ml_backend.model.facemodel import face_albedo as face_albedo_t

    f64 = torch.float64
    fm = FaceModel(
        model["neutral"], model["blendshapes"], model["masks"], model["albedo0"], model["uv"], dtype=f64
    )
    w = torch.as_tensor(model["weights"], dtype=f64)
    delta0 = torch.as_tensor(model["delta0"], dtype=f64).permute(2, 0, 1).requires_grad_()
    deltas = torch.as_tensor(model["deltas"], dtype=f64).permute(0, 3, 1, 2).requires_grad_()
    shape = fm.shape(w, delta0, deltas)
    np.testing.assert_allclose(shape.detach().numpy(), _np_shape(model, model["weights"]), atol=1e-12)

    albedo_delta0 = torch.as_tensor(model["albedo_delta0"], dtype=f64).permute(2, 0, 1)
    albedo_deltas = torch.as_tensor(model["albedo_deltas"], dtype=f64).permute(0, 3, 1, 2).requires_grad_()
    albedo = fm.albedo(w, albedo_delta0, albedo_deltas)
    expected = face_albedo(
        model["albedo0"], model["albedo_delta0"], model["albedo_deltas"], model["masks"], model["weights"]
    )
    np.testing.assert_allclose(albedo.detach().permute(0, 2, 3, 1).numpy(), expected, atol=1e-12)

    (shape.square().sum() + albedo.square().sum()).backward()
    assert delta0.grad.abs().sum() > 0 and fm.mean_albedo.grad.abs().sum() > 0
    # Masked-out blendshape 0 receives no gradient, in shape and albedo alike.
    assert deltas.grad[0].abs().max() == 0 and albedo_deltas.grad[0].abs().max() == 0
    assert deltas.grad[1:].abs().sum() > 0
    masks = torch.as_tensor(model["masks"], dtype=f64)
    assert torch.autograd.gradcheck(
        lambda a, d, ww: face_albedo_t(a, d, albedo_deltas.detach()[:, :, :3, :3], masks[:, :3, :3], ww),
        (
            torch.rand(3, 3, 3, dtype=f64, requires_grad=True),
            torch.rand(3, 3, 3, dtype=f64, requires_grad=True),
            w.clone().requires_grad_(),
        ),
    )


def test_numpy_face_model_does_not_import_torch() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import ml_backend.model.facemodel_np, ml_backend.render, ml_backend.render.meshes\n"
        "print('ok')"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
