"""Read MediaPipe's canonical face mesh from ``geometry_pipeline_metadata_landmarks.binarypb``.

The file is a ``mediapipe.face_geometry.GeometryPipelineMetadata`` protobuf
(``mediapipe/modules/face_geometry/protos/geometry_pipeline_metadata.proto``)::

    GeometryPipelineMetadata { Mesh3d canonical_mesh = 1; repeated WeightedLandmarkRef ... = 2;
                               InputSource input_source = 3; }
    Mesh3d { VertexType vertex_type = 1; PrimitiveType primitive_type = 2;
             repeated float vertex_buffer = 3; repeated uint32 index_buffer = 4; }

``vertex_buffer`` holds x, y, z, u, v per vertex (``VERTEX_PT``): centimeters, Y up, the face
toward +Z; UV with v down from the top (MediaPipe's texture convention).  This module is a
minimal protobuf *wire-format* reader (varints, length-delimited, fixed32/64) so the build
needs no protobuf package.  Build time only.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError

WIRE_VARINT = 0
WIRE_FIXED64 = 1
WIRE_LENGTH_DELIMITED = 2
WIRE_FIXED32 = 5
VARINT_PAYLOAD_BITS = 7
VARINT_CONTINUE = 0x80
VARINT_MASK = 0x7F
TAG_FIELD_SHIFT = 3
TAG_WIRE_MASK = 0x7

FIELD_CANONICAL_MESH = 1
FIELD_VERTEX_TYPE = 1
FIELD_PRIMITIVE_TYPE = 2
FIELD_VERTEX_BUFFER = 3
FIELD_INDEX_BUFFER = 4
VERTEX_TYPE_PT = 0
PRIMITIVE_TRIANGLE = 0
FLOATS_PER_VERTEX = 5
"""x, y, z, u, v."""
CANONICAL_VERTEX_COUNT = 468


@dataclass(frozen=True)
class CanonicalMesh:
    """MediaPipe's canonical face mesh in its own frame.

    ``positions (468, 3)`` float64 centimeters, Y up, face toward +Z;
    ``uv (468, 2)`` MediaPipe texture coordinates (v measured downward);
    ``faces (898, 3)`` int64 vertex indices.
    """

    positions: np.ndarray
    uv: np.ndarray
    faces: np.ndarray


def read_varint(data: bytes, pos: int) -> tuple[int, int]:
    """Decode one base-128 varint at ``pos``; return (value, next position)."""
    value = 0
    shift = 0
    while True:
        if pos >= len(data):
            raise FormatError("protobuf: truncated varint; re-run tools/fetch_mediapipe.py.")
        byte = data[pos]
        pos += 1
        value |= (byte & VARINT_MASK) << shift
        if not byte & VARINT_CONTINUE:
            return value, pos
        shift += VARINT_PAYLOAD_BITS


def iter_fields(data: bytes) -> list[tuple[int, int, int | bytes]]:
    """Split one message into (field number, wire type, value) triples.

    Varints come back as ints, length-delimited fields as bytes, fixed32/fixed64 as their raw
    little-endian bytes.  Raises :class:`FormatError` on an unknown wire type or truncation.
    """
    fields: list[tuple[int, int, int | bytes]] = []
    pos = 0
    while pos < len(data):
        tag, pos = read_varint(data, pos)
        number, wire = tag >> TAG_FIELD_SHIFT, tag & TAG_WIRE_MASK
        value: int | bytes
        if wire == WIRE_VARINT:
            value, pos = read_varint(data, pos)
        elif wire == WIRE_LENGTH_DELIMITED:
            length, pos = read_varint(data, pos)
            value = data[pos : pos + length]
            pos += length
        elif wire == WIRE_FIXED32:
            value = data[pos : pos + 4]
            pos += 4
        elif wire == WIRE_FIXED64:
            value = data[pos : pos + 8]
            pos += 8
        else:
            raise FormatError(f"protobuf: unsupported wire type {wire}; the file is not a binarypb.")
        if pos > len(data):
            raise FormatError("protobuf: message truncated; re-run tools/fetch_mediapipe.py.")
        fields.append((number, wire, value))
    return fields


def _repeated_floats(fields: list[tuple[int, int, int | bytes]], number: int) -> list[float]:
    out: list[float] = []
    for n, wire, value in fields:
        if n != number:
            continue
        assert isinstance(value, bytes)
        if wire == WIRE_LENGTH_DELIMITED:  # packed
            out.extend(struct.unpack(f"<{len(value) // 4}f", value))
        elif wire == WIRE_FIXED32:
            out.append(struct.unpack("<f", value)[0])
    return out


def _repeated_varints(fields: list[tuple[int, int, int | bytes]], number: int) -> list[int]:
    out: list[int] = []
    for n, wire, value in fields:
        if n != number:
            continue
        if wire == WIRE_LENGTH_DELIMITED:  # packed
            assert isinstance(value, bytes)
            pos = 0
            while pos < len(value):
                item, pos = read_varint(value, pos)
                out.append(item)
        elif wire == WIRE_VARINT:
            assert isinstance(value, int)
            out.append(value)
    return out


def parse_canonical_mesh(data: bytes) -> CanonicalMesh:
    """Parse GeometryPipelineMetadata bytes into the canonical mesh, validating its layout."""
    meshes = [v for n, w, v in iter_fields(data) if n == FIELD_CANONICAL_MESH and w == WIRE_LENGTH_DELIMITED]
    if len(meshes) != 1:
        raise FormatError("binarypb: expected one canonical_mesh; re-run tools/fetch_mediapipe.py.")
    mesh_bytes = meshes[0]
    assert isinstance(mesh_bytes, bytes)
    fields = iter_fields(mesh_bytes)
    for number, expected in ((FIELD_VERTEX_TYPE, VERTEX_TYPE_PT), (FIELD_PRIMITIVE_TYPE, PRIMITIVE_TRIANGLE)):
        values = _repeated_varints(fields, number)
        if values and values[-1] != expected:
            raise FormatError(f"binarypb: canonical_mesh field {number} is {values[-1]}, not {expected}.")
    vertex_buffer = np.asarray(_repeated_floats(fields, FIELD_VERTEX_BUFFER), dtype=np.float64)
    index_buffer = np.asarray(_repeated_varints(fields, FIELD_INDEX_BUFFER), dtype=np.int64)
    if vertex_buffer.size != CANONICAL_VERTEX_COUNT * FLOATS_PER_VERTEX or index_buffer.size % 3:
        raise FormatError(
            f"binarypb: {vertex_buffer.size} vertex floats / {index_buffer.size} indices do not form "
            f"{CANONICAL_VERTEX_COUNT} x,y,z,u,v vertices and triangles; re-run tools/fetch_mediapipe.py."
        )
    vertices = vertex_buffer.reshape(CANONICAL_VERTEX_COUNT, FLOATS_PER_VERTEX)
    faces = index_buffer.reshape(-1, 3)
    if faces.min() < 0 or faces.max() >= CANONICAL_VERTEX_COUNT:
        raise FormatError("binarypb: index_buffer refers to missing vertices.")
    return CanonicalMesh(positions=vertices[:, :3].copy(), uv=vertices[:, 3:].copy(), faces=faces)


def read_canonical_mesh(path: Path) -> CanonicalMesh:
    """Read and parse the binarypb at ``path``; a missing file names the fetch tool."""
    if not path.is_file():
        raise FormatError(f"{path} not found; run `python3 tools/fetch_mediapipe.py` (needs npm) first.")
    return parse_canonical_mesh(path.read_bytes())
