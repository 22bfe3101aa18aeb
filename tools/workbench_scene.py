"""The Workbench render setup shared by the docs / sample render tools (bpy, no other imports).

The tools (``render_frames``, ``render_contact_sheet``, ``render_rig_frames``,
``render_rig_sheet``) run as scripts in a child Python, so this sits beside them and is imported
by name.  A Workbench (GL) render must not happen inside a pytest process that later imports
torch for the first time (it segfaults there); the tests render in child processes.
"""

from __future__ import annotations

from typing import Any

STUDIO_LIGHT = "STUDIO"


def use_workbench(
    scene: Any,
    *,
    color_type: str,
    size_px: int | None = None,
    background_rgb: tuple[float, float, float] | None = None,
    specular: bool = True,
    png: bool = True,
) -> None:
    """Render ``scene`` with Workbench under the studio light.

    Args:
        scene: the ``bpy.types.Scene``.
        color_type: ``"TEXTURE"`` (the active image texture) or ``"MATERIAL"`` (material colors).
        size_px: square output side (resolution at 100 %), or None to keep the scene's.
        background_rgb: a flat viewport background, or None for the world's.
        specular: keep Workbench's specular highlight (off for albedo-true docs renders).
        png: write PNG files.
    """
    scene.render.engine = "BLENDER_WORKBENCH"
    shading = scene.display.shading
    shading.light = STUDIO_LIGHT
    shading.color_type = color_type
    if not specular:
        shading.show_specular_highlight = False
    if background_rgb is not None:
        shading.background_type = "VIEWPORT"
        shading.background_color = background_rgb
    if size_px is not None:
        scene.render.resolution_x = scene.render.resolution_y = size_px
        scene.render.resolution_percentage = 100
    if png:
        scene.render.image_settings.file_format = "PNG"
