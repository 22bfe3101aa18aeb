"""The UV sampling function F and its inverse: exactness, round-trip bound, torch agreement."""

from __future__ import annotations

import numpy as np
import pytest

from ml_backend.errors import InputError
from ml_backend.model.uvmap import (
    bilinear_stencil,
    build_uv_operator,
    sample_uv_map,
    texel_uv,
    vertices_to_uv_map,
)
from ml_backend.template import load

UV_SIZE = 128


def linear_field(uv: np.ndarray) -> np.ndarray:
    """Three channels, each linear in (u, v)."""
    u, v = uv[..., 0], uv[..., 1]
    return np.stack([0.2 + 0.5 * u, 0.7 - 0.3 * v, u + v], axis=-1)


def smooth_field(uv: np.ndarray) -> np.ndarray:
    """A smooth non-linear field with |grad| <= 2 * pi * 0.1 * 2 per channel."""
    u, v = uv[..., 0], uv[..., 1]
    return np.stack(
        [0.1 * np.sin(2 * np.pi * u) * np.cos(2 * np.pi * v), 0.1 * np.cos(2 * np.pi * (u + v))], -1
    )


@pytest.fixture(scope="module")
def tpl():
    return load()


@pytest.fixture(scope="module")
def operator(tpl):
    return build_uv_operator(tpl.uv, tpl.faces, UV_SIZE)


def test_texel_convention():
    grid = texel_uv(4, 8)
    assert grid[0, 0].tolist() == [0.5 / 8, 1 - 0.5 / 4], "row 0 is the top of the map (v near 1)"
    values = sample_uv_map(linear_field(grid), grid.reshape(-1, 2))
    np.testing.assert_allclose(values, linear_field(grid).reshape(-1, 3), atol=1e-12)


def test_bilinear_sampling_is_exact_for_linear_maps_and_weights_sum_to_one():
    rng = np.random.default_rng(1)
    uv = rng.uniform(0.5 / 32, 1 - 0.5 / 32, size=(500, 2))
    uv_map = linear_field(texel_uv(32, 32))
    np.testing.assert_allclose(sample_uv_map(uv_map, uv), linear_field(uv), atol=1e-12)
    _, weights = bilinear_stencil(uv, 32, 32)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)


def test_inverse_is_exact_on_covered_texels_for_linear_values(tpl, operator):
    values = linear_field(tpl.uv.astype(np.float64))
    uv_map = vertices_to_uv_map(values, operator)
    covered = operator.covered
    np.testing.assert_allclose(uv_map[covered], linear_field(texel_uv(UV_SIZE, UV_SIZE))[covered], atol=1e-9)
    assert operator.filled.sum() > covered.sum(), "dilation fills gutter texels"


def test_round_trip_error_bound(tpl, operator):
    """F(inverse(f)) at the vertices: exact (linear f) where the 4 texels are covered; bounded otherwise."""
    uv = tpl.uv.astype(np.float64)
    index, _ = bilinear_stencil(uv, UV_SIZE, UV_SIZE)
    interior = operator.covered.ravel()[index].all(axis=1)
    assert interior.mean() > 0.9, "most vertices sample covered texels"
    linear = linear_field(uv)
    back = sample_uv_map(vertices_to_uv_map(linear, operator), uv)
    np.testing.assert_allclose(back[interior], linear[interior], atol=1e-9)
    smooth = smooth_field(uv)
    back = sample_uv_map(vertices_to_uv_map(smooth, operator), uv)
    gradient_bound = 2 * np.pi * 0.1 * 2
    texel_diagonal = np.sqrt(2) / UV_SIZE
    error = np.abs(back - smooth)
    assert error[interior].max() <= gradient_bound * texel_diagonal
    assert error.max() <= 3 * gradient_bound * texel_diagonal * 3, (
        "gutter texels stay within a few texels' change"
    )


def test_torch_versions_match_numpy(tpl, operator):
    torch = pytest.importorskip("torch")
    from ml_backend.model.uvmap_torch import sample_uv_map_torch, vertices_to_uv_map_torch

    uv = tpl.uv.astype(np.float64)
    values = smooth_field(uv)
    uv_map = vertices_to_uv_map(values, operator)
    t_values = torch.tensor(values[None], dtype=torch.float64, requires_grad=True)
    t_map = vertices_to_uv_map_torch(t_values, operator)
    np.testing.assert_allclose(t_map[0].detach().numpy(), uv_map, atol=1e-12)
    sampled = sample_uv_map_torch(t_map, uv)
    np.testing.assert_allclose(sampled[0].detach().numpy(), sample_uv_map(uv_map, uv), atol=1e-12)
    sampled.sum().backward()
    assert t_values.grad is not None and torch.isfinite(t_values.grad).all()


def test_bad_inputs_raise_input_errors(operator):
    with pytest.raises(InputError, match="uv"):
        sample_uv_map(np.zeros((4, 4)), np.zeros((3, 3)))
    with pytest.raises(InputError, match="rows"):
        vertices_to_uv_map(np.zeros((5, 3)), operator)
