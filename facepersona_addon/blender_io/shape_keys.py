# SPDX-License-Identifier: GPL-3.0-or-later
"""Shape keys in bulk: write absolute key positions, read them back."""

from __future__ import annotations

from collections.abc import Sequence

import bpy
import numpy as np

BASIS_NAME = "Basis"


def add_shape_keys(obj: bpy.types.Object, names: Sequence[str], positions: np.ndarray) -> None:
    """Add a Basis (the mesh's current positions) and one key per name.

    Args:
        names: K shape-key names; none may exist on the object yet.
        positions: (K, V, 3) absolute positions in meters.
    """
    mesh = obj.data
    existing = set(mesh.shape_keys.key_blocks.keys()) if mesh.shape_keys else set()
    clash = existing.intersection(names)
    if clash:
        raise ValueError(f"shape keys already exist on {obj.name!r}: {sorted(clash)}")
    if positions.shape[0] != len(names) or positions.shape[1] != len(mesh.vertices):
        raise ValueError(
            f"positions {positions.shape} do not match {len(names)} keys x {len(mesh.vertices)} vertices"
        )
    if mesh.shape_keys is None:
        obj.shape_key_add(name=BASIS_NAME, from_mix=False)
    flat = np.ascontiguousarray(positions, dtype=np.float32).reshape(len(names), -1)
    for name, row in zip(names, flat, strict=True):
        block = obj.shape_key_add(name=name, from_mix=False)
        block.data.foreach_set("co", row)
        block.slider_min = 0.0
        block.slider_max = 1.0
        block.value = 0.0
    mesh.update()


def read_shape_keys(obj: bpy.types.Object) -> tuple[list[str], np.ndarray]:
    """Names and (K, V, 3) absolute positions of every key but the basis."""
    keys = obj.data.shape_keys
    if keys is None:
        return [], np.zeros((0, len(obj.data.vertices), 3), dtype=np.float32)
    blocks = [b for b in keys.key_blocks if b != keys.reference_key]
    out = np.empty((len(blocks), len(obj.data.vertices) * 3), dtype=np.float32)
    for row, block in zip(out, blocks, strict=True):
        block.data.foreach_get("co", row)
    return [b.name for b in blocks], out.reshape(len(blocks), -1, 3)
