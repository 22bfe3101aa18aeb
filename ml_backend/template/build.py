"""Build every array of the template asset from MediaPipe's canonical mesh (build time only).

Run through ``tools/build_template.py`` (``make template``).
"""

from __future__ import annotations

import numpy as np

from ..errors import FormatError
from ..model.uvmap import build_uv_operator, rasterize_barycentric
from ..progress import ProgressCallback, null_progress
from .albedo import mean_albedo
from .asset import ALBEDO_HIRES_SIZE, NUM_MEDIAPIPE_LANDMARKS, UV_SIZE
from .geometry import build_geometry
from .labels import SKIN
from .landmarks68 import ibug68
from .masks import MASK_THRESHOLD_M, attention_mask_uv
from .mediapipe_geometry import CanonicalMesh
from .parsing_uv import PART_DISK_MARGIN, PART_DISKS, parsing_map
from .rig.build import build_blendshapes
from .skin import SUBDIVISION_LEVELS
from .uv_raster import disk_mask

TEMPLATE_ID = f"facepersona-mediapipe468-butterfly{SUBDIVISION_LEVELS}-v1"
U8_MAX = 255.0
NO_EYE = -1


def check_part_disks_free(uv: np.ndarray, skin_faces: np.ndarray, size: int) -> None:
    """Raise :class:`FormatError` if a part's UV disk (eyeballs, cavity, tongue) overlaps skin texels."""
    _, _, face_map = rasterize_barycentric(uv, skin_faces, size, size)
    skin = face_map >= 0
    for center, radius in PART_DISKS:
        overlap = int((skin & disk_mask(center, radius * PART_DISK_MARGIN, size, size)).sum())
        if overlap:
            raise FormatError(
                f"template UV: the part disk at {center} overlaps {overlap} skin texels; move it."
            )


def build_template_arrays(
    canonical: CanonicalMesh,
    connections: dict[str, list[list[int]]],
    progress: ProgressCallback | None = None,
) -> dict[str, np.ndarray]:
    """All arrays of :data:`ml_backend.template.asset.SCHEMA`, ready for ``write_asset``."""
    report = progress or null_progress
    report(0.0, "geometry")
    geometry = build_geometry(canonical, connections)
    report(0.2, "blendshapes")
    names, deltas = build_blendshapes(geometry)
    report(0.6, "attention masks")
    operator = build_uv_operator(geometry.uv, geometry.faces, UV_SIZE)
    masks = np.stack([attention_mask_uv(d, operator) for d in deltas])
    check_part_disks_free(geometry.uv, geometry.faces[geometry.face_part == SKIN], ALBEDO_HIRES_SIZE)
    report(0.8, "albedo and parsing map")
    landmark_uv = geometry.uv[:NUM_MEDIAPIPE_LANDMARKS]
    eye_side = np.full(len(geometry.positions), NO_EYE, dtype=np.int32)
    eye_side[geometry.eye_vertices["L"]] = 0
    eye_side[geometry.eye_vertices["R"]] = 1
    hires = mean_albedo(landmark_uv, ALBEDO_HIRES_SIZE)
    report(1.0, "done")
    return {
        "neutral": geometry.positions.astype(np.float32),
        "blendshape_offsets": deltas.astype(np.float32),
        "names": np.array(names),
        "faces": geometry.faces.astype(np.int32),
        "uv": geometry.uv.astype(np.float32),
        "masks": masks,
        "albedo": mean_albedo(landmark_uv, UV_SIZE),
        "albedo_hires": np.round(hires * U8_MAX).astype(np.uint8),
        "parsing_uv": parsing_map(landmark_uv, UV_SIZE),
        "landmarks68": ibug68(geometry.skin.outline, geometry.positions, geometry.mirror).astype(np.int32),
        "landmarks468": np.arange(NUM_MEDIAPIPE_LANDMARKS, dtype=np.int32),
        "vertex_part": geometry.vertex_part,
        "face_part": geometry.face_part,
        "mirror": geometry.mirror.astype(np.int32),
        "eye_centers": geometry.eye_centers.astype(np.float32),
        "eye_vertex_side": eye_side,
    }


__all__ = ["MASK_THRESHOLD_M", "TEMPLATE_ID", "build_template_arrays"]
