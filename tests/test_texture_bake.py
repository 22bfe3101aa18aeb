"""Texture from frames (ml_backend.texture): shading, visibility, the robust blend, and the bake
on the embedded sample against its true albedo."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from ml_backend.errors import InputError
from ml_backend.personalize.feedforward import persona_from_output
from ml_backend.template import load as load_template
from ml_backend.texture import lighting
from ml_backend.texture.bake import texel_surface, view_samples, weighted_median
from ml_backend.texture.projection import View

REPO = Path(__file__).resolve().parents[1]
FRAME_SIZE = (640, 480)


@pytest.fixture(scope="module")
def prior():
    template = load_template()
    return persona_from_output(template, None, {"frames_used": []})


def test_sh_basis_matches_the_training_renderer() -> None:
    torch = pytest.importorskip("torch")
    from ml_backend.render.shading import sh_basis as torch_basis

    normals = np.random.default_rng(0).normal(size=(50, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    expected = torch_basis(torch.from_numpy(normals)).numpy()
    np.testing.assert_allclose(lighting.sh_basis(normals), expected, atol=1e-12)


def test_a_light_fit_recovers_the_light_that_made_the_colours() -> None:
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(400, 3))
    normals[:, 2] = -np.abs(normals[:, 2])  # facing an OpenCV camera
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    basis = lighting.sh_basis(normals)
    gamma = np.concatenate([[0.8, 0.1, -0.2, 0.05, 0, 0, 0, 0, 0]] * 3)
    albedo = rng.uniform(0.3, 0.8, (400, 3))
    colors = albedo * lighting.shading(basis, gamma)
    fitted = lighting.fit_light(colors, albedo, basis, np.ones(400))
    # within the small bias of the ridge on bands 1-2 (LIGHT_RIDGE)
    np.testing.assert_allclose(lighting.shading(basis, fitted), lighting.shading(basis, gamma), atol=1e-2)
    level = lighting.normalize_level(fitted, basis, np.ones(400))
    assert lighting.shading(basis, level).mean() == pytest.approx(lighting.REFERENCE_IRRADIANCE, rel=1e-6)


def test_weighted_median_matches_a_sorted_reference() -> None:
    rng = np.random.default_rng(2)
    values = rng.normal(size=(7, 30, 3))
    weights = rng.uniform(0, 1, (7, 30))
    weights[:, 0] = 0.0
    out = weighted_median(values, weights)
    for n in range(1, 30):
        for c in range(3):
            order = np.argsort(values[:, n, c])
            cumulative = np.cumsum(weights[order, n])
            expected = values[order, n, c][np.searchsorted(cumulative, 0.5 * cumulative[-1])]
            assert out[n, c] == pytest.approx(expected)
    np.testing.assert_array_equal(out[0], 0.0)
    one_outlier = np.stack([np.full((1, 3), 0.5)] * 4 + [np.full((1, 3), 9.0)])
    np.testing.assert_allclose(weighted_median(one_outlier, np.ones((5, 1))), 0.5)


def test_a_turned_head_samples_only_the_cheek_it_shows(prior) -> None:
    """Yaw 60 degrees: the cheek turned away is occluded or too oblique (weight 0); the one
    facing the camera is sampled; frontal, both are."""
    template = load_template()
    surface = texel_surface(prior.uv, prior.faces, prior.face_part, 128)
    corner = np.asarray(prior.faces)[surface.face]
    x = np.einsum("nk,nk->n", surface.bary, template.neutral[corner, 0])
    skin = surface.skin
    left, right = skin & (x > 0.04), skin & (x < -0.04)
    image = np.full((FRAME_SIZE[1], FRAME_SIZE[0], 3), 0.5, np.float32)
    weights = np.zeros(prior.num_blendshapes)
    seen = {}
    for yaw in (0.0, 60.0):
        view = View(image, weights, np.radians([0.0, 0.0, yaw]), np.zeros(3), 0)
        seen[yaw] = view_samples(prior.neutral, prior.faces, view, surface).weight > 0
    assert seen[0.0][left].mean() > 0.5 and seen[0.0][right].mean() > 0.5
    far, near = sorted((left, right), key=lambda side: seen[60.0][side].mean())
    assert seen[60.0][far].mean() < 0.05 and seen[60.0][near].mean() > 0.5


def test_pixels_the_segmentation_excludes_colour_nothing(prior) -> None:
    """A view's mask (hair or background: 0) zeroes the weight of every texel seen there and
    scales the others; without a mask the same texels are sampled."""
    surface = texel_surface(prior.uv, prior.faces, prior.face_part, 128)
    image = np.full((FRAME_SIZE[1], FRAME_SIZE[0], 3), 0.5, np.float32)
    weights = np.zeros(prior.num_blendshapes)
    plain = View(image, weights, np.zeros(3), np.zeros(3), 0)
    mask = np.full(image.shape[:2], 0.5, np.float32)
    top = FRAME_SIZE[1] // 2 - 20  # the upper face: where a fringe would fall
    mask[:top] = 0.0
    masked = dataclasses.replace(plain, mask=mask)
    unmasked_weight = view_samples(prior.neutral, prior.faces, plain, surface).weight
    masked_weight = view_samples(prior.neutral, prior.faces, masked, surface).weight
    from ml_backend.texture.projection import camera_vertices, project

    corner = np.asarray(prior.faces)[surface.face]
    point = np.einsum(
        "nk,nkc->nc", surface.bary, camera_vertices(prior.neutral, np.zeros(3), np.zeros(3))[corner]
    )
    row = np.floor(project(point, plain.size)[:, 1])
    above, below = (row < top) & (unmasked_weight > 0), (row >= top) & (unmasked_weight > 0)
    assert above.sum() > 100 and below.sum() > 100
    assert np.all(masked_weight[above] == 0)
    np.testing.assert_allclose(masked_weight[below], 0.5 * unmasked_weight[below], rtol=1e-6)


def test_bake_rejects_an_empty_view_list(prior) -> None:
    from ml_backend.texture.persona_texture import bake_views

    with pytest.raises(InputError, match="no frames"):
        bake_views(prior, [])
    with pytest.raises(InputError, match="texture size"):
        bake_views(prior, [], size=300)


MARK_RADIUS_UV = 0.035
MARK_RGB = (0.15, 0.3, 0.85)
"""A blue disk painted on one cheek of a rendered identity: no net or template has it."""


@pytest.fixture(scope="module")
def marked_bake(tmp_path_factory: pytest.TempPathFactory):
    """An identity with a blue mark on its cheek, rendered by Blender Workbench (child process) in
    6 poses, analyzed, personalized and textured from those frames; plus the mark's UV disk."""
    pytest.importorskip("torch")  # the corpus generator builds the identity
    from ml_backend.personalize.feedforward import personalize
    from ml_backend.video import analyze

    sys.path.insert(0, str(REPO / "tools"))
    from make_sample_video import person, render_video

    root = tmp_path_factory.mktemp("marked")
    template, identity, albedo = person(31337)
    centre = np.asarray(template.uv)[template.landmarks468[280]]  # a cheek
    size = albedo.shape[0]
    rows, cols = np.mgrid[0:size, 0:size]
    texel_uv = np.stack([(cols + 0.5) / size, 1.0 - (rows + 0.5) / size], axis=-1)
    disk = np.linalg.norm(texel_uv - centre, axis=-1) < MARK_RADIUS_UV
    albedo = albedo.copy()
    albedo[disk] = MARK_RGB
    rng = np.random.default_rng(0)
    weights = np.zeros((6, template.num_blendshapes), np.float32)
    rotation = np.radians(rng.uniform(-1, 1, (6, 3)) * [8.0, 4.0, 20.0]).astype(np.float32)
    render_video(template, identity, albedo, weights, rotation, root / "v.mp4", root)
    analyze(root / "frames", root / "work", select=6)
    persona = personalize(root / "work")
    return persona, disk


def test_a_mark_on_the_persons_cheek_shows_in_their_texture(marked_bake) -> None:
    """The baked map is blue inside the painted disk and skin-coloured around it; the net's
    albedo (the template's, toned) has no mark."""
    import cv2

    persona, disk = marked_bake
    size = persona.albedo.shape[0]
    inner = cv2.resize(disk.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)
    inner = cv2.erode(inner.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    ring = cv2.dilate(inner.astype(np.uint8), np.ones((41, 41), np.uint8)).astype(bool)
    ring &= ~cv2.dilate(inner.astype(np.uint8), np.ones((21, 21), np.uint8)).astype(bool)
    blueness = persona.albedo[..., 2] - persona.albedo[..., 0]
    assert persona.metadata["texture"]["source"] == "frames"
    assert blueness[inner].mean() > blueness[ring].mean() + 0.3, (
        blueness[inner].mean(),
        blueness[ring].mean(),
    )
    assert persona.metadata["texture"]["skin_coverage"] > 0.3
    assert persona.metadata["texture"]["pixel_mask"].startswith("hair and background excluded")


@pytest.fixture(scope="module")
def sample_bake(tmp_path_factory: pytest.TempPathFactory):
    """The embedded sample analyzed, its persona made from its selection (net albedo), the
    texture baked from the same frames, and held-out frames."""
    from ml_backend.personalize.feedforward import personalize
    from ml_backend.texture.persona_texture import bake_views, views_for
    from ml_backend.video import SAMPLE_VIDEO, analyze

    work = tmp_path_factory.mktemp("texture") / "work"
    analysis = analyze(SAMPLE_VIDEO, work)
    persona = personalize(work, texture="model")
    made_from = [int(f) for f in analysis.selected]
    bake = bake_views(persona, views_for(work, persona, made_from))
    others = [int(f) for f in analysis.frame_indices if int(f) not in made_from]
    return work, persona, bake, others[::8]


def test_the_baked_persona_matches_frames_it_was_not_made_from(sample_bake) -> None:
    """Table 1's photo error at held-out frames of the sample drops by at least 20 %."""
    from ml_backend.texture.persona_texture import views_for
    from ml_backend.texture.photometric import photometric_error

    work, persona, bake, held = sample_bake
    views = views_for(work, persona, held)
    assert [v.frame for v in views] == held  # tracked on exactly those frames
    before = np.median(photometric_error(persona, views))
    after = np.median(photometric_error(dataclasses.replace(persona, albedo=bake.albedo), views))
    assert after < 0.8 * before, (before, after)
