"""Safe, atomic zip-of-.npy I/O shared by the persona and motion formats.

Writing: :func:`atomic_write` runs a writer on a temporary file in the target's
folder and then ``os.replace``-s it over the target, so a crash or an error
never leaves a partial file where a good one was.

Reading: :func:`read_npy_member` parses the ``.npy`` header *before* touching
the data, refuses object (pickled) dtypes, checks dtype and shape against what
the caller expects and only then loads with ``allow_pickle=False``.  Every
problem becomes a :class:`~ml_backend.errors.FormatError` naming the member.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import FormatError, InputError

MAX_MEMBER_BYTES = 1 << 32
"""Largest array member accepted (4 GiB): guards against forged sizes in a damaged file."""

NPY_HEADER_SLACK_BYTES = 1 << 16
"""Room for a .npy header on top of the array bytes when checking a member's size."""

MAX_NPY_HEADER_BYTES = 10_000
"""numpy's own default limit for a .npy header."""

ZIP_READ_ERRORS: tuple[type[BaseException], ...] = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    TypeError,
    IndexError,
    OverflowError,
    MemoryError,
    NotImplementedError,  # zipfile: unsupported compression method
    RuntimeError,  # zipfile: encrypted member (FacePersonaError is re-raised before this)
    UnicodeDecodeError,
    SyntaxError,  # a damaged .npy header dict
    tokenize.TokenError,  # numpy's fallback header filter on a damaged .npy header
)
"""Exceptions a damaged zip/npy can raise from the standard library and numpy."""

DEFAULT_FILE_MODE = 0o644
"""Permissions of a newly written file (owner read/write, others read)."""

ShapeSpec = Sequence[int | None]
"""An expected shape; ``None`` accepts any extent on that axis."""


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fileobj)`` on a temporary file next to ``path``, then rename it over ``path``.

    The temporary file lives in the same folder (so ``os.replace`` is atomic on
    one filesystem) and is removed if ``write`` raises.  Returns the final path.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"cannot write {target}: folder {folder} does not exist; create it first")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        # mkstemp creates 0600; give the result the old file's mode, or the usual 0644.
        os.chmod(tmp_name, target.stat().st_mode & 0o777 if target.exists() else DEFAULT_FILE_MODE)
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise
    return target


def write_npy_member(archive: zipfile.ZipFile, name: str, array: np.ndarray) -> None:
    """Store ``array`` as member ``name`` (a ``.npy``) of an open, writable zip, never pickled."""
    with archive.open(name, "w", force_zip64=True) as member:
        np.lib.format.write_array(member, np.asarray(array, order="C"), allow_pickle=False)


def read_npy_member(
    archive: zipfile.ZipFile,
    name: str,
    dtype: np.dtype | str | None,
    shape: ShapeSpec | None,
    label: str,
) -> np.ndarray:
    """Load member ``name`` of ``archive`` as an array of ``dtype`` and ``shape``.

    ``dtype=None`` accepts any non-object dtype; ``shape=None`` any shape.
    ``label`` names the file in error messages.  Raises :class:`FormatError`.
    """
    try:
        info = archive.getinfo(name)
    except KeyError:
        raise FormatError(
            f"{label}: member {name!r} is missing; the file is incomplete, re-export it"
        ) from None
    if info.file_size > MAX_MEMBER_BYTES:
        raise FormatError(f"{label}: member {name!r} claims {info.file_size} bytes; the file is damaged")
    try:
        data = archive.read(name)
    except ZIP_READ_ERRORS as error:
        raise FormatError(f"{label}: member {name!r} cannot be read ({error}); the file is damaged") from None
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            found_shape, _fortran, found_dtype = np.lib.format.read_array_header_1_0(
                stream, max_header_size=MAX_NPY_HEADER_BYTES
            )
        elif version in ((2, 0), (3, 0)):
            found_shape, _fortran, found_dtype = np.lib.format.read_array_header_2_0(
                stream, max_header_size=MAX_NPY_HEADER_BYTES
            )
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except ZIP_READ_ERRORS as error:
        raise FormatError(
            f"{label}: member {name!r} is not a valid .npy array ({error}); re-export it"
        ) from None
    if found_dtype.hasobject:
        raise FormatError(
            f"{label}: member {name!r} holds Python objects (pickled data), which are never loaded; "
            "re-export the file with FacePersona"
        )
    if dtype is not None and found_dtype != np.dtype(dtype):
        raise FormatError(
            f"{label}: member {name!r} has dtype {found_dtype}, expected {np.dtype(dtype)}; re-export it"
        )
    if shape is not None:
        ok = len(found_shape) == len(shape) and all(
            want is None or want == got for want, got in zip(shape, found_shape, strict=False)
        )
        if not ok:
            want_text = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
            raise FormatError(
                f"{label}: member {name!r} has shape {tuple(found_shape)}, expected {want_text}; re-export it"
            )
    count = int(np.prod(found_shape, dtype=np.int64)) if found_shape else 1
    expected_bytes = count * found_dtype.itemsize
    if expected_bytes > MAX_MEMBER_BYTES or len(data) - stream.tell() != expected_bytes:
        raise FormatError(
            f"{label}: member {name!r} holds {len(data) - stream.tell()} data bytes, expected "
            f"{expected_bytes}; the file is truncated or damaged"
        )
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except ZIP_READ_ERRORS as error:
        raise FormatError(f"{label}: member {name!r} cannot be read ({error}); re-export it") from None
    return np.asarray(array, order="C")
