"""The landmark lift's calibration for FaceMesh landmarks (``offset = gain * (lift - bias)``).

Training lifts exact landmarks; at run time the landmarks come from FaceMesh, which misses the
true vertices by a per-landmark error mostly shared by every face.  ``tools/calibrate_facemesh_lift.py``
measures that shared error (``bias``, model frame, meters) on Blender renders of synthetic
identities run through the real front end, and the ``gain`` with the lowest held-out neutral
error -- both per number of frames lifted, since the lift of few frames is noisier (it wants a
smaller gain) and more shrunk by its ridge (a smaller bias).  Between the measured frame counts
both are interpolated linearly in 1 / frames (the lift's noise variance goes as 1 / frames);
outside they are held.

``modelnet_mean_m`` is the part of ModelNet's own Delta_0^S that is the same for every face, at
the landmark vertices.  Trained beside the lift of exact landmarks, D_S learns to cancel that
lift's systematic error; the calibration already removes the whole systematic error of the
FaceMesh lift (``bias``), so D_S's mean would be removed twice.  The calibrated offset is
therefore ``gain * (lift - bias) - modelnet_mean``.

Stored as ``ml_backend/assets/facemesh_lift.npz`` (zip of .npy, never pickled): ``format`` /
``version`` / ``template_id`` / ``note`` strings, ``frames (M,)`` int64 ascending,
``bias_m (M, 468, 3)`` float32, ``gains (M,)`` float64, ``modelnet_mean_m (468, 3)`` float32.
Version 1 files (one bias and gain, ``gain ()``, no ModelNet mean) read as one row for every
frame count and a zero mean.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats.npzio import ZIP_READ_ERRORS, atomic_write, read_npy_member, write_npy_member

CALIBRATION_FORMAT = "facepersona.facemesh_lift"
CALIBRATION_VERSION = 2
"""2: bias and gain per number of frames (``frames``, ``gains``); 1: one ``gain``."""
DEFAULT_PATH = Path(__file__).resolve().parents[1] / "assets" / "facemesh_lift.npz"
LANDMARKS = 468
RECALIBRATE_HINT = "re-run `python tools/calibrate_facemesh_lift.py`"


@dataclass(frozen=True)
class LiftCalibration:
    """Per measured frame count ``frames (M,)``: FaceMesh's mean lift error ``bias_m (M, 468, 3)``
    and the ``gains (M,)`` in [0, 1], for ``template_id``; ``modelnet_mean_m`` of the nets it was
    measured with."""

    frames: np.ndarray
    bias_m: np.ndarray
    gains: np.ndarray
    template_id: str
    note: str = ""
    modelnet_mean_m: np.ndarray | None = None
    """(468, 3) D_S's identity-independent output at the landmark vertices (None: zero)."""

    @classmethod
    def constant(cls, bias_m: np.ndarray, gain: float, template_id: str, note: str = "") -> LiftCalibration:
        """One bias (468, 3) and gain for every frame count."""
        bias = np.asarray(bias_m, np.float64)[None]
        return cls(np.array([1]), bias, np.array([float(gain)]), template_id, note)

    def at(self, frames: int) -> tuple[np.ndarray, float]:
        """Bias (468, 3) and gain for a lift of ``frames`` frames."""
        counts = np.asarray(self.frames, np.float64)
        inverse = 1.0 / np.clip(float(frames), counts[0], counts[-1])
        # Linear in 1 / frames: interpolating each row's indicator gives that row's weight
        # (np.interp wants increasing x, and 1 / frames decreases with frames, so reverse).
        xs = 1.0 / counts[::-1]
        weights = np.array([np.interp(inverse, xs, indicator) for indicator in np.eye(len(counts))])[::-1]
        bias = np.tensordot(weights, np.asarray(self.bias_m, np.float64), axes=1)
        return bias, float(weights @ np.asarray(self.gains, np.float64))

    def apply(self, offsets_m: np.ndarray, frames: int) -> np.ndarray:
        """(468, 3) raw lift of ``frames`` frames' FaceMesh landmarks -> calibrated offsets."""
        bias, gain = self.at(frames)
        out = gain * (np.asarray(offsets_m, np.float64) - bias)
        return out if self.modelnet_mean_m is None else out - np.asarray(self.modelnet_mean_m, np.float64)

    def describe(self, frames: int) -> str:
        return f"FaceMesh calibration gain {self.at(frames)[1]:.2f} at {frames} frames"


def _string(archive: zipfile.ZipFile, name: str, label: str) -> str:
    value = read_npy_member(archive, f"{name}.npy", None, (), label)
    if value.dtype.kind != "U":
        raise FormatError(f"{label}: {name} must be a string; {RECALIBRATE_HINT}")
    return str(value)


def save(calibration: LiftCalibration, path: Path = DEFAULT_PATH) -> Path:
    """Write the calibration atomically."""

    def write(handle) -> None:
        with zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED) as archive:
            write_npy_member(archive, "format.npy", np.array(CALIBRATION_FORMAT))
            write_npy_member(archive, "version.npy", np.array(CALIBRATION_VERSION))
            write_npy_member(archive, "template_id.npy", np.array(calibration.template_id))
            write_npy_member(archive, "note.npy", np.array(calibration.note))
            write_npy_member(archive, "frames.npy", np.asarray(calibration.frames, np.int64))
            write_npy_member(archive, "bias_m.npy", np.asarray(calibration.bias_m, np.float32))
            write_npy_member(archive, "gains.npy", np.asarray(calibration.gains, np.float64))
            mean = calibration.modelnet_mean_m
            write_npy_member(
                archive,
                "modelnet_mean_m.npy",
                np.zeros((LANDMARKS, 3), np.float32) if mean is None else np.asarray(mean, np.float32),
            )

    return atomic_write(path, write)


def load(path: Path = DEFAULT_PATH) -> LiftCalibration:
    """Read and validate a calibration file; raises :class:`FormatError` naming the fix."""
    label = str(path)
    try:
        with zipfile.ZipFile(path) as archive:
            if _string(archive, "format", label) != CALIBRATION_FORMAT:
                raise FormatError(f"{label} is not a {CALIBRATION_FORMAT} file; {RECALIBRATE_HINT}")
            version = read_npy_member(archive, "version.npy", None, (), label)
            if version.dtype.kind not in "iu" or int(version) not in (1, CALIBRATION_VERSION):
                raise FormatError(
                    f"{label}: version {version} (this FacePersona reads 1 to {CALIBRATION_VERSION}); {RECALIBRATE_HINT}"
                )
            mean = None
            if int(version) == 1:
                frames = np.array([1], np.int64)
                bias = read_npy_member(archive, "bias_m.npy", np.float32, (LANDMARKS, 3), label)[None]
                gains = read_npy_member(archive, "gain.npy", np.float64, (), label)[None]
            else:
                frames = read_npy_member(archive, "frames.npy", np.int64, (None,), label)
                rows = len(frames)
                bias = read_npy_member(archive, "bias_m.npy", np.float32, (rows, LANDMARKS, 3), label)
                gains = read_npy_member(archive, "gains.npy", np.float64, (rows,), label)
                mean = read_npy_member(archive, "modelnet_mean_m.npy", np.float32, (LANDMARKS, 3), label)
            template_id = _string(archive, "template_id", label)
            note = _string(archive, "note", label)
    except FileNotFoundError:
        raise FormatError(
            f"{label} is missing: the FaceMesh lift is not calibrated; {RECALIBRATE_HINT}"
        ) from None
    except ZIP_READ_ERRORS as error:
        raise FormatError(f"{label} cannot be read ({error}); {RECALIBRATE_HINT}") from None
    if len(frames) < 1 or (np.diff(frames) <= 0).any() or frames[0] < 1:
        raise FormatError(
            f"{label}: frames must be positive and increasing (got {frames}); {RECALIBRATE_HINT}"
        )
    if mean is not None and not np.isfinite(mean).all():
        raise FormatError(f"{label}: modelnet_mean_m must be finite; {RECALIBRATE_HINT}")
    if not (np.isfinite(bias).all() and ((gains >= 0.0) & (gains <= 1.0)).all()):
        raise FormatError(
            f"{label}: bias must be finite and gain in [0, 1] (got {gains}); {RECALIBRATE_HINT}"
        )
    modelnet_mean = None if mean is None else mean.astype(np.float64)
    return LiftCalibration(frames, bias.astype(np.float64), gains, template_id, note, modelnet_mean)
