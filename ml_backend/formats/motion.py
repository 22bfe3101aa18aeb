"""Motion: per-frame blendshape weights, head pose and lighting, and its ``.npz`` file format.

Rotation convention (also in ``docs/formats.md``): ``rotation[t] = (rx, ry, rz)``
radians, an Euler triple in Blender's ``rotation_mode = 'XYZ'``, expressed in
the template/Blender frame (X = subject's left, -Y = where the face looks,
Z = up).  As in Blender, 'XYZ' rotates about the *fixed* X axis first, then
fixed Y, then fixed Z, so the matrix is ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``
acting on column vectors (equivalently intrinsic z-y'-x'').  For the head:
``rx`` is pitch (positive tips the face down), ``ry`` is roll (positive tilts
the top of the head toward the subject's left, +X), ``rz`` is yaw (positive
turns the face toward the subject's left).  The extension keys these values
straight into ``Object.rotation_euler``.
"""

from __future__ import annotations

import math
import os
import zipfile
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import FacePersonaError, FormatError, InputError
from .npzio import ZIP_READ_ERRORS, atomic_write, read_npy_member, write_npy_member

MOTION_FORMAT = "facepersona.motion"
MOTION_VERSION = 1
SH_COEFFS = 27
"""9 second-order spherical-harmonics coefficients per colour channel (paper Sec. 3.3)."""

WEIGHT_MIN = -1.0
WEIGHT_MAX = 2.0
"""Weights are not clipped (a tracker may overshoot [0, 1]) but must be finite and within
[WEIGHT_MIN, WEIGHT_MAX]; anything beyond is treated as corrupt data.  ``Motion.clipped()``
clips to [0, 1]."""

MAX_NAME_CHARS = 256
"""Longest channel name accepted in a motion file."""


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _float_array(value: np.ndarray, shape: tuple[int | None, ...], name: str, meaning: str) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype.hasobject or not np.issubdtype(array.dtype, np.number):
        raise InputError(f"{name} must be a numeric array, got dtype {array.dtype}")
    if array.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, array.shape, strict=True)
    ):
        raise InputError(f"{name} has shape {array.shape}, expected {meaning}")
    out = np.array(array, dtype=np.float32, copy=True, order="C")
    if not np.all(np.isfinite(out)):
        raise InputError(f"{name} holds NaN or infinite values; fix or re-track the motion")
    return _readonly(out)


def euler_xyz_to_matrix(rotation: np.ndarray) -> np.ndarray:
    """``(..., 3)`` XYZ Euler radians -> ``(..., 3, 3)`` matrices ``Rz @ Ry @ Rx`` (Blender 'XYZ')."""
    angles = np.asarray(rotation, dtype=np.float64)
    cx, cy, cz = np.cos(angles[..., 0]), np.cos(angles[..., 1]), np.cos(angles[..., 2])
    sx, sy, sz = np.sin(angles[..., 0]), np.sin(angles[..., 1]), np.sin(angles[..., 2])
    out = np.empty((*angles.shape[:-1], 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cy * cz, sx * sy * cz - cx * sz, cx * sy * cz + sx * sz
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = cy * sz, sx * sy * sz + cx * cz, cx * sy * sz - sx * cz
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = -sy, sx * cy, cx * cy
    return out


def matrix_to_euler_xyz(matrix: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_xyz_to_matrix`: ``(..., 3, 3)`` -> ``(..., 3)`` radians, ry in [-pi/2, pi/2]."""
    m = np.asarray(matrix, dtype=np.float64)
    ry = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    rx = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    rz = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    gimbal = np.abs(m[..., 2, 0]) > 1.0 - 1e-9
    rx = np.where(gimbal, np.arctan2(-m[..., 1, 2], m[..., 1, 1]), rx)
    rz = np.where(gimbal, 0.0, rz)
    return np.stack([rx, ry, rz], axis=-1)


@dataclass(frozen=True, eq=False)
class Motion:
    """T frames of facial motion for K named channels (arrays stored read-only, float32).

    Attributes:
        names: K unique channel names (blendshape names, e.g. ARKit ``eyeBlinkLeft``).
        weights: ``(T, K)`` blendshape weights, nominally [0, 1]; see :data:`WEIGHT_MIN`.
        rotation: ``(T, 3)`` head rotation, radians, Blender 'XYZ' Euler (module docstring).
        translation: ``(T, 3)`` head translation, meters, template/Blender frame.
        sh: ``(T, 27)`` SH lighting, channel-major (``sh.reshape(T, 3, 9)`` = R, G, B bands).
        fps: frames per second of ``frames`` (> 0).
        frames: ``(T,)`` int64 source frame indices, strictly increasing (default ``arange(T)``).
        eye_rotation: optional ``(T, 2, 3)`` eye rotations, radians, same Euler convention;
            ``[:, 0]`` is the subject's left eye, ``[:, 1]`` the right.
    """

    names: tuple[str, ...]
    weights: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    sh: np.ndarray
    fps: float
    frames: np.ndarray | None = None
    eye_rotation: np.ndarray | None = None

    def __post_init__(self) -> None:
        put = object.__setattr__
        if isinstance(self.names, str) or not isinstance(self.names, Sequence):
            raise InputError("names must be a sequence of channel-name strings")
        names = tuple(self.names)
        if not all(isinstance(n, str) and n.strip() and len(n) <= MAX_NAME_CHARS for n in names):
            raise InputError(
                f"channel names must be non-empty strings of at most {MAX_NAME_CHARS} characters"
            )
        duplicates = sorted(n for n, c in Counter(names).items() if c > 1)
        if duplicates:
            raise InputError(f"channel names must be unique; duplicated: {', '.join(duplicates)}")
        weights = _float_array(self.weights, (None, len(names)), "weights", f"(T, K={len(names)})")
        frame_count = weights.shape[0]
        if frame_count < 1:
            raise InputError("a motion needs at least one frame")
        if weights.size and (float(weights.min()) < WEIGHT_MIN or float(weights.max()) > WEIGHT_MAX):
            raise InputError(
                f"weights span [{float(weights.min()):.3g}, {float(weights.max()):.3g}], outside the accepted "
                f"[{WEIGHT_MIN}, {WEIGHT_MAX}]; blendshape weights are nominally in [0, 1]"
            )
        rotation = _float_array(self.rotation, (frame_count, 3), "rotation", f"(T={frame_count}, 3) radians")
        translation = _float_array(
            self.translation, (frame_count, 3), "translation", f"(T={frame_count}, 3) meters"
        )
        sh = _float_array(self.sh, (frame_count, SH_COEFFS), "sh", f"(T={frame_count}, {SH_COEFFS})")
        if isinstance(self.fps, bool) or not isinstance(self.fps, int | float | np.floating | np.integer):
            raise InputError(f"fps must be a number, got {type(self.fps).__name__}")
        fps = float(self.fps)
        if not (math.isfinite(fps) and fps > 0):
            raise InputError(f"fps must be a finite number > 0, got {self.fps!r}")
        if self.frames is None:
            frames = np.arange(frame_count, dtype=np.int64)
        else:
            raw = np.asarray(self.frames)
            if raw.shape != (frame_count,) or not (np.issubdtype(raw.dtype, np.integer) or raw.size == 0):
                raise InputError(f"frames must be ({frame_count},) integers, got {raw.shape} {raw.dtype}")
            frames = raw.astype(np.int64)
            if np.any(np.diff(frames) <= 0):
                raise InputError("frames must be strictly increasing source frame indices")
        eyes = self.eye_rotation
        if eyes is not None:
            eyes = _float_array(eyes, (frame_count, 2, 3), "eye_rotation", f"(T={frame_count}, 2, 3) radians")
        put(self, "names", names)
        put(self, "weights", weights)
        put(self, "rotation", rotation)
        put(self, "translation", translation)
        put(self, "sh", sh)
        put(self, "fps", fps)
        put(self, "frames", _readonly(np.ascontiguousarray(frames)))
        put(self, "eye_rotation", eyes)

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.weights.shape[0])

    @property
    def times(self) -> np.ndarray:
        """``(T,)`` float64 seconds of each frame: ``frames / fps``."""
        return self.frames / self.fps

    def _replace(self, **changes: object) -> Motion:
        fields = {
            "names": self.names,
            "weights": self.weights,
            "rotation": self.rotation,
            "translation": self.translation,
            "sh": self.sh,
            "fps": self.fps,
            "frames": self.frames,
            "eye_rotation": self.eye_rotation,
        }
        fields.update(changes)
        return Motion(**fields)  # type: ignore[arg-type]

    def select(self, names: Sequence[str]) -> Motion:
        """A motion with only the channels ``names``, in that order; unknown names raise InputError."""
        if isinstance(names, str):
            names = [names]
        index = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise InputError(
                f"motion has no channel(s) {', '.join(missing)}; available: {', '.join(self.names)}"
            )
        columns = [index[n] for n in names]
        return self._replace(names=tuple(names), weights=self.weights[:, columns])

    def clipped(self) -> Motion:
        """A copy with weights clipped to [0, 1]."""
        return self._replace(weights=np.clip(self.weights, 0.0, 1.0))

    def resample(self, fps: float) -> Motion:
        """Resample to ``fps`` over the same time span by linear interpolation of every channel.

        Euler angles are unwrapped and interpolated per component, exactly as Blender's
        F-curves interpolate ``rotation_euler``.  New frame indices count at the new rate:
        ``frames[0]`` maps to ``round(frames[0] * fps / self.fps)``.
        """
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not (math.isfinite(fps) and fps > 0):
            raise InputError(f"resample fps must be a finite number > 0, got {fps!r}")
        times = self.times
        first = round(float(times[0]) * fps)
        last = math.floor(float(times[-1]) * fps + 1e-9)
        new_frames = np.arange(first, max(last, first) + 1, dtype=np.int64)
        new_times = np.clip(new_frames / fps, times[0], times[-1])

        def interp(values: np.ndarray) -> np.ndarray:
            flat = values.reshape(len(times), -1)
            cols = [np.interp(new_times, times, flat[:, c]) for c in range(flat.shape[1])]
            out = np.stack(cols, axis=1) if cols else np.zeros((len(new_times), 0))
            return out.reshape((len(new_times), *values.shape[1:]))

        eyes = None
        if self.eye_rotation is not None:
            eyes = interp(np.unwrap(self.eye_rotation.astype(np.float64), axis=0))
        return Motion(
            names=self.names,
            weights=interp(self.weights),
            rotation=interp(np.unwrap(self.rotation.astype(np.float64), axis=0)),
            translation=interp(self.translation),
            sh=interp(self.sh),
            fps=float(fps),
            frames=new_frames,
            eye_rotation=eyes,
        )


# --------------------------------------------------------------------------- file format

_ARRAY_KEYS = ("weights", "rotation", "translation", "sh", "frames", "eye_rotation")


def save(motion: Motion, path: str | os.PathLike[str]) -> Path:
    """Write ``motion`` as a versioned ``.npz`` (no pickles), atomically; returns the path."""
    if not isinstance(motion, Motion):
        raise InputError(f"save() takes a Motion, got {type(motion).__name__}")
    arrays: dict[str, np.ndarray] = {
        "format": np.array(MOTION_FORMAT),
        "version": np.array(MOTION_VERSION, dtype=np.int64),
        "names": np.array(list(motion.names), dtype=np.str_),
        "fps": np.array(motion.fps, dtype=np.float64),
    }
    for key in _ARRAY_KEYS:
        value = getattr(motion, key)
        if value is not None:
            arrays[key] = value

    def write(handle: BinaryIO) -> None:
        with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
            for key, array in arrays.items():
                write_npy_member(archive, f"{key}.npy", array)

    return atomic_write(path, write)


def _scalar(archive: zipfile.ZipFile, key: str, kind: str, label: str) -> np.ndarray:
    array = read_npy_member(archive, f"{key}.npy", None, (), label)
    if array.dtype.kind not in kind:
        raise FormatError(f"{label}: {key!r} has dtype {array.dtype}; the file is damaged")
    return array


def load(path: str | os.PathLike[str]) -> Motion:
    """Read and validate a motion file; raises :class:`FormatError` (``InputError`` if absent)."""
    target = Path(path)
    label = str(target)
    if not target.is_file():
        raise InputError(f"motion file {label} does not exist; check the path")
    try:
        with zipfile.ZipFile(target) as archive:
            if "format.npy" not in archive.namelist():
                raise FormatError(f"{label}: no 'format' key; this is not a FacePersona motion file")
            fmt = str(_scalar(archive, "format", "U", label))
            if fmt != MOTION_FORMAT:
                raise FormatError(
                    f"{label}: format is {fmt!r}, expected {MOTION_FORMAT!r}; not a motion file"
                )
            version = int(_scalar(archive, "version", "iu", label))
            if version != MOTION_VERSION:
                raise FormatError(
                    f"{label}: motion format version {version} is not supported (this FacePersona reads "
                    f"version {MOTION_VERSION}); update FacePersona or re-export the motion"
                )
            names = read_npy_member(archive, "names.npy", None, (None,), label)
            if names.dtype.kind != "U":
                raise FormatError(f"{label}: 'names' is not a string array; the file is damaged")
            fps = float(_scalar(archive, "fps", "f", label))
            count = len(names)
            weights = read_npy_member(archive, "weights.npy", np.float32, (None, count), label)
            frame_count = weights.shape[0]
            shapes = {
                "rotation": (frame_count, 3),
                "translation": (frame_count, 3),
                "sh": (frame_count, SH_COEFFS),
                "frames": (frame_count,),
                "eye_rotation": (frame_count, 2, 3),
            }
            dtypes = {"frames": np.int64}
            optional = {"eye_rotation"}
            present = set(archive.namelist())
            loaded: dict[str, np.ndarray | None] = {}
            for key, shape in shapes.items():
                if key in optional and f"{key}.npy" not in present:
                    loaded[key] = None
                    continue
                loaded[key] = read_npy_member(
                    archive, f"{key}.npy", dtypes.get(key, np.float32), shape, label
                )
        return Motion(names=tuple(str(n) for n in names), weights=weights, fps=fps, **loaded)  # type: ignore[arg-type]
    except FormatError:
        raise
    except FacePersonaError as error:
        raise FormatError(f"{label}: invalid motion: {error}") from None
    except ZIP_READ_ERRORS as error:
        raise FormatError(
            f"{label}: not a readable motion file ({type(error).__name__}: {error}); "
            "it is truncated or damaged, re-export it"
        ) from None
