"""Mesh operators for eq. 6 (Laplacian smoothness) and eq. 7 (deformation gradients)."""

from __future__ import annotations

import numpy as np
import pytest

from ml_backend.template import load
from ml_backend.template.mesh_ops import (
    blendshape_gradient_loss,
    deformation_gradients,
    deformation_gradients_torch,
    laplacian_coo,
    rest_frame_inverses,
    smoothness_loss,
    triangle_frames,
    vertex_adjacency,
)
from ml_backend.template.rig.fields import rotation_matrix

TETRA_FACES = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])


@pytest.fixture(scope="module")
def tpl():
    return load()


def test_adjacency_is_symmetric_and_laplacian_matches_eq6(tpl):
    src, dst = vertex_adjacency(tpl.faces, tpl.num_vertices)
    pairs = set(zip(src.tolist(), dst.tolist(), strict=True))
    assert all((b, a) in pairs for a, b in list(pairs)[:1000])
    rows, cols, values = laplacian_coo(tpl.faces, tpl.num_vertices)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(tpl.num_vertices, 3))
    ld = np.zeros_like(d)
    np.add.at(ld, rows, values[:, None] * d[cols])
    assert np.isclose(2.0 * float((d * ld).sum()), smoothness_loss(d, tpl.faces))
    assert np.isclose(smoothness_loss(np.ones((tpl.num_vertices, 3)), tpl.faces), 0.0), (
        "translations are free"
    )


def test_deformation_gradient_of_an_affine_map_is_the_map():
    rng = np.random.default_rng(3)
    rest = rng.normal(size=(4, 3))
    rot = rotation_matrix(np.array([0.3, -1.0, 0.2]), 0.7)
    moved = rest @ rot.T + np.array([0.1, 0.2, -0.3])
    np.testing.assert_allclose(
        deformation_gradients(rest, moved, TETRA_FACES), np.broadcast_to(rot, (4, 3, 3)), atol=1e-12
    )
    scale = 1.7
    scaled = rest * scale
    g = deformation_gradients(rest, scaled, TETRA_FACES)
    np.testing.assert_allclose(g, np.broadcast_to(scale * np.eye(3), (4, 3, 3)), atol=1e-9)
    precomputed = triangle_frames(moved, TETRA_FACES) @ rest_frame_inverses(rest, TETRA_FACES)
    np.testing.assert_allclose(precomputed, deformation_gradients(rest, moved, TETRA_FACES), atol=1e-12)


def test_blendshape_gradient_loss_is_zero_for_the_template_and_grows_with_distortion(tpl):
    k = [tpl.index("jawOpen"), tpl.index("mouthPucker")]
    shapes = tpl.blendshapes[k].astype(np.float64)
    assert blendshape_gradient_loss(tpl.neutral, shapes, shapes, tpl.faces) == 0.0
    bent = shapes.copy()
    bent[:, :, 2] += 0.002 * np.sin(40 * bent[:, :, 0])
    assert blendshape_gradient_loss(tpl.neutral, bent, shapes, tpl.faces) > 0.0
    shifted = shapes + np.array([0.01, 0.0, 0.0])
    assert blendshape_gradient_loss(tpl.neutral, shifted, shapes, tpl.faces) < 1e-12, "translations are free"


def test_torch_deformation_gradients_match_numpy_and_differentiate(tpl):
    torch = pytest.importorskip("torch")
    shapes = tpl.blendshapes[[tpl.index("jawOpen"), tpl.index("eyeBlinkLeft")]].astype(np.float64)
    inverse = rest_frame_inverses(tpl.neutral, tpl.faces)
    deformed = torch.tensor(shapes, requires_grad=True)
    g = deformation_gradients_torch(deformed, tpl.faces, inverse)
    np.testing.assert_allclose(
        g.detach().numpy(), deformation_gradients(tpl.neutral, shapes, tpl.faces), atol=1e-9
    )
    (g**2).sum().backward()
    assert deformed.grad is not None and torch.isfinite(deformed.grad).all()
