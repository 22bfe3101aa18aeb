"""Write a template shape as a Wavefront OBJ with UVs (positions in meters, Blender frame)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError

OBJ_FLOAT_FORMAT = "%.6f"


def write_obj(
    path: Path, positions: np.ndarray, uv: np.ndarray, faces: np.ndarray, comment: str = ""
) -> None:
    """``positions (V, 3)``, ``uv (V, 2)``, ``faces (F, 3)`` -> OBJ (``f v/vt`` 1-based), atomically.

    OBJ readers treat files as Y-up; Blender's importer converts back with its default axes
    (forward -Z, up Y), which lands the face as in the template frame.
    """
    positions = np.asarray(positions)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(uv) != len(positions):
        raise InputError(
            f"OBJ export needs positions (V, 3) and uv (V, 2); got {positions.shape}, {np.shape(uv)}."
        )
    y_up = np.stack([positions[:, 0], positions[:, 2], -positions[:, 1]], axis=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".obj", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as out:
            if comment:
                out.write(f"# {comment}\n")
            np.savetxt(out, y_up, fmt="v " + " ".join([OBJ_FLOAT_FORMAT] * 3))
            np.savetxt(out, np.asarray(uv), fmt="vt " + " ".join([OBJ_FLOAT_FORMAT] * 2))
            one_based = np.asarray(faces, dtype=np.int64) + 1
            pairs = np.repeat(one_based, 2, axis=1)
            np.savetxt(out, pairs, fmt="f %d/%d %d/%d %d/%d")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
