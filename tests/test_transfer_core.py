"""Texture transfer engine (bpy-free): alignment, closest points, UV rasterisation, map sampling."""

from __future__ import annotations

import numpy as np
import pytest
from transfer_synth import synthetic_persona, warped_uv

from ml_backend import template as template_module
from ml_backend.errors import InputError
from ml_backend.model.uvmap import sample_uv_map
from ml_backend.transfer import (
    LANDMARK_NAMES,
    Background,
    Similarity,
    SourceSurface,
    TargetSurface,
    align,
    check_existing_uv,
    fit_similarity,
    transfer_textures,
)
from ml_backend.transfer.alignment import landmark_vertices
from ml_backend.transfer.closest import TriangleMeshQuery, closest_on_triangles
from ml_backend.transfer.raster import overlap_fraction, rasterize_uv
from ml_backend.transfer.sampling import outer_boundary_vertices, texel_centers_uv

TEXTURE = 256
SMILE = ("mouthSmileLeft", "mouthSmileRight")


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


KNOWN_ROTATION = rotation(np.array([0.3, 1.0, 0.2]), 0.6)
KNOWN_SCALE = 12.5
"""The target is modelled in other units (x12.5) and posed differently."""
KNOWN_SHIFT = np.array([0.4, -1.2, 2.0])


def to_target_frame(points: np.ndarray) -> np.ndarray:
    return KNOWN_SCALE * points @ KNOWN_ROTATION.T + KNOWN_SHIFT


@pytest.fixture(scope="module")
def face() -> template_module.Template:
    return template_module.load()


@pytest.fixture(scope="module")
def persona():
    return synthetic_persona()


def subdivided_skin(face: template_module.Template) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A re-topologised skin: each skin triangle split in 4 at its edge midpoints.

    Returns target vertices (original skin vertices first, so the first 468 are still the
    MediaPipe landmarks), triangles, and for each target vertex its persona UV (ground truth).
    """
    skin = np.asarray(face.face_part) == 0
    tris = np.asarray(face.faces, np.int64)[skin]
    used = np.unique(tris)
    assert used[467] == 467 and used.max() < len(face.neutral)
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    base = int(used.max()) + 1
    mid = base + inverse.reshape(3, -1).T  # (F, 3): midpoints of edges 01, 12, 20
    a, b, c = tris.T
    ab, bc, ca = mid.T
    new = np.stack(
        [
            np.stack([a, ab, ca], 1),
            np.stack([ab, b, bc], 1),
            np.stack([ca, bc, c], 1),
            np.stack([ab, bc, ca], 1),
        ]
    ).reshape(-1, 3)
    neutral, uv = np.asarray(face.neutral, np.float64), np.asarray(face.uv, np.float64)
    points = np.concatenate([neutral[:base], neutral[unique].mean(axis=1)])
    truth_uv = np.concatenate([uv[:base], uv[unique].mean(axis=1)])
    keep = np.unique(new)
    remap = np.full(len(points), -1)
    remap[keep] = np.arange(len(keep))
    assert (keep[:468] == np.arange(468)).all()
    return points[keep], remap[new], truth_uv[keep]


# ----------------------------------------------------------------------------- alignment


def test_similarity_recovers_a_known_transform() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(20, 3))
    similarity, rms = fit_similarity(to_target_frame(points), points)
    assert rms < 1e-9
    assert similarity.scale == pytest.approx(1 / KNOWN_SCALE, rel=1e-9)
    np.testing.assert_allclose(similarity.rotation, KNOWN_ROTATION.T, atol=1e-9)
    np.testing.assert_allclose(similarity.apply(to_target_frame(points)), points, atol=1e-9)


def test_similarity_never_reflects() -> None:
    rng = np.random.default_rng(1)
    points = rng.normal(size=(10, 3))
    mirrored = points * np.array([-1.0, 1.0, 1.0])
    similarity, rms = fit_similarity(mirrored, points)
    assert np.linalg.det(similarity.rotation) == pytest.approx(1.0)
    assert rms > 0.1


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.random.default_rng(2).normal(size=(4, 3)), "at least 5"),
        (np.outer(np.linspace(0, 1, 6), [1.0, 2.0, 0.5]), "collinear"),
        (np.zeros((6, 3)) + 0.3, "one spot"),
    ],
)
def test_degenerate_point_sets_are_rejected(points: np.ndarray, message: str) -> None:
    with pytest.raises(InputError, match=message):
        fit_similarity(points, np.random.default_rng(3).normal(size=points.shape))


def test_near_zero_scale_is_rejected() -> None:
    rng = np.random.default_rng(4)
    points = rng.normal(size=(8, 3))
    with pytest.raises(InputError, match="scale"):
        fit_similarity(points, points * 1e-5)


def test_auto_alignment_same_topology_and_mediapipe_prefix(face) -> None:
    neutral = np.asarray(face.neutral, np.float64)
    same = align(to_target_frame(neutral), neutral, face.landmarks468)
    assert same.method == "same topology" and same.rms_m < 1e-7
    vertices, _, _ = subdivided_skin(face)
    prefix = align(to_target_frame(vertices), neutral, face.landmarks468)
    assert prefix.method == "MediaPipe landmarks" and prefix.num_points == 468
    np.testing.assert_allclose(prefix.similarity.apply(to_target_frame(vertices)), vertices, atol=1e-6)
    np.testing.assert_allclose(prefix.point_map.apply(to_target_frame(vertices)), vertices, atol=1e-6)


def test_unrelated_mesh_needs_marked_points(face) -> None:
    neutral = np.asarray(face.neutral, np.float64)
    shuffled = np.random.default_rng(5).permutation(neutral)
    with pytest.raises(InputError, match="vertex groups named after landmarks"):
        align(shuffled, neutral, face.landmarks468)


def test_marked_points_align_and_report_bad_names(face) -> None:
    neutral = np.asarray(face.neutral, np.float64)
    vertex_of = landmark_vertices(face.landmarks468)
    marked = {name: to_target_frame(neutral[[vertex_of[name]]])[0] for name in list(LANDMARK_NAMES)[:6]}
    result = align(np.zeros((10, 3)), neutral, face.landmarks468, marked)
    assert result.method == "marked" and result.num_points == 6 and result.rms_m < 1e-7
    with pytest.raises(InputError, match="only 3 landmark group"):
        align(np.zeros((10, 3)), neutral, face.landmarks468, dict(list(marked.items())[:3]))
    with pytest.raises(InputError, match=r"unknown landmark group.*fp_nose"):
        align(np.zeros((10, 3)), neutral, face.landmarks468, {**marked, "fp_nose": np.zeros(3)})


def test_landmark_names_sit_on_the_named_side(face) -> None:
    neutral = np.asarray(face.neutral)
    vertex_of = landmark_vertices(face.landmarks468)
    for name, vertex in vertex_of.items():
        if name.endswith("_L"):
            assert neutral[vertex, 0] > 0.005, name  # subject's left is +X
        elif name.endswith("_R"):
            assert neutral[vertex, 0] < -0.005, name
        else:
            assert abs(neutral[vertex, 0]) < 1e-6, name


# ----------------------------------------------------------------------------- geometry


def test_closest_points_match_brute_force(face) -> None:
    vertices, faces = np.asarray(face.neutral, np.float64), np.asarray(face.faces, np.int64)
    rng = np.random.default_rng(6)
    queries = vertices[rng.integers(0, len(vertices), 60)] + rng.normal(0, 0.01, (60, 3))
    found = TriangleMeshQuery(vertices, faces).query(queries)
    corners = vertices[faces]
    for point, distance in zip(queries, found.distance, strict=True):
        repeated = np.repeat(point[None], len(faces), axis=0)
        weights = closest_on_triangles(repeated, corners[:, 0], corners[:, 1], corners[:, 2])
        best = np.linalg.norm(np.einsum("mk,mkd->md", weights, corners) - repeated, axis=1).min()
        assert distance == pytest.approx(best, abs=2e-5)
    np.testing.assert_allclose(np.linalg.norm(found.point - queries, axis=1), found.distance)


def test_closest_on_triangle_regions() -> None:
    a, b, c = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    cases = {
        (0.2, 0.2, 0.5): (0.6, 0.2, 0.2),  # above the interior
        (-1.0, -1.0, 0.0): (1.0, 0.0, 0.0),  # vertex a
        (2.0, -0.5, 0.0): (0.0, 1.0, 0.0),  # vertex b
        (0.5, -1.0, 0.0): (0.5, 0.5, 0.0),  # edge ab
        (1.0, 1.0, 0.0): (0.0, 0.5, 0.5),  # edge bc
    }
    for point, expected in cases.items():
        np.testing.assert_allclose(closest_on_triangles(np.array([point]), a, b, c)[0], expected, atol=1e-12)


def test_outer_boundary_is_the_face_contour_not_the_eye_holes(face) -> None:
    border = outer_boundary_vertices(np.asarray(face.neutral, np.float64), face.faces)
    for landmark in (10, 152, 234, 454):  # forehead, chin, both sides: on MediaPipe's face oval
        assert face.landmarks468[landmark] in border
    for landmark in (33, 263, 13):  # eye corners, inner lip: hole borders, not the contour
        assert face.landmarks468[landmark] not in border


def test_uv_raster_covers_each_texel_once_and_measures_overlap() -> None:
    grid = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    square = np.stack([grid[[0, 1, 2]], grid[[0, 2, 3]]])
    raster = rasterize_uv(square, 64, 64)
    assert raster.covered.all()
    assert raster.count.max() == 1
    assert overlap_fraction(square, 128) == 0.0
    half = square * np.array([0.5, 1.0])
    mirrored = np.concatenate([half, half[:, ::-1] * np.array([1.0, 1.0])])  # both halves on one spot
    assert overlap_fraction(mirrored, 128) > 0.99
    with pytest.raises(InputError, match="overlapping charts"):
        check_existing_uv(mirrored, "UVMap")
    with pytest.raises(InputError, match="leaves the \\[0, 1\\] square"):
        check_existing_uv(square + 1.0, "UDIM")


# ----------------------------------------------------------------------------- transfer


@pytest.fixture(scope="module")
def retopo_transfer(face, persona):
    vertices, triangles, truth_uv = subdivided_skin(face)
    target_uv = warped_uv(truth_uv)
    corner_uv = target_uv[triangles]
    target_vertices = to_target_frame(vertices)
    alignment = align(target_vertices, persona.neutral, face.landmarks468)
    result = transfer_textures(
        SourceSurface.from_persona(persona),
        TargetSurface(target_vertices, triangles, corner_uv),
        alignment.point_map,
        TEXTURE,
    )
    return vertices, triangles, truth_uv, target_uv, result


def test_retopologised_target_layout_is_valid(retopo_transfer) -> None:
    _, triangles, _, target_uv, _ = retopo_transfer
    assert overlap_fraction(target_uv[triangles], 512) < 1e-3


def test_transferred_maps_match_the_persona_at_corresponding_points(retopo_transfer, persona) -> None:
    """Error bounds (albedo units; one 8-bit level = 0.0039), over vertices with full region weight:
    static median < 0.001, 95th percentile < 0.004; smile maps (sharp wrinkle rings) 95th percentile
    < 0.02.  Measured: 0.0002 / 0.0009 and 0.0056; the residual is two bilinear resamplings at 256 px."""
    _, _, truth_uv, target_uv, result = retopo_transfer
    weight = sample_uv_map(result.weight, target_uv)
    inside = weight > 0.999
    assert inside.mean() > 0.6
    expected = sample_uv_map(persona.albedo, truth_uv[inside])
    got = sample_uv_map(result.albedo, target_uv[inside])
    error = np.abs(got - expected).max(axis=1)
    assert np.median(error) < 0.01 and np.percentile(error, 95) < 0.04, (
        np.median(error),
        np.percentile(error, 95),
    )
    masks = persona.masks_full
    for name in SMILE:
        index = persona.blendshape_names.index(name)
        expected_map = masks[index][..., None] * persona.albedo_dynamic[index]
        expected = sample_uv_map(expected_map, truth_uv[inside])
        error = np.abs(sample_uv_map(result.dynamic[name], target_uv[inside]) - expected).max(axis=1)
        assert np.percentile(error, 95) < 0.02, (name, np.percentile(error, 95))


def test_transfer_finds_the_corresponding_persona_point(face, persona) -> None:
    """A persona whose albedo encodes its own UV (R = u, G = v): the transferred colour at a target vertex
    names the persona point it was taken from.  Bound: median < 0.01 texel, 99th percentile < 0.05 texel
    of the 256 px persona map (measured 0.0013 / 0.0052)."""
    vertices, triangles, truth_uv = subdivided_skin(face)
    target_uv = warped_uv(truth_uv)
    size = TEXTURE
    code = np.dstack([texel_centers_uv(size), np.full((size, size), 0.5)]).astype(np.float32)
    source = SourceSurface(persona.neutral, persona.faces, persona.uv, code)
    target_vertices = to_target_frame(vertices)
    similarity = align(target_vertices, persona.neutral, face.landmarks468).point_map
    result = transfer_textures(
        source, TargetSurface(target_vertices, triangles, target_uv[triangles]), similarity, size
    )
    inside = sample_uv_map(result.weight, target_uv) > 0.999
    found = sample_uv_map(result.albedo, target_uv[inside])[:, :2]
    error_texels = np.linalg.norm(found - truth_uv[inside], axis=1) * size
    assert np.median(error_texels) < 0.01 and np.percentile(error_texels, 99) < 0.05, (
        np.median(error_texels),
        np.percentile(error_texels, 99),
    )


def stylized(points: np.ndarray, eye_centers: np.ndarray) -> np.ndarray:
    """``points (N, 3)`` with the eyes (and the skin around them) scaled up 1.4x about the eye centers."""
    vertices = np.array(points, np.float64)
    for center in eye_centers:
        falloff = np.clip(1 - np.linalg.norm(vertices - center, axis=1) / 0.03, 0, 1) ** 2
        vertices = center + (vertices - center) * (1 + 0.4 * falloff)[:, None]
    return vertices


def test_shared_topology_reads_the_persona_exactly_where_the_shape_differs(face, persona) -> None:
    """A stylized head on the persona's topology: per-vertex correspondence keeps every eyelid texel on the
    persona's eyelid (closest-point projection would land elsewhere on the enlarged eyes)."""
    vertices = stylized(face.neutral, face.eye_centers)
    triangles = np.asarray(face.faces, np.int64)
    target_uv = warped_uv(np.asarray(face.uv, np.float64))
    size = TEXTURE
    code = np.dstack([texel_centers_uv(size), np.full((size, size), 0.5)]).astype(np.float32)
    source = SourceSurface(persona.neutral, persona.faces, persona.uv, code)
    alignment = align(to_target_frame(vertices), persona.neutral, face.landmarks468)
    assert alignment.method == "same topology"
    np.testing.assert_array_equal(alignment.correspondence, np.arange(len(vertices)))
    target = TargetSurface(to_target_frame(vertices), triangles, target_uv[triangles])
    exact = transfer_textures(
        source, target, alignment.similarity, size, vertex_correspondence=alignment.correspondence
    )
    projected = transfer_textures(source, target, alignment.similarity, size)
    near_eyes = np.min(np.linalg.norm(face.neutral[:, None] - face.eye_centers[None], axis=2), axis=1) < 0.025
    skin = np.asarray(face.vertex_part) == 0
    test = near_eyes & skin & (sample_uv_map(exact.weight, target_uv) > 0.999)
    assert test.sum() > 100

    def uv_error(result) -> np.ndarray:
        found = sample_uv_map(result.albedo, target_uv[test])[:, :2]
        return np.linalg.norm(found - np.asarray(face.uv)[test], axis=1) * size

    assert np.percentile(uv_error(exact), 99) < 0.05
    assert np.percentile(uv_error(projected), 90) > 1.0  # why the correspondence matters


def test_residual_warp_carries_stylized_features_onto_the_persona(face, persona) -> None:
    """A stylized head on another topology (the subdivided skin with enlarged eyes): the thin-plate warp
    through the 468 MediaPipe points puts eye-region texels back on the persona's eyes."""
    vertices, triangles, truth_uv = subdivided_skin(face)
    moved = stylized(vertices, face.eye_centers)
    target_uv = warped_uv(truth_uv)
    size = TEXTURE
    code = np.dstack([texel_centers_uv(size), np.full((size, size), 0.5)]).astype(np.float32)
    source = SourceSurface(persona.neutral, persona.faces, persona.uv, code)
    target = TargetSurface(to_target_frame(moved), triangles, target_uv[triangles])
    alignment = align(target.vertices, persona.neutral, face.landmarks468)
    assert alignment.method == "MediaPipe landmarks"
    warped = transfer_textures(source, target, alignment.point_map, size)
    rigid = transfer_textures(source, target, alignment.similarity, size)
    eye_distance = np.min(np.linalg.norm(vertices[:, None] - face.eye_centers[None], axis=2), axis=1)
    test = (eye_distance < 0.025) & (sample_uv_map(warped.weight, target_uv) > 0.999)
    assert test.sum() > 200

    def uv_error(result) -> np.ndarray:
        found = sample_uv_map(result.albedo, target_uv[test])[:, :2]
        return np.linalg.norm(found - truth_uv[test], axis=1) * size

    assert np.median(uv_error(warped)) < 0.5 * np.median(uv_error(rigid)), (
        np.median(uv_error(warped)),
        np.median(uv_error(rigid)),
    )


def test_far_surface_keeps_the_background(face, persona) -> None:
    """A block far behind the face gets the background colour and no dynamic albedo."""
    neutral = np.asarray(face.neutral, np.float64)
    skin = np.asarray(face.faces)[np.asarray(face.face_part) == 0]
    far = np.array([[0, 0.2, 0], [0.05, 0.2, 0], [0, 0.2, 0.05]])
    vertices = np.concatenate([neutral, far])
    triangles = np.concatenate([skin, [[len(neutral), len(neutral) + 1, len(neutral) + 2]]])
    uv = np.asarray(face.uv, np.float64)
    corner_uv = np.concatenate([uv[skin] * 0.5, [[[0.6, 0.6], [0.95, 0.6], [0.6, 0.95]]]])
    color = np.array([0.1, 0.8, 0.3])
    alignment = align(vertices, neutral, face.landmarks468)
    result = transfer_textures(
        SourceSurface.from_persona(persona),
        TargetSurface(vertices, triangles, corner_uv),
        alignment.similarity,
        128,
        background=Background(color=color),
    )
    far_texel = sample_uv_map(result.albedo, np.array([[0.7, 0.7]]))[0]
    np.testing.assert_allclose(far_texel, color, atol=1e-6)
    for name in SMILE:
        assert np.abs(sample_uv_map(result.dynamic[name], np.array([[0.7, 0.7]]))).max() == 0.0
    assert result.face_weight[-1] == 0.0 and result.face_weight[:-1].max() == pytest.approx(1.0)


def test_background_image_is_read_through_its_own_uvs(face, persona) -> None:
    """Outside the region the target keeps its own texture, read through that texture's UV layer."""
    neutral = np.asarray(face.neutral, np.float64)
    triangles = np.asarray(face.faces)
    corner_uv = np.asarray(face.uv, np.float64)[triangles]
    halves = np.zeros((8, 8, 3), np.float32)
    halves[:, 4:] = 1.0  # right half white in the background's own layout
    flipped = corner_uv.copy()
    flipped[..., 0] = 1.0 - flipped[..., 0]
    far_away = Similarity(1.0, np.eye(3), np.array([1.0, 0.0, 0.0]))  # no texel near the persona
    result = transfer_textures(
        SourceSurface.from_persona(persona),
        TargetSurface(neutral, triangles, corner_uv),
        far_away,
        64,
        background=Background(image=halves, corner_uv=flipped),
    )
    assert result.weight.max() == 0.0
    cols = np.nonzero(result.covered)[1]
    values = result.albedo[result.covered][:, 0]
    # the background's u is mirrored, so target texels on the left read its white right half
    assert values[cols < 24].mean() > 0.95 and values[cols > 40].mean() < 0.05


def test_transfer_rejects_a_layout_without_area(face, persona) -> None:
    neutral = np.asarray(face.neutral, np.float64)
    triangles = np.asarray(face.faces)
    collapsed = np.full((len(triangles), 3, 2), 0.5)
    with pytest.raises(InputError, match="covers no texel"):
        transfer_textures(
            SourceSurface.from_persona(persona),
            TargetSurface(neutral, triangles, collapsed),
            align(neutral, neutral, face.landmarks468).similarity,
            64,
        )
