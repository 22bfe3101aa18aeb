"""Sparse storage of the K dynamic (expression-specific) albedo corrections of a persona.

Paper eq. 2: ``R = R_static + sum_i w_i A_i Delta_i^R``.  This module holds the
``Delta_i^R`` maps, each ``(H, W, 3)`` float32, signed, in albedo units (the
same [0, 1] scale as the static albedo).  Many maps are (near) zero, so only
the non-zero ones are kept; an absent map *is* zero.  The container behaves
like a read-only ``(K, H, W, 3)`` array: ``len``, ``shape``, integer indexing
and ``np.asarray`` (which fills the zeros) all work.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np

from ..errors import InputError

DYNAMIC_ABS_LIMIT = 1.0
"""Largest magnitude of a correction: albedo lives in [0, 1], so |Delta| > 1 is never meaningful."""


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


class DynamicAlbedo:
    """K signed albedo correction maps ``(K, H, W, 3)`` float32, stored sparsely (absent = zero)."""

    __slots__ = ("_maps", "_shape", "_zero")

    def __init__(self, count: int, height: int, width: int, maps: Mapping[int, np.ndarray]) -> None:
        if count < 0 or height < 1 or width < 1:
            raise InputError(
                f"dynamic albedo size ({count}, {height}, {width}) is invalid; use K >= 0 and H, W >= 1"
            )
        stored: dict[int, np.ndarray] = {}
        for index in sorted(maps):
            if not 0 <= int(index) < count:
                raise InputError(f"dynamic albedo map index {index} is outside 0..{count - 1}")
            array = np.array(maps[index], dtype=np.float32, copy=True)
            if array.shape != (height, width, 3):
                raise InputError(
                    f"dynamic albedo map {index} has shape {array.shape}, expected ({height}, {width}, 3)"
                )
            if not np.all(np.isfinite(array)):
                raise InputError(f"dynamic albedo map {index} holds NaN or infinite values; recompute it")
            peak = float(np.max(np.abs(array))) if array.size else 0.0
            if peak > DYNAMIC_ABS_LIMIT:
                raise InputError(
                    f"dynamic albedo map {index} reaches |{peak:.3g}| > {DYNAMIC_ABS_LIMIT}; corrections "
                    "are in albedo units ([0, 1] scale), rescale them"
                )
            stored[int(index)] = _readonly(array)
        self._maps = stored
        self._shape = (int(count), int(height), int(width), 3)
        self._zero = _readonly(np.zeros((height, width, 3), np.float32))

    @classmethod
    def from_dense(cls, array: np.ndarray) -> DynamicAlbedo:
        """Wrap a dense ``(K, H, W, 3)`` array; maps that are exactly zero are not stored."""
        dense = np.asarray(array)
        if dense.ndim != 4 or dense.shape[3] != 3:
            raise InputError(f"albedo_dynamic must have shape (K, H, W, 3), got {dense.shape}")
        maps = {i: dense[i] for i in range(dense.shape[0]) if np.any(dense[i] != 0)}
        return cls(dense.shape[0], dense.shape[1], dense.shape[2], maps)

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(K, H, W, 3)``."""
        return self._shape

    @property
    def dtype(self) -> np.dtype:
        """Always float32."""
        return np.dtype(np.float32)

    @property
    def ndim(self) -> int:
        """Always 4."""
        return 4

    @property
    def stored_indices(self) -> tuple[int, ...]:
        """Indices of the maps actually stored (non-zero), ascending."""
        return tuple(self._maps)

    @property
    def zero_indices(self) -> tuple[int, ...]:
        """Indices of the maps that are zero (not stored), ascending."""
        return tuple(i for i in range(self._shape[0]) if i not in self._maps)

    def __len__(self) -> int:
        return self._shape[0]

    def map(self, index: int) -> np.ndarray:
        """Map ``index`` as a read-only ``(H, W, 3)`` float32 array (zeros when not stored)."""
        count = self._shape[0]
        if not -count <= index < count:
            raise InputError(f"dynamic albedo index {index} is outside 0..{count - 1}")
        return self._maps.get(index % count, self._zero)

    def __getitem__(self, key: int | slice | tuple) -> np.ndarray:
        if isinstance(key, int | np.integer):
            return self.map(int(key))
        return self.to_dense()[key]

    def items(self) -> Iterable[tuple[int, np.ndarray]]:
        """``(index, map)`` for the stored maps only."""
        return self._maps.items()

    def to_dense(self) -> np.ndarray:
        """The full ``(K, H, W, 3)`` float32 array with zeros filled in (a new, writable array)."""
        dense = np.zeros(self._shape, np.float32)
        for index, array in self._maps.items():
            dense[index] = array
        return dense

    def __array__(self, dtype: np.dtype | None = None, copy: bool | None = None) -> np.ndarray:
        dense = self.to_dense()
        return dense if dtype is None else dense.astype(dtype)

    def pruned(self, mask_at: Callable[[int], np.ndarray], tolerance: float) -> DynamicAlbedo:
        """Drop maps whose effective contribution ``max |A_i * Delta_i|`` is at most ``tolerance``.

        ``mask_at(i)``: attention mask ``A_i`` as ``(H, W)`` at the albedo resolution.
        """
        kept = {
            i: a
            for i, a in self._maps.items()
            if float(np.max(np.abs(a * mask_at(i)[..., None]))) > tolerance
        }
        return DynamicAlbedo(self._shape[0], self._shape[1], self._shape[2], kept)

    def __repr__(self) -> str:
        return f"DynamicAlbedo(shape={self._shape}, stored={len(self._maps)})"
