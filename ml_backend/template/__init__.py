"""The template face: the paper's 3DMM prior S_0, S_1..S_56, R_0, A_i, T (section 3.2).

``load()`` returns the shipped template (``ml_backend/assets/template_v1.npz``, built by
``tools/build_template.py`` from MediaPipe's canonical face mesh) as an immutable, cached
:class:`Template`.  Frame: meters, X = subject's left, face toward -Y, Z up.  Vertex ranges:
skin first (MediaPipe's 468 landmarks are vertices 0..467), then eyeballs, then the mouth
interior; ``vertex_part`` / ``face_part`` label them (:data:`SKIN`, :data:`EYEBALL`,
:data:`MOUTH_INTERIOR`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from .asset import ASSET_VERSION, read_asset
from .labels import EYEBALL, MOUTH_INTERIOR, SKIN

ASSET_NAME = "template_v1.npz"
NOT_AN_EYE = -1


@dataclass(frozen=True)
class Template:
    """The template face model; every array is read-only.

    Geometry (meters): ``neutral (V, 3)`` float32 S_0; ``blendshapes (K, V, 3)`` absolute
    positions S_1..S_K; ``deltas (K, V, 3)`` = blendshapes - neutral; ``faces (F, 3)`` int32;
    ``uv (V, 2)`` float32 (Blender convention); ``names (K,)`` (the 52 ARKit names in
    ``ml_backend.model.arkit.ARKIT_52`` order, then 4 extras, see docs/template.md).
    UV maps (128 x 128): ``masks (K, H, W)`` attention masks A_i in [0, 1]; ``albedo (H, W, 3)``
    mean albedo R_0 in [0, 1]; ``parsing_uv (H, W)`` uint8 ``ml_backend.model.regions.Region`` ids (T);
    ``albedo_hires (512, 512, 3)`` float32 display albedo.
    Correspondences: ``landmarks468 (468,)`` = vertex of each MediaPipe landmark (the identity),
    ``landmarks68 (68,)`` vertices of the iBUG-68 points.
    Parts: ``vertex_part (V,)`` / ``face_part (F,)`` uint8; ``mirror (V,)`` index of each
    vertex's mirror image (X -> -X); ``eye_centers (2, 3)`` eye rotation centers (left, right);
    ``eye_vertex_side (V,)`` 0 / 1 for left / right eyeball vertices, -1 elsewhere.
    ``mask_threshold_m``: displacement below which a vertex is outside a mask.
    """

    template_id: str
    version: int
    neutral: np.ndarray
    blendshapes: np.ndarray
    deltas: np.ndarray
    names: tuple[str, ...]
    faces: np.ndarray
    uv: np.ndarray
    masks: np.ndarray
    albedo: np.ndarray
    albedo_hires: np.ndarray
    parsing_uv: np.ndarray
    landmarks68: np.ndarray
    landmarks468: np.ndarray
    vertex_part: np.ndarray
    face_part: np.ndarray
    mirror: np.ndarray
    eye_centers: np.ndarray
    eye_vertex_side: np.ndarray
    mask_threshold_m: float

    @property
    def num_vertices(self) -> int:
        """V."""
        return int(self.neutral.shape[0])

    @property
    def num_blendshapes(self) -> int:
        """K (56)."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of blendshape ``name`` in ``names``; raises KeyError listing valid names."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no blendshape '{name}'; known: {', '.join(self.names)}") from None


def _frozen(array: np.ndarray, dtype: type | np.dtype) -> np.ndarray:
    out = np.ascontiguousarray(array, dtype=dtype)
    out.setflags(write=False)
    return out


def template_from_arrays(arrays: dict[str, np.ndarray]) -> Template:
    """Build a :class:`Template` from validated asset arrays (see :mod:`.asset`)."""
    neutral = _frozen(arrays["neutral"], np.float32)
    deltas = _frozen(arrays["blendshape_offsets"], np.float32)
    return Template(
        template_id=str(arrays["template_id"]),
        version=int(arrays["version"]),
        neutral=neutral,
        blendshapes=_frozen(neutral[None] + deltas, np.float32),
        deltas=deltas,
        names=tuple(str(n) for n in arrays["names"]),
        faces=_frozen(arrays["faces"], np.int32),
        uv=_frozen(arrays["uv"], np.float32),
        masks=_frozen(arrays["masks"], np.float32),
        albedo=_frozen(arrays["albedo"], np.float32),
        albedo_hires=_frozen(arrays["albedo_hires"].astype(np.float32) / 255.0, np.float32),
        parsing_uv=_frozen(arrays["parsing_uv"], np.uint8),
        landmarks68=_frozen(arrays["landmarks68"], np.int64),
        landmarks468=_frozen(arrays["landmarks468"], np.int64),
        vertex_part=_frozen(arrays["vertex_part"], np.uint8),
        face_part=_frozen(arrays["face_part"], np.uint8),
        mirror=_frozen(arrays["mirror"], np.int64),
        eye_centers=_frozen(arrays["eye_centers"], np.float32),
        eye_vertex_side=_frozen(arrays["eye_vertex_side"], np.int64),
        mask_threshold_m=float(arrays["mask_threshold_m"]),
    )


def asset_path() -> Path:
    """Where the shipped template asset lives."""
    return Path(str(resources.files("ml_backend").joinpath("assets", ASSET_NAME)))


@cache
def _load_default() -> Template:
    return template_from_arrays(read_asset(asset_path()))


def load(path: Path | str | None = None) -> Template:
    """The template face model (cached for the shipped asset; validated on load).

    ``path``: another asset file (not cached).  Raises ``FormatError`` naming the problem
    and the fix when the file is missing, corrupt or of another version.
    """
    if path is None:
        return _load_default()
    return template_from_arrays(read_asset(Path(path)))


__all__ = ["ASSET_VERSION", "EYEBALL", "MOUTH_INTERIOR", "SKIN", "Template", "load", "template_from_arrays"]
