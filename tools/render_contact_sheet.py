"""Render all template blendshapes at weight 1 into one labeled contact sheet (needs bpy).

Workbench, textured with the display albedo, from a front three-quarter view (the subject's
left side toward the camera); one tile per shape, plus the neutral and ``jawOpen+mouthClose``.  Writes ``docs/template_blendshapes.png`` by default.

Usage: ``python tools/render_contact_sheet.py [--out PATH] [--tile PX] [--names a,b,...]``
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from workbench_scene import use_workbench  # noqa: E402  (beside this script)

from ml_backend import template  # noqa: E402

DEFAULT_OUT = REPO_ROOT / "docs" / "template_blendshapes.png"
TILE_PX = 256
COLUMNS = 8
CAMERA_YAW_DEG = 28.0
"""Rotation of the camera toward the subject's left, for the three-quarter view."""
CAMERA_PITCH_DEG = 6.0
CAMERA_DISTANCE_M = 0.47
CAMERA_LENS_MM = 85.0
FACE_CENTER = (0.0, -0.02, -0.004)
LABEL_HEIGHT_PX = 22
BACKGROUND_RGB = (0.18, 0.19, 0.21)
COMBINATIONS = ("jawOpen+mouthClose",)
"""Extra tiles: mouthClose is meant on top of jawOpen (lips closed over an open jaw)."""


def build_scene(tpl: template.Template, names: list[str], tile: int):
    """A bpy scene with the template as a textured mesh carrying one shape key per name."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    from facepersona_addon.blender_io.mesh import create_mesh

    mesh = create_mesh("template", tpl.neutral, tpl.faces, tpl.uv, uv_layer_name="UVMap")
    obj = bpy.data.objects.new("template", mesh)
    scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    for name in names:
        key = obj.shape_key_add(name=name)
        key.data.foreach_set("co", tpl.blendshapes[tpl.index(name)].ravel())
        key.value = 0.0

    image = bpy.data.images.new("albedo", tpl.albedo_hires.shape[1], tpl.albedo_hires.shape[0])
    rgba = np.concatenate([tpl.albedo_hires[::-1], np.ones((*tpl.albedo_hires.shape[:2], 1), np.float32)], -1)
    image.pixels.foreach_set(rgba.ravel())
    material = bpy.data.materials.new("albedo")
    if material.node_tree is None:  # Blender < 5 creates materials without nodes
        material.use_nodes = True
    nodes = material.node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Cubic"
    material.node_tree.links.new(tex.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    mesh.materials.append(material)

    camera_data = bpy.data.cameras.new("camera")
    camera_data.lens = CAMERA_LENS_MM
    camera = bpy.data.objects.new("camera", camera_data)
    scene.collection.objects.link(camera)
    yaw, pitch = math.radians(CAMERA_YAW_DEG), math.radians(CAMERA_PITCH_DEG)
    center = np.array(FACE_CENTER)
    direction = np.array([math.sin(yaw) * math.cos(pitch), -math.cos(yaw) * math.cos(pitch), math.sin(pitch)])
    camera.location = tuple(center + CAMERA_DISTANCE_M * direction)
    camera.rotation_euler = (math.pi / 2 - pitch, 0.0, yaw)
    scene.camera = camera

    use_workbench(scene, color_type="TEXTURE", size_px=tile, background_rgb=BACKGROUND_RGB, specular=False)
    return scene, obj


def render_tiles(tpl: template.Template, names: list[str], tile: int) -> list[tuple[str, np.ndarray]]:
    """One RGB tile ``(tile, tile, 3)`` uint8 per name (the neutral first, :data:`COMBINATIONS` last)."""
    import bpy

    scene, obj = build_scene(tpl, names, tile)
    keys = obj.data.shape_keys.key_blocks
    tiles = []
    with tempfile.TemporaryDirectory() as tmp:
        for label in ["neutral", *names, *COMBINATIONS]:
            active = set(label.split("+"))
            if not active <= {"neutral", *names}:
                continue
            for name in names:
                keys[name].value = 1.0 if name in active else 0.0
            path = Path(tmp) / "tile.png"
            scene.render.filepath = str(path)
            bpy.ops.render.render(write_still=True)
            image = bpy.data.images.load(str(path))
            pixels = np.array(image.pixels[:], dtype=np.float32).reshape(tile, tile, 4)[::-1, :, :3]
            bpy.data.images.remove(image)
            tiles.append((label, np.round(pixels * 255).astype(np.uint8)))
    return tiles


def compose(tiles: list[tuple[str, np.ndarray]], tile: int) -> np.ndarray:
    """The contact sheet ``(H, W, 3)`` uint8 with a label under each tile."""
    import cv2

    rows = math.ceil(len(tiles) / COLUMNS)
    cell_h = tile + LABEL_HEIGHT_PX
    sheet = np.full((rows * cell_h, COLUMNS * tile, 3), 30, dtype=np.uint8)
    for i, (label, image) in enumerate(tiles):
        r, c = divmod(i, COLUMNS)
        sheet[r * cell_h : r * cell_h + tile, c * tile : (c + 1) * tile] = image
        cv2.putText(
            sheet,
            label,
            (c * tile + 6, r * cell_h + tile + 16),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (235, 235, 235),
            1,
            cv2.LINE_AA,
        )
    return sheet


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--tile", type=int, default=TILE_PX)
    parser.add_argument("--names", default="", help="comma-separated subset (default: all)")
    args = parser.parse_args(argv)
    tpl = template.load()
    names = [n for n in args.names.split(",") if n] or list(tpl.names)
    sheet = compose(render_tiles(tpl, names, args.tile), args.tile)
    import cv2

    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet[:, :, ::-1])
    print(f"{args.out}: {len(names)} shapes, {sheet.shape[1]}x{sheet.shape[0]} px")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
