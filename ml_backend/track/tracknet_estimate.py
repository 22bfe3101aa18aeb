"""Step 1 of ``track``: TrackNet on the analysis crops -> the starting weights, pose and light.

TrackNet's weights read little on faces its renderer did not make (``bench expressions``), so
the pipeline mostly takes its pose and SH lighting; without ONNX nets every frame starts from
the neutral frontal face under ambient light.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from ..errors import InputError
from ..formats.nets_info import has_nets
from ..progress import ProgressCallback, check_cancel
from ..runtime.nets import FaceNets, prepare_images
from .options import TrackOptions

NEUTRAL_SH = np.concatenate([[0.8] + [0.0] * 8] * 3).astype(np.float32)
"""Ambient-only light (the renderer's AMBIENT_INIT) used when there is no TrackNet."""
TRACKNET_BATCH = 32
"""Crops per TrackNet run."""
INITIAL_TRANSLATION_M = (0.0, 0.0, 1.2)
"""Crop-camera translation of a face framed by the front end (``camera.DEFAULT_DISTANCE_M``)."""


def tracknet_estimate(
    analysis: Any,
    positions: np.ndarray,
    names: tuple[str, ...],
    options: TrackOptions,
    notes: list[str],
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """TrackNet on the analysis crops at ``positions (T,)``: ``weights (T, K)``, ``euler (T, 3)``
    rad, ``translation (T, 3)`` m and ``sh (T, 27)``; the neutral frontal face without nets."""
    t = len(positions)
    weights = np.zeros((t, len(names)))
    euler = np.zeros((t, 3))
    translation = np.tile(np.asarray(INITIAL_TRANSLATION_M), (t, 1))
    sh = np.tile(NEUTRAL_SH, (t, 1)).astype(np.float64)
    if options.tracknet and has_nets(options.models_dir):
        nets = FaceNets(options.models_dir, options.threads)
        if tuple(nets.info.blendshape_names) != tuple(names):
            raise InputError(
                "TrackNet's channels differ from the persona's blendshapes; use a persona made with the "
                f"same nets ({options.models_dir})"
            )
        notes.append(f"TrackNet: {nets.info.describe()}")
        for start in range(0, t, TRACKNET_BATCH):
            check_cancel(cancel)
            chunk = positions[start : start + TRACKNET_BATCH]
            out = nets.track(prepare_images(np.asarray(analysis.crops[chunk]), nets.info.image_px))
            end = start + len(chunk)
            weights[start:end], euler[start:end] = out.weights, out.euler_rad
            translation[start:end], sh[start:end] = out.translation_m, out.sh
            progress(0.3 * end / t, f"TrackNet {end}/{t}")
    elif options.tracknet:
        notes.append(f"no TrackNet ONNX in {options.models_dir}: tracking by landmark fitting alone")
        if options.refine == "never":
            notes.append("refine='never' without TrackNet gives a static neutral face")
    return weights, euler, translation, sh
