"""Outputs checked before the work: every verb and operator proves it can write its results first.

A verb that computes for minutes and then fails to save is the worst kind of failure, so each
one calls :func:`check_output_file` (or :func:`check_output_dir`) on every path it will write
before it starts.  The check is a real write: a probe file is created and removed in the target
folder, which catches read-only mounts, ACLs and a full disk as well as permission bits (and
holds for root, whom ``os.access`` always answers yes).  Nothing is created at the output path
itself: a folder the verb will create is checked through the nearest folder above it that
exists.  Problems become an :class:`~ml_backend.errors.InputError` whose message names the
path and the fix.

The ``*_bytes`` functions are the size estimates the verbs check the free disk against: upper
bounds of the files' layouts, computed from the inputs' sizes.

:func:`describe_os_error` turns any ``OSError`` the engine meets later into the same kind of
one-line message, so the command line and the Blender operators never show a traceback for an
I/O failure.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from pathlib import Path

from .errors import InputError

FREE_SPACE_MARGIN = 1.10
"""Free disk required, as a multiple of a verb's size estimate (filesystem overhead, logs)."""

PROBE_PREFIX = ".facepersona-write-probe-"
"""Name prefix of the probe file created (and removed) to prove a folder is writable."""

FLOAT32_BYTES = 4
FLOAT16_BYTES = 2
INT32_BYTES = 4
UINT8_BYTES = 1
RGB = 3
XYZ = 3
UV = 2

MOTION_POSE_CHANNELS = 3 + 3 + 27 + 2 * 3
"""Per-frame float32 values of a motion besides its weights: rotation, translation, SH, eye rotations."""
MOTION_FRAME_NUMBER_BYTES = 8
"""A motion's per-frame source frame number (int64)."""
FILE_OVERHEAD_BYTES = 64 * 1024
"""Headers, manifest and names of one output file (npz members, JSON, zip directory)."""
CSV_CHARS_PER_CELL = 10
"""Characters of one Live Link CSV cell with its comma (``-0.123456,``; timecodes are longer)."""
KEYFRAME_BYTES = 80
"""One Blender keyframe (a BezTriple, uncompressed) of an action made from a motion."""
OBJ_CHARS_PER_FLOAT = 11
"""Characters of one OBJ coordinate with its separator (``-0.123456 ``, ``template.obj``'s format)."""
OBJ_CHARS_PER_INDEX = 7
"""Characters of one OBJ face index with its separator (``12345/``)."""
OBJ_FACE_CORNER_INDICES = 2 * 3
"""Indices on one OBJ face line (``f v/vt v/vt v/vt``)."""

_FIXES: dict[int, str] = {
    errno.EACCES: "choose a folder you can write to, or change its permissions",
    errno.EPERM: "choose a folder you can write to, or change its permissions",
    errno.EROFS: "the disk is read-only; choose a folder on a writable disk",
    errno.ENOSPC: "the disk is full; free some space or choose another disk",
    errno.EDQUOT: "the disk quota is exhausted; free some space or choose another disk",
    errno.ENOENT: "check the path; the file or a folder above it does not exist",
    errno.ENOTDIR: "a part of the path is a file, not a folder; check the path",
    errno.EISDIR: "the path is a folder; give a file name",
    errno.ENAMETOOLONG: "the path is too long; choose a shorter one",
}


def _fix_for(error: OSError) -> str:
    return _FIXES.get(error.errno or 0, "check the path, its permissions and the free disk space")


def describe_os_error(error: OSError, action: str = "cannot access") -> str:
    """A one-line message for an ``OSError``: the path, what the system said and the fix."""
    where = error.filename if error.filename is not None else "a file"
    reason = error.strerror or str(error)
    return f"{action} {where}: {reason}; {_fix_for(error)}"


def format_bytes(count: float) -> str:
    """``1536`` -> ``"1.5 KB"`` (decimal units, as disk tools print them)."""
    for unit in ("B", "KB", "MB", "GB"):
        if abs(count) < 1000 or unit == "GB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1000
    return f"{count:.1f} GB"


def _probe_writable(folder: Path, what: str) -> None:
    """Create and remove a small file in ``folder``; raises InputError naming ``what`` and the fix."""
    try:
        handle, name = tempfile.mkstemp(prefix=PROBE_PREFIX, dir=folder)
    except OSError as error:
        reason = error.strerror or str(error)
        raise InputError(
            f"cannot write {what}: {folder} is not writable ({reason}); {_fix_for(error)}"
        ) from None
    os.close(handle)
    with contextlib.suppress(OSError):
        os.unlink(name)


def _check_free_space(folder: Path, estimate_bytes: int, what: str) -> None:
    if estimate_bytes <= 0:
        return
    free = shutil.disk_usage(folder).free
    needed = int(estimate_bytes * FREE_SPACE_MARGIN)
    if free < needed:
        raise InputError(
            f"cannot write {what}: it needs about {format_bytes(needed)} but only {format_bytes(free)} "
            f"is free in {folder}; free some space or choose another disk"
        )


def _existing_ancestor(path: Path) -> Path:
    """The nearest path at or above ``path`` that exists (``.`` for a relative path with none)."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def _check_creatable(folder: Path, what: str) -> Path:
    """The folder above ``folder`` that exists, checked to be a folder; ``folder`` is not made."""
    above = _existing_ancestor(folder)
    if not above.is_dir():
        raise InputError(f"cannot write {what}: {above} is a file, not a folder; check the path")
    return above


def check_output_dir(folder: str | os.PathLike[str], estimate_bytes: int = 0, create: bool = True) -> Path:
    """Make sure results can be written into ``folder``: it is writable and its disk has room.

    ``create``: the folder may be missing (the verb creates it); the nearest folder above it
    that exists is checked instead, and nothing is created here.  ``estimate_bytes``: what the
    caller expects to write there.  Returns the folder's path.  Raises InputError with the fix.
    """
    path = Path(folder)
    what = f"into {path}"
    if path.exists() and not path.is_dir():
        raise InputError(f"cannot write {what}: {path} is a file, not a folder; give a folder path")
    if path.is_dir():
        writable = path
    elif create:
        writable = _check_creatable(path, what)
    else:
        raise InputError(f"cannot write {what}: folder {path} does not exist; create it first")
    _probe_writable(writable, what)
    _check_free_space(writable, estimate_bytes, what)
    return path


def check_output_file(
    path: str | os.PathLike[str], estimate_bytes: int = 0, create_folder: bool = False
) -> Path:
    """Make sure ``path`` can be written: its folder is writable (or, with ``create_folder``,
    can be created), the path is not a folder or a read-only file, and the disk has room for
    ``estimate_bytes``.  Nothing is written at ``path`` itself.  Returns the path; raises
    InputError naming the path and the fix."""
    target = Path(path)
    if target.is_dir():
        raise InputError(f"cannot write {target}: it is a folder; give a file name for the output")
    folder = target.parent if str(target.parent) else Path(".")
    if folder.is_dir():
        writable = folder
    elif folder.exists():
        raise InputError(f"cannot write {target}: {folder} is a file, not a folder; check the path")
    elif create_folder:
        writable = _check_creatable(folder, str(target))
    else:
        raise InputError(f"cannot write {target}: folder {folder} does not exist; create it first")
    _probe_writable(writable, str(target))
    _check_free_space(writable, estimate_bytes, str(target))
    if target.exists() and not os.access(target, os.W_OK):
        raise InputError(
            f"cannot overwrite {target}: the file is read-only; make it writable or choose another name"
        )
    return target


def check_workdir_output(
    workdir: str | os.PathLike[str],
    out: str | os.PathLike[str] | None,
    default_name: str,
    estimate_bytes: int,
    analyzed: bool,
) -> Path:
    """``out`` (or ``WORKDIR/default_name``) checked by :func:`check_output_file`; returns it.

    Without an analysis in ``workdir`` (``analyzed`` false) the default path is returned
    unchecked: the verb then fails on its input, before it computes or writes anything, with the
    message that names it.
    """
    target = Path(out) if out is not None else Path(workdir) / default_name
    if out is not None or analyzed:
        check_output_file(target, estimate_bytes)
    return target


def motion_bytes(frames: int, channels: int) -> int:
    """Upper bound of a motion ``.npz`` (``formats.motion``) of ``frames`` x ``channels`` weights."""
    per_frame = (channels + MOTION_POSE_CHANNELS) * FLOAT32_BYTES + MOTION_FRAME_NUMBER_BYTES
    return frames * per_frame + FILE_OVERHEAD_BYTES


def livelink_csv_bytes(frames: int) -> int:
    """Rough size of a Live Link Face CSV (``formats.livelink``) of ``frames`` rows."""
    from .formats.livelink import HEADER

    return (frames + 1) * len(HEADER) * CSV_CHARS_PER_CELL


def persona_bytes(vertices: int, faces: int, blendshapes: int, texture_size: int, dynamic_size: int) -> int:
    """Upper bound of a persona file (``formats.persona_file``, stored uncompressed): float32
    neutral, blendshapes and UVs, int32 faces, float32 static albedo (``texture_size`` square),
    every dynamic map stored as float16 and the float32 masks (``dynamic_size`` square)."""
    geometry = vertices * XYZ * FLOAT32_BYTES * (1 + blendshapes) + vertices * UV * FLOAT32_BYTES
    topology = faces * XYZ * INT32_BYTES + (vertices + faces) * UINT8_BYTES
    albedo = texture_size * texture_size * RGB * FLOAT32_BYTES
    texels = dynamic_size * dynamic_size * blendshapes
    dynamic = texels * RGB * FLOAT16_BYTES + texels * FLOAT32_BYTES
    return geometry + topology + albedo + dynamic + FILE_OVERHEAD_BYTES


def file_bytes(*paths: str | os.PathLike[str] | None) -> int:
    """Total size of those of ``paths`` that are files (0 for None, missing paths and folders)."""
    total = 0
    for path in paths:
        if path is not None and Path(path).is_file():
            total += Path(path).stat().st_size
    return total


def blend_bytes(base_bytes: int, keyframes: int = 0, shape_key_vertices: int = 0) -> int:
    """Upper estimate of a ``.blend`` written by the batch verbs: ``base_bytes`` (the persona or
    rig file it is made from; Blender compresses below that), ``keyframes`` animation keys and
    ``shape_key_vertices`` new shape-key positions (float32 x, y, z each)."""
    return (
        base_bytes
        + keyframes * KEYFRAME_BYTES
        + shape_key_vertices * XYZ * FLOAT32_BYTES
        + FILE_OVERHEAD_BYTES
    )


def obj_bytes(vertices: int, faces: int) -> int:
    """Rough size of an OBJ (``template.obj.write_obj``): positions, UVs and ``f v/vt`` faces."""
    return vertices * (XYZ + UV) * OBJ_CHARS_PER_FLOAT + faces * OBJ_FACE_CORNER_INDICES * OBJ_CHARS_PER_INDEX


def rgb_image_bytes(width: int, height: int) -> int:
    """Upper bound of an 8-bit RGB image file (a PNG compresses below its raw pixels)."""
    return width * height * RGB + FILE_OVERHEAD_BYTES


def persona_estimate(texture_size: int) -> int:
    """Upper bound of a persona made from the template at ``texture_size`` texels (:func:`persona_bytes`)."""
    from .template import load as load_template

    template = load_template()
    return persona_bytes(
        template.num_vertices,
        len(template.faces),
        template.num_blendshapes,
        texture_size,
        int(template.masks.shape[-1]),
    )
