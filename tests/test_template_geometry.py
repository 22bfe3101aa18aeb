"""The template's geometry: counts, parts, symmetry, openings, the protobuf reader."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from ml_backend.errors import FormatError
from ml_backend.template import EYEBALL, MOUTH_INTERIOR, SKIN, load
from ml_backend.template.mediapipe_geometry import parse_canonical_mesh
from ml_backend.template.topology import boundary_loops

FLIP_X = np.array([-1.0, 1.0, 1.0])
MIRROR_TOLERANCE_M = 1e-6
MIN_VERTICES, MAX_VERTICES = 7_000, 30_000


@pytest.fixture(scope="module")
def tpl():
    return load()


def test_counts_and_parts_are_contiguous(tpl):
    assert MIN_VERTICES <= tpl.num_vertices <= MAX_VERTICES
    for labels in (tpl.vertex_part, tpl.face_part):
        assert set(np.unique(labels)) == {SKIN, EYEBALL, MOUTH_INTERIOR}
        assert np.all(np.diff(labels.astype(int)) >= 0), "parts must be contiguous ranges, skin first"
    skin_faces = tpl.faces[tpl.face_part == SKIN]
    assert skin_faces.max() < (tpl.vertex_part == SKIN).sum()
    for label in (EYEBALL, MOUTH_INTERIOR):
        part_vertices = np.flatnonzero(tpl.vertex_part == label)
        faces = tpl.faces[tpl.face_part == label]
        assert np.isin(faces, part_vertices).all(), "a part's faces use only its own vertices"


def test_frame_and_units(tpl):
    p = tpl.neutral
    nose_tip, left_eye_outer, right_eye_outer, chin, forehead = 1, 263, 33, 152, 10
    assert p[nose_tip, 1] < p[:, 1].mean(), "the face looks toward -Y"
    assert p[left_eye_outer, 0] > 0 > p[right_eye_outer, 0], "X is the subject's left"
    assert p[forehead, 2] > p[nose_tip, 2] > p[chin, 2], "Z is up"
    assert 0.15 < p[forehead, 2] - p[chin, 2] < 0.20, "meters: a face is ~18 cm tall"


def test_mirror_map_is_an_exact_involution(tpl):
    m = tpl.mirror
    assert np.array_equal(m[m], np.arange(tpl.num_vertices))
    assert np.abs(tpl.neutral[m] * FLIP_X - tpl.neutral).max() < MIRROR_TOLERANCE_M
    assert np.array_equal(tpl.vertex_part[m], tpl.vertex_part)


def test_skin_is_open_at_eyes_and_mouth(tpl):
    loops = boundary_loops(tpl.faces[tpl.face_part == SKIN])
    assert len(loops) == 4, "outline, two eye holes, mouth slit"
    for landmark in (10, 263, 33, 13):
        assert sum(landmark in loop for loop in loops) == 1
    mouth = next(loop for loop in loops if 13 in loop)
    assert 14 in mouth, "upper and lower inner lips bound the same slit"


def test_uvs_in_unit_square_and_eye_centers_behind_lids(tpl):
    assert tpl.uv.min() >= 0.0 and tpl.uv.max() <= 1.0
    for side, (upper_mid, lower_mid) in enumerate(((386, 374), (159, 145))):
        center = tpl.eye_centers[side]
        lid = 0.5 * (tpl.neutral[upper_mid] + tpl.neutral[lower_mid])
        assert center[1] > lid[1], "the eye center sits behind the lid opening"
        eye = tpl.eye_vertex_side == side
        radius = np.linalg.norm(tpl.neutral[eye] - center, axis=1)
        assert np.ptp(radius) < 1e-6, "eyeball vertices lie on a sphere around the eye center"


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _field(number: int, wire: int, payload: bytes) -> bytes:
    return _varint(number << 3 | wire) + payload


def _encode_mesh(vertices: np.ndarray, indices: np.ndarray, packed: bool) -> bytes:
    floats = vertices.astype("<f4").tobytes()
    if packed:
        vertex_field = _field(3, 2, _varint(len(floats)) + floats)
        index_bytes = b"".join(_varint(int(i)) for i in indices)
        index_field = _field(4, 2, _varint(len(index_bytes)) + index_bytes)
    else:
        vertex_field = b"".join(_field(3, 5, struct.pack("<f", f)) for f in vertices.ravel())
        index_field = b"".join(_field(4, 0, _varint(int(i))) for i in indices)
    mesh = _field(1, 0, _varint(0)) + _field(2, 0, _varint(0)) + vertex_field + index_field
    landmark_ref = _field(1, 0, _varint(7)) + _field(2, 5, struct.pack("<f", 0.5))
    return (
        _field(3, 2, _varint(2) + b"\x08\x01")
        + _field(1, 2, _varint(len(mesh)) + mesh)
        + _field(2, 2, _varint(len(landmark_ref)) + landmark_ref)
    )


@pytest.mark.parametrize("packed", [True, False])
def test_protobuf_reader_round_trips_a_synthetic_mesh(packed):
    rng = np.random.default_rng(0)
    vertices = rng.normal(size=(468, 5)).astype(np.float32)
    indices = rng.integers(0, 468, size=300 * 3)
    mesh = parse_canonical_mesh(_encode_mesh(vertices, indices, packed))
    np.testing.assert_array_equal(mesh.positions, vertices[:, :3].astype(np.float64))
    np.testing.assert_array_equal(mesh.uv, vertices[:, 3:].astype(np.float64))
    np.testing.assert_array_equal(mesh.faces.ravel(), indices)


def test_protobuf_reader_rejects_wrong_vertex_count_and_truncation():
    vertices = np.zeros((467, 5), np.float32)
    with pytest.raises(FormatError, match="vertex floats"):
        parse_canonical_mesh(_encode_mesh(vertices, np.arange(3), packed=True))
    good = _encode_mesh(np.zeros((468, 5), np.float32), np.arange(3), packed=True)
    with pytest.raises(FormatError):
        parse_canonical_mesh(good[: len(good) // 2])
