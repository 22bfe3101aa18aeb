"""The Persona: one user's personalized face model (paper eqs. 1 and 2), validated in memory.

Its file format (``save``, ``load``: a zip of ``manifest.json`` and ``.npy`` members, never
pickled; ``docs/formats.md``) lives in :mod:`.persona_file` and is importable from here.

Frames and units follow ``docs/architecture.md``: template/Blender frame,
meters; UVs in Blender's convention (origin bottom-left); albedo float32 RGB in
[0, 1].
"""

from __future__ import annotations

import functools
import json
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.regions import NUM_REGIONS
from .dynamic_albedo import DynamicAlbedo

UNITS = "meters"

MAX_COORD_M = 10.0
"""Largest |coordinate| accepted for a face in meters; larger values usually mean millimetres."""

UV_TOLERANCE = 1e-4
"""UVs may stray this far outside [0, 1] (rounding in exporters)."""


def _frozen(array: np.ndarray, dtype: np.dtype | type, name: str) -> np.ndarray:
    """A C-contiguous read-only copy of ``array`` as ``dtype``."""
    source = np.asarray(array)
    if source.dtype.hasobject or not (
        np.issubdtype(source.dtype, np.number) or np.issubdtype(source.dtype, np.bool_)
    ):
        raise InputError(f"{name} must be a numeric array, got dtype {source.dtype}")
    out = np.array(source, dtype=dtype, copy=True, order="C")
    out.flags.writeable = False
    return out


def _check_shape(array: np.ndarray, shape: tuple[int | None, ...], name: str, meaning: str) -> None:
    ok = array.ndim == len(shape) and all(
        s is None or s == a for s, a in zip(shape, array.shape, strict=True)
    )
    if not ok:
        raise InputError(f"{name} has shape {array.shape}, expected {meaning}")


def _check_finite(array: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} holds NaN or infinite values; recompute or re-export it")


def _check_range(array: np.ndarray, low: float, high: float, name: str, hint: str) -> None:
    if array.size and (float(array.min()) < low or float(array.max()) > high):
        raise InputError(
            f"{name} spans [{float(array.min()):.4g}, {float(array.max()):.4g}], outside [{low}, {high}]; {hint}"
        )


def _integer_array(array: np.ndarray, dtype: type, name: str) -> np.ndarray:
    source = np.asarray(array)
    if not (np.issubdtype(source.dtype, np.integer) or source.size == 0):
        raise InputError(f"{name} must hold integers, got dtype {source.dtype}")
    info = np.iinfo(dtype)
    if source.size and (int(source.min()) < info.min or int(source.max()) > info.max):
        raise InputError(f"{name} values do not fit {np.dtype(dtype).name}")
    return _frozen(source, dtype, name)


def _json_metadata(metadata: Mapping[str, Any]) -> Mapping[str, Any]:
    if not isinstance(metadata, Mapping) or not all(isinstance(k, str) for k in metadata):
        raise InputError("metadata must be a mapping with string keys")
    try:
        text = json.dumps(dict(metadata), allow_nan=False)
    except (TypeError, ValueError) as error:
        raise InputError(f"metadata must be JSON-serialisable without NaN ({error})") from None
    return MappingProxyType(json.loads(text))


@dataclass(frozen=True, eq=False)
class Persona:
    """A personalized face model; every array is validated and stored read-only.

    Attributes (V vertices, F triangles, K blendshapes, H x W albedo, h x w masks):
        template_id: id of the template the topology comes from.
        blendshape_names: K unique names, in blendshape order.
        neutral: ``(V, 3)`` float32, meters, template/Blender frame.
        blendshapes: ``(K, V, 3)`` float32 ABSOLUTE positions (not deltas), meters.
        faces: ``(F, 3)`` int32 vertex indices in [0, V).
        uv: ``(V, 2)`` float32 per-vertex UVs, Blender convention, within [0, 1].
        albedo: ``(H, W, 3)`` float32 static albedo ``R_0 + Delta_0`` in [0, 1].
        albedo_dynamic: :class:`DynamicAlbedo` ``(K, Hd, Wd, 3)`` signed corrections ``Delta_i``
            (a dense ndarray is accepted and wrapped); H and W are integer multiples of Hd and
            Wd (a static albedo baked from frames is finer than the net's maps).
        masks: ``(K, h, w)`` float32 UV attention masks ``A_i`` in [0, 1]; Hd and Wd must be
            integer multiples of h and w (masks are upsampled by pixel repetition).
        vertex_part: optional ``(V,)`` uint8 :class:`~ml_backend.model.regions.Region` ids.
        face_part: optional ``(F,)`` uint8 Region ids.
        metadata: free JSON data (source, created, frames used, software version...).
        units: always ``"meters"``.
    """

    template_id: str
    blendshape_names: tuple[str, ...]
    neutral: np.ndarray
    blendshapes: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    albedo: np.ndarray
    albedo_dynamic: DynamicAlbedo
    masks: np.ndarray
    vertex_part: np.ndarray | None = None
    face_part: np.ndarray | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    units: str = UNITS

    def __post_init__(self) -> None:
        put = functools.partial(object.__setattr__, self)
        if not isinstance(self.template_id, str) or not self.template_id.strip():
            raise InputError("template_id must be a non-empty string naming the template")
        if self.units != UNITS:
            raise InputError(f"units must be {UNITS!r}, got {self.units!r}; convert the arrays to meters")
        if isinstance(self.blendshape_names, str) or not isinstance(self.blendshape_names, Sequence):
            raise InputError("blendshape_names must be a sequence of strings (one per blendshape)")
        names = tuple(self.blendshape_names)
        if not all(isinstance(n, str) and n.strip() for n in names):
            raise InputError("blendshape_names must be non-empty strings")
        duplicates = sorted(n for n, c in Counter(names).items() if c > 1)
        if duplicates:
            raise InputError(f"blendshape names must be unique; duplicated: {', '.join(duplicates)}")
        put("blendshape_names", names)
        count = len(names)

        neutral = _frozen(self.neutral, np.float32, "neutral")
        _check_shape(neutral, (None, 3), "neutral", "(V, 3)")
        vertices = neutral.shape[0]
        if vertices < 3:
            raise InputError(f"neutral has {vertices} vertices; a face mesh needs at least 3")
        blendshapes = _frozen(self.blendshapes, np.float32, "blendshapes")
        _check_shape(blendshapes, (count, vertices, 3), "blendshapes", f"(K={count}, V={vertices}, 3)")
        for name, array in (("neutral", neutral), ("blendshapes", blendshapes)):
            _check_finite(array, name)
            _check_range(array, -MAX_COORD_M, MAX_COORD_M, name, "positions are in meters; convert them")

        faces = _integer_array(self.faces, np.int32, "faces")
        _check_shape(faces, (None, 3), "faces", "(F, 3) triangles")
        if faces.shape[0] < 1:
            raise InputError("faces is empty; a persona needs at least one triangle")
        _check_range(faces, 0, vertices - 1, "faces", f"indices must address the {vertices} vertices")

        uv = _frozen(self.uv, np.float32, "uv")
        _check_shape(uv, (vertices, 2), "uv", f"(V={vertices}, 2)")
        _check_finite(uv, "uv")
        _check_range(uv, -UV_TOLERANCE, 1 + UV_TOLERANCE, "uv", "UVs must lie in the unit square")

        albedo = _frozen(self.albedo, np.float32, "albedo")
        _check_shape(albedo, (None, None, 3), "albedo", "(H, W, 3) RGB")
        height, width = albedo.shape[:2]
        if height < 1 or width < 1:
            raise InputError("albedo is empty")
        _check_finite(albedo, "albedo")
        _check_range(albedo, 0.0, 1.0, "albedo", "albedo is float RGB in [0, 1]")

        dynamic = self.albedo_dynamic
        if not isinstance(dynamic, DynamicAlbedo):
            dynamic = DynamicAlbedo.from_dense(np.asarray(dynamic))
        dyn_h, dyn_w = dynamic.shape[1:3]
        if dynamic.shape[0] != count or height % dyn_h or width % dyn_w:
            raise InputError(
                f"albedo_dynamic has shape {dynamic.shape}, expected (K={count}, h, w, 3) with h, w dividing "
                f"the albedo size {height}x{width}; resample the maps"
            )

        masks = _frozen(self.masks, np.float32, "masks")
        _check_shape(masks, (count, None, None), "masks", f"(K={count}, h, w)")
        mask_h, mask_w = masks.shape[1:]
        if mask_h < 1 or mask_w < 1 or dyn_h % mask_h or dyn_w % mask_w:
            raise InputError(
                f"mask size {mask_h}x{mask_w} must divide the dynamic albedo size {dyn_h}x{dyn_w}; "
                "resample the masks to that resolution or an integer fraction of it"
            )
        _check_finite(masks, "masks")
        _check_range(masks, 0.0, 1.0, "masks", "attention masks are in [0, 1]")

        for attr, length, what in (("vertex_part", vertices, "V"), ("face_part", faces.shape[0], "F")):
            value = getattr(self, attr)
            if value is None:
                continue
            part = _integer_array(value, np.uint8, attr)
            _check_shape(part, (length,), attr, f"({what}={length},)")
            _check_range(part, 0, NUM_REGIONS - 1, attr, "values are ml_backend.model.regions.Region ids")
            put(attr, part)

        put("neutral", neutral)
        put("blendshapes", blendshapes)
        put("faces", faces)
        put("uv", uv)
        put("albedo", albedo)
        put("albedo_dynamic", dynamic)
        put("masks", masks)
        put("metadata", _json_metadata(self.metadata))

    @property
    def num_vertices(self) -> int:
        """V."""
        return int(self.neutral.shape[0])

    @property
    def num_blendshapes(self) -> int:
        """K."""
        return len(self.blendshape_names)

    @functools.cached_property
    def deltas(self) -> np.ndarray:
        """``(K, V, 3)`` float32 blendshape offsets ``S_i - S_0`` in meters (read-only)."""
        deltas = self.blendshapes - self.neutral[None]
        deltas.flags.writeable = False
        return deltas

    def mask_at_dynamic_size(self, index: int) -> np.ndarray:
        """Mask ``A_index`` upsampled to the dynamic maps' ``(Hd, Wd)`` float32 by pixel repetition."""
        height, width = self.albedo_dynamic.shape[1:3]
        mask = self.masks[index]
        return np.repeat(np.repeat(mask, height // mask.shape[0], axis=0), width // mask.shape[1], axis=1)

    @functools.cached_property
    def masks_full(self) -> np.ndarray:
        """``(K, Hd, Wd)`` float32 masks upsampled to the dynamic maps' resolution by pixel repetition."""
        height, width = self.albedo_dynamic.shape[1:3]
        rows, cols = height // self.masks.shape[1], width // self.masks.shape[2]
        full = np.repeat(np.repeat(self.masks, rows, axis=1), cols, axis=2)
        full.flags.writeable = False
        return full

    def masked_dynamic(self) -> dict[int, np.ndarray]:
        """``A_i * Delta_i`` ``(Hd, Wd, 3)`` float32 per stored dynamic map (eq. 2's summands)."""
        return {i: self.mask_at_dynamic_size(i)[..., None] * m for i, m in self.albedo_dynamic.items()}

    def _weights(self, weights: np.ndarray) -> np.ndarray:
        w = np.asarray(weights, dtype=np.float32)
        if w.ndim not in (1, 2) or w.shape[-1] != self.num_blendshapes:
            raise InputError(f"weights have shape {w.shape}, expected (K={self.num_blendshapes},) or (T, K)")
        if not np.all(np.isfinite(w)):
            raise InputError("weights hold NaN or infinite values")
        return w

    def evaluate(self, weights: np.ndarray) -> np.ndarray:
        """Blend shapes: ``S_0 + sum_i w_i (S_i - S_0)`` (paper eq. 1 with ``w_0 = 1 - sum w_i``).

        ``weights``: ``(K,)`` or ``(T, K)``.  Returns ``(V, 3)`` or ``(T, V, 3)`` float32 meters.
        """
        w = self._weights(weights)
        flat = self.deltas.reshape(self.num_blendshapes, -1)
        out = self.neutral.reshape(-1) + w @ flat
        return out.reshape((*w.shape[:-1], self.num_vertices, 3)).astype(np.float32, copy=False)

    def albedo_at(self, weights: np.ndarray, clip: bool = True) -> np.ndarray:
        """Expression albedo ``R_static + sum_i w_i A_i Delta_i`` (paper eq. 2), ``(H, W, 3)`` float32.

        ``weights``: ``(K,)``.  Zero (pruned) maps and zero weights cost nothing.  With
        ``clip`` (default) the result is clipped to [0, 1] for use as a texture.
        """
        w = self._weights(weights)
        if w.ndim != 1:
            raise InputError(f"albedo_at takes one weight vector (K,), got shape {w.shape}")
        height, width = self.albedo.shape[:2]
        change = np.zeros(self.albedo_dynamic.shape[1:], np.float32)
        for index, correction in self.albedo_dynamic.items():
            if w[index] != 0.0:
                change += w[index] * self.mask_at_dynamic_size(index)[..., None] * correction
        if change.shape[:2] != (height, width):
            import cv2

            change = cv2.resize(change, (width, height), interpolation=cv2.INTER_LINEAR)
        out = np.asarray(self.albedo, np.float32) + change
        return np.clip(out, 0.0, 1.0) if clip else out


PERSONA_NAME = "persona.persona"
"""Default persona file name inside a work directory."""


def from_template(template: Any, metadata: Mapping[str, Any]) -> Persona:
    """The template prior as a persona: its neutral, blendshapes, albedo and masks, no dynamic
    albedo (``template``: ``ml_backend.template.Template``)."""
    albedo = np.array(template.albedo, np.float32)
    return Persona(
        template_id=template.template_id,
        blendshape_names=template.names,
        neutral=np.array(template.neutral, np.float32),
        blendshapes=np.array(template.blendshapes, np.float32),
        faces=template.faces,
        uv=template.uv,
        albedo=albedo,
        albedo_dynamic=np.zeros((template.num_blendshapes, *albedo.shape), np.float32),
        masks=template.masks,
        vertex_part=template.vertex_part,
        face_part=template.face_part,
        metadata=metadata,
    )


from .persona_file import load, save  # noqa: E402  (persona_file builds on Persona above)

__all__ = ["PERSONA_NAME", "Persona", "from_template", "load", "save"]
