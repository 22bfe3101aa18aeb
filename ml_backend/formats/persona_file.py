"""The persona file: a zip holding ``manifest.json`` plus one ``.npy`` member per array.

Never pickled; see ``docs/formats.md``.  :func:`load` validates everything and raises
:class:`~ml_backend.errors.FormatError` on any problem; :func:`save` writes atomically.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from .. import __version__
from ..errors import FacePersonaError, FormatError, InputError
from .dynamic_albedo import DynamicAlbedo
from .npzio import ZIP_READ_ERRORS, atomic_write, read_npy_member, write_npy_member
from .persona import Persona

PERSONA_FORMAT = "facepersona.persona"
PERSONA_VERSION = 2
"""Version 2: the static albedo may be finer than the dynamic maps (a texture baked from frames)."""
READABLE_VERSIONS = (1, 2)
"""Version 1 files (every albedo map the same size) read unchanged."""
MANIFEST_NAME = "manifest.json"
MAX_MANIFEST_BYTES = 1 << 22
"""A manifest larger than 4 MiB is treated as damage."""


PRUNE_TOLERANCE = 1e-5
"""Default: a dynamic map whose ``max |A_i Delta_i|`` is at most this is saved as zero.

1e-5 is 1/390 of an 8-bit level, so even all 56 maps pruned at weight 1 move a
texel by less than a sixth of a level."""

DYNAMIC_DTYPES = ("float16", "float32")
"""Storage dtypes for the dynamic albedo maps (always float32 in memory)."""

DEFAULT_DYNAMIC_DTYPE = "float16"
"""float16 halves the largest member; its error (<= 2**-11 relative, i.e. <= 2.5e-4 for
|Delta| <= 0.5) is far below one 8-bit level (3.9e-3).  Use "float32" for bit-exact files."""

ARRAY_MEMBERS: dict[str, str] = {
    "neutral": "neutral.npy",
    "blendshapes": "blendshapes.npy",
    "faces": "faces.npy",
    "uv": "uv.npy",
    "albedo": "albedo.npy",
    "albedo_dynamic": "albedo_dynamic.npy",
    "masks": "masks.npy",
    "vertex_part": "vertex_part.npy",
    "face_part": "face_part.npy",
}
"""Persona field -> zip member name."""


# --------------------------------------------------------------------------- saving


def save(
    persona: Persona,
    path: str | os.PathLike[str],
    *,
    dynamic_dtype: str = DEFAULT_DYNAMIC_DTYPE,
    prune_tolerance: float = PRUNE_TOLERANCE,
) -> Path:
    """Write ``persona`` to ``path`` atomically (temp file in the same folder + ``os.replace``).

    ``dynamic_dtype``: "float16" (default, see :data:`DEFAULT_DYNAMIC_DTYPE`) or "float32".
    ``prune_tolerance``: dynamic maps with ``max |A_i Delta_i| <= prune_tolerance`` are saved
    as zero (recorded in the manifest); pass 0 to keep every non-zero map.
    """
    if not isinstance(persona, Persona):
        raise InputError(f"save() takes a Persona, got {type(persona).__name__}")
    if dynamic_dtype not in DYNAMIC_DTYPES:
        raise InputError(f"dynamic_dtype must be one of {DYNAMIC_DTYPES}, got {dynamic_dtype!r}")
    if not (
        isinstance(prune_tolerance, int | float) and math.isfinite(prune_tolerance) and prune_tolerance >= 0
    ):
        raise InputError(f"prune_tolerance must be a finite number >= 0, got {prune_tolerance!r}")
    dynamic = persona.albedo_dynamic.pruned(persona.mask_at_dynamic_size, float(prune_tolerance))
    stored = list(dynamic.stored_indices)
    height, width = persona.albedo_dynamic.shape[1:3]
    packed = np.zeros((len(stored), height, width, 3), dtype=dynamic_dtype)
    for slot, index in enumerate(stored):
        packed[slot] = dynamic.map(index)

    arrays: dict[str, np.ndarray] = {
        "neutral": persona.neutral,
        "blendshapes": persona.blendshapes,
        "faces": persona.faces,
        "uv": persona.uv,
        "albedo": persona.albedo,
        "albedo_dynamic": packed,
        "masks": persona.masks,
    }
    if persona.vertex_part is not None:
        arrays["vertex_part"] = persona.vertex_part
    if persona.face_part is not None:
        arrays["face_part"] = persona.face_part

    metadata = dict(persona.metadata)
    metadata.setdefault("software_version", __version__)
    metadata.setdefault("created", datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"))
    manifest = {
        "format": PERSONA_FORMAT,
        "version": PERSONA_VERSION,
        "template_id": persona.template_id,
        "units": persona.units,
        "blendshape_names": list(persona.blendshape_names),
        "members": {
            key: {"file": ARRAY_MEMBERS[key], "dtype": array.dtype.name, "shape": list(array.shape)}
            for key, array in arrays.items()
        },
        "albedo_dynamic": {
            "stored": stored,
            "pruned_as_zero": list(dynamic.zero_indices),
            "storage_dtype": dynamic_dtype,
            "prune_tolerance": float(prune_tolerance),
            "size": [int(height), int(width)],
        },
        "metadata": metadata,
    }

    def write(handle: BinaryIO) -> None:
        with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
            archive.writestr(MANIFEST_NAME, json.dumps(manifest, indent=1, allow_nan=False))
            for key, array in arrays.items():
                write_npy_member(archive, ARRAY_MEMBERS[key], array)

    return atomic_write(path, write)


# --------------------------------------------------------------------------- loading


def _field(manifest: Mapping[str, Any], key: str, kind: type | tuple[type, ...], label: str) -> Any:
    if key not in manifest:
        raise FormatError(f"{label}: manifest lacks {key!r}; the file is incomplete, re-export it")
    value = manifest[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise FormatError(f"{label}: manifest field {key!r} has the wrong type; re-export the file")
    return value


def _read_manifest(archive: zipfile.ZipFile, label: str) -> dict[str, Any]:
    try:
        info = archive.getinfo(MANIFEST_NAME)
    except KeyError:
        raise FormatError(
            f"{label}: no {MANIFEST_NAME}; this is not a FacePersona persona file (or it is damaged)"
        ) from None
    if info.file_size > MAX_MANIFEST_BYTES:
        raise FormatError(f"{label}: {MANIFEST_NAME} is implausibly large; the file is damaged")
    try:
        manifest = json.loads(archive.read(MANIFEST_NAME).decode("utf-8"))
    except (json.JSONDecodeError, RecursionError) as error:
        raise FormatError(
            f"{label}: {MANIFEST_NAME} is not valid JSON ({error}); the file is damaged"
        ) from None
    if not isinstance(manifest, dict):
        raise FormatError(f"{label}: {MANIFEST_NAME} is not a JSON object; the file is damaged")
    return manifest


def _check_header(manifest: Mapping[str, Any], label: str) -> None:
    fmt = manifest.get("format")
    if fmt != PERSONA_FORMAT:
        raise FormatError(
            f"{label}: format is {fmt!r}, expected {PERSONA_FORMAT!r}; this is not a persona file"
        )
    version = manifest.get("version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        raise FormatError(
            f"{label}: persona format version {version!r} is not supported (this FacePersona reads "
            f"versions {', '.join(map(str, READABLE_VERSIONS))}); update FacePersona or re-export the persona"
        )


def _index_list(value: Any, count: int, key: str, label: str) -> list[int]:
    ok = isinstance(value, list) and all(isinstance(i, int) and not isinstance(i, bool) for i in value)
    if not ok or any(not 0 <= i < count for i in value) or len(set(value)) != len(value):
        raise FormatError(
            f"{label}: albedo_dynamic.{key} is not a list of distinct indices in 0..{count - 1}"
        )
    return list(value)


def _load_arrays(archive: zipfile.ZipFile, manifest: Mapping[str, Any], label: str) -> dict[str, np.ndarray]:
    members = _field(manifest, "members", dict, label)
    names = _field(manifest, "blendshape_names", list, label)
    dyn = _field(manifest, "albedo_dynamic", dict, label)
    storage = dyn.get("storage_dtype")
    if storage not in DYNAMIC_DTYPES:
        raise FormatError(f"{label}: albedo_dynamic.storage_dtype {storage!r} is not one of {DYNAMIC_DTYPES}")
    expected_dtypes = {
        "neutral": "float32",
        "blendshapes": "float32",
        "faces": "int32",
        "uv": "float32",
        "albedo": "float32",
        "albedo_dynamic": storage,
        "masks": "float32",
        "vertex_part": "uint8",
        "face_part": "uint8",
    }
    arrays: dict[str, np.ndarray] = {}
    for key, member in ARRAY_MEMBERS.items():
        entry = members.get(key)
        if entry is None:
            if key in ("vertex_part", "face_part"):
                continue
            raise FormatError(
                f"{label}: manifest lists no {key!r} array; the file is incomplete, re-export it"
            )
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not (isinstance(shape, list) and all(isinstance(s, int) and s >= 0 for s in shape)):
            raise FormatError(f"{label}: manifest entry for {key!r} has no valid shape; the file is damaged")
        arrays[key] = read_npy_member(archive, member, expected_dtypes[key], shape, label)
    stored = _index_list(dyn.get("stored"), len(names), "stored", label)
    pruned = _index_list(dyn.get("pruned_as_zero"), len(names), "pruned_as_zero", label)
    if sorted(stored + pruned) != list(range(len(names))):
        raise FormatError(
            f"{label}: albedo_dynamic.stored and .pruned_as_zero must together list each of the "
            f"{len(names)} blendshapes once; the file is damaged"
        )
    packed = arrays["albedo_dynamic"]
    if packed.ndim != 4 or packed.shape[0] != len(stored):
        raise FormatError(
            f"{label}: albedo_dynamic.npy holds {packed.shape[:1]} maps, manifest says {len(stored)} are stored"
        )
    arrays["albedo_dynamic_indices"] = np.asarray(stored, dtype=np.int64)
    return arrays


def load(path: str | os.PathLike[str]) -> Persona:
    """Read and validate a persona file; raises :class:`FormatError` (or :class:`InputError` if absent)."""
    target = Path(path)
    label = str(target)
    if not target.is_file():
        raise InputError(f"persona file {label} does not exist; check the path")
    try:
        with zipfile.ZipFile(target) as archive:
            manifest = _read_manifest(archive, label)
            _check_header(manifest, label)
            arrays = _load_arrays(archive, manifest, label)
        names = manifest["blendshape_names"]
        packed = arrays.pop("albedo_dynamic")
        indices = arrays.pop("albedo_dynamic_indices")
        albedo = arrays["albedo"]
        size = manifest["albedo_dynamic"].get("size", list(albedo.shape[:2]))  # v1: the albedo's size
        if (
            albedo.ndim != 3
            or not (
                isinstance(size, list) and len(size) == 2 and all(isinstance(n, int) and n > 0 for n in size)
            )
            or packed.shape[1:] != (size[0], size[1], 3)
        ):
            raise FormatError(
                f"{label}: albedo_dynamic maps do not match their recorded size; the file is damaged"
            )
        maps = {int(i): packed[slot].astype(np.float32) for slot, i in enumerate(indices)}
        dynamic = DynamicAlbedo(len(names), size[0], size[1], maps)
        metadata = manifest.get("metadata", {})
        if not isinstance(metadata, dict):
            raise FormatError(f"{label}: manifest 'metadata' is not a JSON object; the file is damaged")
        return Persona(
            template_id=_field(manifest, "template_id", str, label),
            blendshape_names=tuple(names),
            albedo_dynamic=dynamic,
            metadata=metadata,
            units=_field(manifest, "units", str, label),
            **arrays,
        )
    except FormatError:
        raise
    except FacePersonaError as error:
        raise FormatError(f"{label}: invalid persona: {error}") from None
    except ZIP_READ_ERRORS as error:
        raise FormatError(
            f"{label}: not a readable persona file ({type(error).__name__}: {error}); "
            "it is truncated or damaged, re-export it"
        ) from None
