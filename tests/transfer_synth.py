"""A synthetic persona with a visibly non-trivial dynamic albedo, for the transfer tests and docs.

Geometry, blendshapes, UVs and masks are the shipped template's; the static albedo is the
template's display albedo; the smile maps (``mouthSmileLeft`` / ``mouthSmileRight``) hold
concentric "smile line" wrinkles around each mouth corner plus a warm flush, and ``jawOpen``
a faint darkening.  Synthetic: no person was captured.
"""

from __future__ import annotations

import numpy as np

from ml_backend import template as template_module
from ml_backend.formats.persona import Persona

ALBEDO_SIZE = 256
WRINKLE_DEPTH = 0.35
"""Darkening in the wrinkle grooves (albedo units)."""
WRINKLE_PERIOD_UV = 0.025
FLUSH = np.array([0.08, -0.02, -0.03], np.float32)
WARP = 0.05
"""Amplitude of the test UV layout's warp (UV units)."""
SMILE_CORNERS = {"mouthSmileLeft": 291, "mouthSmileRight": 61}
"""Blendshape -> MediaPipe landmark of the mouth corner its wrinkles ring."""


def texel_uv(size: int) -> np.ndarray:
    cols = (np.arange(size) + 0.5) / size
    rows = 1.0 - (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(cols, rows)
    return np.stack([u, v], axis=-1)


def static_albedo(face: template_module.Template, size: int = ALBEDO_SIZE) -> np.ndarray:
    """(size, size, 3) float32 in [0, 1]: the display albedo box-filtered down."""
    hires = np.asarray(face.albedo_hires, np.float32)
    factor = hires.shape[0] // size
    return hires.reshape(size, factor, size, factor, 3).mean(axis=(1, 3))


def synthetic_persona(size: int = ALBEDO_SIZE) -> Persona:
    """A Persona on the template with wrinkle-pattern smile maps (module doc)."""
    face = template_module.load()
    names = list(face.names)
    uv = texel_uv(size)
    dynamic = np.zeros((len(names), size, size, 3), np.float32)
    for name, landmark in SMILE_CORNERS.items():
        corner = np.asarray(face.uv[face.landmarks468[landmark]], np.float64)
        radius = np.linalg.norm(uv - corner, axis=-1)
        rings = 0.5 + 0.5 * np.cos(2 * np.pi * radius / WRINKLE_PERIOD_UV)
        dynamic[names.index(name)] = (-WRINKLE_DEPTH * rings**4)[..., None] + FLUSH
    dynamic[names.index("jawOpen")] = -0.05
    return Persona(
        template_id=face.template_id,
        blendshape_names=tuple(names),
        neutral=face.neutral,
        blendshapes=face.blendshapes,
        faces=face.faces,
        uv=face.uv,
        albedo=static_albedo(face, size),
        albedo_dynamic=dynamic,
        masks=face.masks,
        vertex_part=face.vertex_part,
        face_part=face.face_part,
        metadata={"source": "synthetic: template albedo + wrinkle pattern in the smile masks"},
    )


def warped_uv(uv: np.ndarray) -> np.ndarray:
    """A different UV layout: the persona's rotated by 90 degrees and bent by a smooth fold-free warp
    (Jacobian determinant >= 1 - (2 pi WARP)^2 > 0)."""
    u, v = 1.0 - uv[:, 1], uv[:, 0]
    u, v = u + WARP * np.sin(2 * np.pi * v), v + WARP * np.sin(2 * np.pi * u)
    warped = np.stack([u, v], axis=1)
    low, high = warped.min(axis=0), warped.max(axis=0)
    return 0.02 + 0.96 * (warped - low) / (high - low).max()
