"""The landmark lift's calibration for FaceMesh landmarks (``offset = gain * (lift - bias)``).

Training lifts exact landmarks; at run time the landmarks come from FaceMesh, which misses the
true vertices by a per-landmark error mostly shared by every face.  ``tools/calibrate_facemesh_lift.py``
measures that shared error (``bias``, model frame, meters) on Blender renders of synthetic
identities run through the real front end, and the ``gain`` with the lowest held-out neutral
error.  Stored as ``ml_backend/assets/facemesh_lift_v1.npz`` (zip of .npy, never pickled):
``format`` / ``version`` / ``template_id`` / ``note`` strings, ``bias_m (468, 3)`` float32,
``gain ()`` float64.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import FormatError
from .npzio import ZIP_READ_ERRORS, atomic_write, read_npy_member, write_npy_member

CALIBRATION_FORMAT = "facepersona.facemesh_lift"
CALIBRATION_VERSION = 1
DEFAULT_PATH = Path(__file__).resolve().parent / "assets" / "facemesh_lift_v1.npz"
LANDMARKS = 468
RECALIBRATE_HINT = "re-run `python tools/calibrate_facemesh_lift.py`"


@dataclass(frozen=True)
class LiftCalibration:
    """``bias_m (468, 3)`` FaceMesh's mean lift error, ``gain`` in [0, 1], for ``template_id``."""

    bias_m: np.ndarray
    gain: float
    template_id: str
    note: str = ""

    def apply(self, offsets_m: np.ndarray) -> np.ndarray:
        """(468, 3) raw lift of FaceMesh landmarks -> calibrated offsets."""
        return self.gain * (np.asarray(offsets_m, np.float64) - self.bias_m)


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
            write_npy_member(archive, "bias_m.npy", np.asarray(calibration.bias_m, np.float32))
            write_npy_member(archive, "gain.npy", np.array(float(calibration.gain)))

    return atomic_write(path, write)


def load(path: Path = DEFAULT_PATH) -> LiftCalibration:
    """Read and validate a calibration file; raises :class:`FormatError` naming the fix."""
    label = str(path)
    try:
        with zipfile.ZipFile(path) as archive:
            if _string(archive, "format", label) != CALIBRATION_FORMAT:
                raise FormatError(f"{label} is not a {CALIBRATION_FORMAT} file; {RECALIBRATE_HINT}")
            version = read_npy_member(archive, "version.npy", None, (), label)
            if version.dtype.kind not in "iu" or int(version) != CALIBRATION_VERSION:
                raise FormatError(
                    f"{label}: version {version} (this FacePersona reads {CALIBRATION_VERSION}); {RECALIBRATE_HINT}"
                )
            bias = read_npy_member(archive, "bias_m.npy", np.float32, (LANDMARKS, 3), label)
            gain = float(read_npy_member(archive, "gain.npy", np.float64, (), label))
            template_id = _string(archive, "template_id", label)
            note = _string(archive, "note", label)
    except FileNotFoundError:
        raise FormatError(
            f"{label} is missing: the FaceMesh lift is not calibrated; {RECALIBRATE_HINT}"
        ) from None
    except ZIP_READ_ERRORS as error:
        raise FormatError(f"{label} cannot be read ({error}); {RECALIBRATE_HINT}") from None
    if not (np.isfinite(bias).all() and 0.0 <= gain <= 1.0):
        raise FormatError(f"{label}: bias must be finite and gain in [0, 1] (got {gain}); {RECALIBRATE_HINT}")
    return LiftCalibration(bias_m=bias.astype(np.float64), gain=gain, template_id=template_id, note=note)
