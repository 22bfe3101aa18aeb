# SPDX-License-Identifier: GPL-3.0-or-later
"""numpy <-> Blender images.

Float images are created as 32-bit float buffers, packed into the .blend as
OpenEXR (so signed values and values above 1 survive a save/reload) and given a
fake user (an image with no users is dropped on save).
"""

from __future__ import annotations

import bpy
import numpy as np

COLOR_LINEAR = "Linear Rec.709"
"""Colour space for albedo maps (linear reflectance values)."""

COLOR_DATA = "Non-Color"
"""Colour space for data maps (signed albedo corrections, masks)."""


def _to_rgba_rows_bottom_up(pixels: np.ndarray) -> np.ndarray:
    """(H, W, C) image rows top-down -> flat RGBA float32 rows bottom-up (Blender's pixel order)."""
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    height, width, channels = pixels.shape
    rgba = np.ones((height, width, 4), dtype=np.float32)
    if channels == 1:
        rgba[..., :3] = pixels
    else:
        rgba[..., :channels] = pixels[..., :4]
    return np.ascontiguousarray(rgba[::-1]).ravel()


def create_float_image(
    name: str, pixels: np.ndarray, colorspace: str = COLOR_DATA, pack: bool = True
) -> bpy.types.Image:
    """A new float image from (H, W, 3|4) or (H, W) values, rows top-down (never reuses an existing image).

    UV (u, v) samples row ``(1 - v) * H`` of ``pixels``: the convention of docs/architecture.md.
    """
    height, width = pixels.shape[:2]
    image = bpy.data.images.new(
        name, width=width, height=height, alpha=True, float_buffer=True, is_data=colorspace == COLOR_DATA
    )
    image.colorspace_settings.name = colorspace
    image.pixels.foreach_set(_to_rgba_rows_bottom_up(np.asarray(pixels, dtype=np.float32)))
    image.update()
    image.use_fake_user = True
    if pack:
        image.file_format = "OPEN_EXR"
        image.pack()
    return image


def read_image(image: bpy.types.Image) -> np.ndarray:
    """(H, W, 4) float32 pixels of an image, rows top-down."""
    width, height = image.size
    flat = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(flat)
    return flat.reshape(height, width, 4)[::-1].copy()
