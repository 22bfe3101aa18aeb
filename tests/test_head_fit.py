"""Landmarks found on head meshes that are not the template, the fit, and generated shape keys."""

from __future__ import annotations

import numpy as np
import pytest
from head_meshes import demosthenes, retopologised_template, stylized

from ml_backend import template as template_module
from ml_backend.errors import InputError, NoFaceError
from ml_backend.transfer.alignment import Similarity, align_by_topology, residual_warp
from ml_backend.transfer.head_alignment import DETECTED, align_detected
from ml_backend.transfer.head_landmarks import MAX_VERTICES, find_head_landmarks
from ml_backend.transfer.shape_key_transfer import generate_shape_keys

KEYS = ("jawOpen", "eyeBlinkLeft", "mouthSmileLeft", "browInnerUp")
"""A spread of blendshapes: the jaw, a lid, a mouth corner, the brows."""


@pytest.fixture(scope="module")
def face():
    return template_module.load()


@pytest.fixture(scope="module")
def retopologised():
    return retopologised_template()


@pytest.fixture(scope="module")
def detected(retopologised):
    return find_head_landmarks(retopologised.vertices, retopologised.faces, name="retopologised")


def _subset(face, names=KEYS):
    index = [face.names.index(n) for n in names]
    return np.asarray(face.blendshapes, np.float64)[index], tuple(names)


def test_landmarks_land_on_the_features_of_another_topology(face, retopologised, detected) -> None:
    """Every landmark is placed; the median is within 5 % of the eye distance of the true vertex
    (the detector's own error on renders is 3-4.5 %)."""
    truth = retopologised.landmarks(face.landmarks468)
    error = np.linalg.norm(detected.points - truth, axis=1)
    eye = np.linalg.norm(truth[33] - truth[263])
    assert detected.found.all()
    assert np.median(error) / eye < 0.05, np.median(error) / eye
    assert detected.turn_deg == 0.0 and detected.views == (0.0, -30.0, 30.0)


def test_keys_on_another_topology_match_the_templates_own(face, retopologised, detected) -> None:
    """Through the detected landmarks and ICP, each generated key lies within 5 % of the key's
    motion of the template's own shape (the surfaces coincide, the topologies do not)."""
    alignment = align_detected(
        detected, retopologised.vertices, retopologised.faces, face.neutral, face.faces, face.landmarks468
    )
    assert alignment.method == DETECTED and alignment.rms_m < 0.0005
    shapes, names = _subset(face)
    keys = generate_shape_keys(
        retopologised.vertices, retopologised.faces, alignment, face.neutral, shapes, face.faces, names
    )
    assert keys.names == names and keys.region.min() > 0.99
    for name in names:
        truth = retopologised.shapes[face.names.index(name)]
        motion = np.linalg.norm(truth - retopologised.vertices, axis=1)
        moving = motion > 0.0005 * retopologised.scale
        error = np.linalg.norm(keys.positions[names.index(name)] - truth, axis=1)
        assert error[moving].mean() < 0.05 * motion[moving].mean(), name


def test_deformation_transfer_is_exact_on_the_shared_topology(face) -> None:
    target = np.asarray(face.neutral, np.float64) * 3.0 + 1.0
    alignment = align_by_topology(target, face.neutral, face.landmarks468)
    shapes, names = _subset(face)
    keys = generate_shape_keys(target, face.faces, alignment, face.neutral, shapes, face.faces, names)
    np.testing.assert_allclose(keys.positions, shapes * 3.0 + 1.0, atol=1e-7)


def test_keys_the_mesh_has_are_skipped_and_listed(face) -> None:
    target = np.asarray(face.neutral, np.float64)
    alignment = align_by_topology(target, face.neutral, face.landmarks468)
    shapes, names = _subset(face)
    keys = generate_shape_keys(
        target, face.faces, alignment, face.neutral, shapes, face.faces, names, existing=("jawOpen", "x")
    )
    assert keys.skipped == ("jawOpen",) and "jawOpen" not in keys.names and len(keys.positions) == 3


def test_a_head_turned_away_is_found_by_turning_it(face) -> None:
    turned = np.asarray(face.neutral, np.float64) * np.array([-1.0, -1.0, 1.0])
    found = find_head_landmarks(turned, face.faces, name="backwards")
    assert found.turn_deg == 180.0 and any("turned" in n for n in found.notes)
    truth = turned[np.asarray(face.landmarks468)]
    eye = np.linalg.norm(truth[33] - truth[263])
    assert np.nanmedian(np.linalg.norm(found.points - truth, axis=1)) / eye < 0.05


def test_a_scanned_bust_gets_a_jaw_and_a_smile() -> None:
    """Demosthenes (a photogrammetry scan, other topology and proportions, hair, a bust): the face
    is found, the jaw key lowers the chin, the smile raises and widens the left mouth corner, the
    back of the head does not move."""
    face = template_module.load()
    vertices, faces = demosthenes()
    found = find_head_landmarks(vertices, faces, name="Demosthenes")
    assert found.found.sum() >= 460
    alignment = align_detected(found, vertices, faces, face.neutral, face.faces, face.landmarks468)
    shapes, names = _subset(face, ("jawOpen", "mouthSmileLeft"))
    keys = generate_shape_keys(vertices, faces, alignment, face.neutral, shapes, face.faces, names)
    unit = found.eye_distance
    chin = np.argmin(np.linalg.norm(vertices - found.points[152], axis=1))
    corner = np.argmin(np.linalg.norm(vertices - found.points[291], axis=1))
    assert keys.positions[0, chin, 2] < vertices[chin, 2] - 0.05 * unit
    lift = keys.positions[1, corner] - vertices[corner]
    assert lift[2] > 0.02 * unit and lift[0] > 0.02 * unit
    back = vertices[:, 1] > vertices[:, 1].max() - 0.3 * np.ptp(vertices[:, 1])
    assert np.abs(keys.positions[:, back] - vertices[back]).max() < 1e-9 * unit


def test_big_eyes_still_blink_most_of_the_way(face) -> None:
    """Eyes enlarged 1.35x: the generated blink closes at least 70 % of the bigger lid gap."""
    centers = [face.neutral[[33, 133, 159, 145]].mean(0), face.neutral[[263, 362, 386, 374]].mean(0)]
    target = stylized(face.neutral, np.asarray(centers))
    target = np.vstack([target, [[0.0, 0.2, 0.0]]])  # one stray vertex: not the template's topology
    found = find_head_landmarks(target, face.faces, name="stylized")
    alignment = align_detected(found, target, face.faces, face.neutral, face.faces, face.landmarks468)
    shapes, names = _subset(face, ("eyeBlinkLeft",))
    keys = generate_shape_keys(target, face.faces, alignment, face.neutral, shapes, face.faces, names)
    before = np.linalg.norm(target[386] - target[374])
    after = np.linalg.norm(keys.positions[0, 386] - keys.positions[0, 374])
    assert after < 0.3 * before, (before, after)


def test_a_mesh_without_a_face_says_to_mark_the_landmarks() -> None:
    u, v = np.meshgrid(np.linspace(0, np.pi, 24), np.linspace(0, 2 * np.pi, 48))
    points = np.stack([np.sin(u) * np.cos(v), np.sin(u) * np.sin(v), np.cos(u)], -1).reshape(-1, 3) * 0.1
    rows, cols = u.shape
    quads = [
        (r * cols + c, r * cols + c + 1, (r + 1) * cols + c) for r in range(rows - 1) for c in range(cols - 1)
    ]
    with pytest.raises(NoFaceError, match="fp_ vertex groups"):
        find_head_landmarks(points, np.asarray(quads), name="Sphere")


def test_meshes_it_cannot_render_are_refused_before_rendering() -> None:
    with pytest.raises(InputError, match="decimated copy"):
        find_head_landmarks(np.zeros((MAX_VERTICES + 1, 3)), np.zeros((1, 3), np.int64), name="Huge")
    with pytest.raises(InputError, match="NaN"):
        find_head_landmarks(np.full((3, 3), np.nan), np.array([[0, 1, 2]]), name="Broken")
    with pytest.raises(InputError, match="no faces"):
        find_head_landmarks(np.zeros((3, 3)), np.zeros((0, 3), np.int64), name="Points")


def test_the_smoothing_warp_misses_noisy_points_by_a_little() -> None:
    """Exact through the points without smoothing; with it, near them and never farther than the
    points' own noise."""
    rng = np.random.default_rng(3)
    source = rng.uniform(-0.05, 0.05, (80, 3))
    target = source + rng.normal(0, 0.002, source.shape)
    identity = Similarity(1.0, np.eye(3), np.zeros(3))
    exact = residual_warp(identity, source, target)
    smooth = residual_warp(identity, source, target, smoothing=0.02)
    np.testing.assert_allclose(exact.apply(source), target, atol=1e-9)
    miss = np.linalg.norm(smooth.apply(source) - target, axis=1)
    assert 1e-5 < miss.mean() < np.linalg.norm(target - source, axis=1).mean()


def test_two_faces_in_one_mesh_are_refused(face) -> None:
    shift = np.array([0.09, 0.0, 0.0])
    left = np.asarray(face.neutral, np.float64) - shift
    right = np.asarray(face.neutral, np.float64) + shift
    faces = np.concatenate([face.faces, np.asarray(face.faces) + len(left)])
    with pytest.raises(InputError, match="2 faces"):
        find_head_landmarks(np.vstack([left, right]), faces, name="Twins")


def test_a_non_manifold_mesh_still_gets_keys(face) -> None:
    """A fin on one edge (three triangles there) and a stray vertex: detection, fit and keys run."""
    vertices = np.vstack([np.asarray(face.neutral, np.float64), [[0.0, 0.05, 0.12], [0.0, 0.3, 0.0]]])
    a, b = np.asarray(face.faces)[0, :2]
    faces = np.vstack([face.faces, [[a, b, len(face.neutral)]]])
    found = find_head_landmarks(vertices, faces, name="Fin")
    alignment = align_detected(found, vertices, faces, face.neutral, face.faces, face.landmarks468)
    shapes, names = _subset(face, ("jawOpen",))
    keys = generate_shape_keys(vertices, faces, alignment, face.neutral, shapes, face.faces, names)
    assert np.isfinite(keys.positions).all() and keys.region.max() > 0.99
