"""The template asset ``ml_backend/assets/template_v1.npz``: keys, writing and validation.

npz, ``allow_pickle=False``.  Blendshapes are stored as float32 *offsets* from the neutral
(they compress well: most vertices do not move); :func:`read_asset` returns them as stored and
:func:`ml_backend.template.load` adds the neutral.  Every array is checked for presence, dtype
kind, shape and finiteness; any failure raises :class:`~ml_backend.errors.FormatError`
naming the key and the fix (rebuild with ``make template``).
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ..errors import FormatError

ASSET_FORMAT = "facepersona.template"
ASSET_VERSION = 1
UV_SIZE = 128
"""Side of the UV maps the paper uses with its 12K-vertex mesh (masks, albedo R_0, parsing T)."""
ALBEDO_HIRES_SIZE = 512
NUM_LANDMARKS_68 = 68
NUM_MEDIAPIPE_LANDMARKS = 468
NUM_EYES = 2
ASSET_FILE_MODE = 0o644
REBUILD_HINT = "rebuild it with `make template` (or reinstall FacePersona)"

# key -> (dtype kind, shape with names for sizes fixed by other keys)
SCHEMA: dict[str, tuple[str, tuple[str | int, ...]]] = {
    "neutral": ("f", ("V", 3)),
    "blendshape_offsets": ("f", ("K", "V", 3)),
    "names": ("U", ("K",)),
    "faces": ("i", ("F", 3)),
    "uv": ("f", ("V", 2)),
    "masks": ("f", ("K", UV_SIZE, UV_SIZE)),
    "albedo": ("f", (UV_SIZE, UV_SIZE, 3)),
    "albedo_hires": ("u", (ALBEDO_HIRES_SIZE, ALBEDO_HIRES_SIZE, 3)),
    "parsing_uv": ("u", (UV_SIZE, UV_SIZE)),
    "landmarks68": ("i", (NUM_LANDMARKS_68,)),
    "landmarks468": ("i", (NUM_MEDIAPIPE_LANDMARKS,)),
    "vertex_part": ("u", ("V",)),
    "face_part": ("u", ("F",)),
    "mirror": ("i", ("V",)),
    "eye_centers": ("f", (NUM_EYES, 3)),
    "eye_vertex_side": ("i", ("V",)),
}
SCALARS = ("format", "version", "template_id", "mask_threshold_m")


def write_asset(path: Path, arrays: dict[str, np.ndarray], template_id: str, mask_threshold_m: float) -> None:
    """Validate ``arrays`` against :data:`SCHEMA` and write them atomically (temp file, rename)."""
    payload = dict(arrays)
    payload["format"] = np.array(ASSET_FORMAT)
    payload["version"] = np.array(ASSET_VERSION)
    payload["template_id"] = np.array(template_id)
    payload["mask_threshold_m"] = np.array(mask_threshold_m)
    validate(payload, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez_compressed(tmp, **payload)
        os.chmod(tmp, ASSET_FILE_MODE)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_asset(path: Path) -> dict[str, np.ndarray]:
    """Load and validate an asset file; returns plain arrays (see :data:`SCHEMA`)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except FileNotFoundError as error:
        raise FormatError(f"template asset {path} is missing; {REBUILD_HINT}.") from error
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise FormatError(f"template asset {path} is unreadable ({error}); {REBUILD_HINT}.") from error
    validate(arrays, str(path))
    return arrays


def validate(arrays: dict[str, np.ndarray], source: str) -> None:
    """Check format/version, presence, dtype kind, shape consistency and finiteness."""
    for key in SCALARS:
        if key not in arrays:
            raise FormatError(f"{source}: key '{key}' missing; not a FacePersona template, {REBUILD_HINT}.")
    if str(arrays["format"]) != ASSET_FORMAT:
        raise FormatError(
            f"{source}: format is '{arrays['format']}', expected '{ASSET_FORMAT}'; {REBUILD_HINT}."
        )
    if int(arrays["version"]) != ASSET_VERSION:
        raise FormatError(
            f"{source}: template version {int(arrays['version'])}, this FacePersona reads {ASSET_VERSION}; "
            f"{REBUILD_HINT}."
        )
    sizes: dict[str, int] = {}
    for key, (kind, shape) in SCHEMA.items():
        if key not in arrays:
            raise FormatError(f"{source}: array '{key}' missing; {REBUILD_HINT}.")
        value = arrays[key]
        if value.dtype.kind != kind and not (kind == "i" and value.dtype.kind == "u" and key != "names"):
            raise FormatError(
                f"{source}: '{key}' has dtype {value.dtype}, expected kind '{kind}'; {REBUILD_HINT}."
            )
        if value.ndim != len(shape):
            raise FormatError(f"{source}: '{key}' has shape {value.shape}, expected {shape}; {REBUILD_HINT}.")
        for axis, expected in enumerate(shape):
            actual = value.shape[axis]
            if isinstance(expected, str):
                expected = sizes.setdefault(expected, actual)
            if actual != expected:
                raise FormatError(
                    f"{source}: '{key}' axis {axis} is {actual}, expected {expected} (from {shape}); {REBUILD_HINT}."
                )
        if kind == "f" and not np.isfinite(value).all():
            raise FormatError(f"{source}: '{key}' holds NaN or inf; {REBUILD_HINT}.")
    faces = arrays["faces"]
    num_vertices = sizes["V"]
    for key in ("faces", "landmarks68", "landmarks468", "mirror"):
        value = arrays[key]
        if value.size and (value.min() < 0 or value.max() >= num_vertices):
            raise FormatError(
                f"{source}: '{key}' indexes outside the {num_vertices} vertices; {REBUILD_HINT}."
            )
    if len(faces) == 0:
        raise FormatError(f"{source}: no faces; {REBUILD_HINT}.")
    masks = arrays["masks"]
    if masks.min() < 0.0 or masks.max() > 1.0:
        raise FormatError(f"{source}: attention masks leave [0, 1]; {REBUILD_HINT}.")
