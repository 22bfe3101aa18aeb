"""Render a textured mesh sequence with Blender Workbench, one PNG per frame (needs bpy).

Input: an ``.npz`` with ``faces (F, 3)`` int, ``uv (V, 2)`` (Blender convention),
``positions (T, V, 3)`` meters (template/Blender frame), optional ``rotation (T, 3)`` Blender
'XYZ' Euler radians and ``location (T, 3)`` meters (the object's transform per frame), and
``albedo (H, W, 3)`` float in [0, 1] (row 0 at the top, v = 1).  The camera looks at the face
from -Y (the template's front, ``ml_backend.model.camera``'s convention).  Used by
``tools/make_sample_video.py`` (the sample's renders) and the demo (the reconstruction panel).

Usage: ``python tools/render_frames.py SEQUENCE.npz OUT_DIR [--size PX] [--lens MM] [--distance M] [--engine cycles]``
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))  # run as a script in a child Python: find facepersona_addon

from workbench_scene import use_workbench  # noqa: E402  (beside this script)

LENS_MM = 85.0
DISTANCE_M = 0.75
"""Camera distance: the face (~0.16 m) fills about half of the frame at 85 mm."""
FACE_CENTER_Z_M = 0.0
BACKGROUND_RGB = (0.32, 0.34, 0.38)
CYCLES_SAMPLES = 16
CYCLES_WORLD_STRENGTH = 0.6
CYCLES_KEY_W = 60.0
CYCLES_KEY_SIZE_M = 0.5
"""Cycles (``--engine cycles``): path tracing, a soft key light above and beside the camera."""


def build_scene(
    faces: np.ndarray,
    uv: np.ndarray,
    positions: np.ndarray,
    albedo: np.ndarray,
    size: int,
    lens: float,
    distance: float,
    engine: str = "workbench",
):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    from facepersona_addon.blender_io.mesh import create_mesh

    mesh = create_mesh("face", positions, faces, uv, uv_layer_name="UVMap")
    obj = bpy.data.objects.new("face", mesh)
    obj.rotation_mode = "XYZ"
    scene.collection.objects.link(obj)
    height, width = albedo.shape[:2]
    image = bpy.data.images.new("albedo", width, height)
    rgba = np.concatenate([albedo[::-1], np.ones((height, width, 1), np.float32)], -1)
    image.pixels.foreach_set(rgba.astype(np.float32).ravel())
    material = bpy.data.materials.new("albedo")
    if material.node_tree is None:
        material.use_nodes = True
    nodes = material.node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    material.node_tree.links.new(tex.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    mesh.materials.append(material)
    camera_data = bpy.data.cameras.new("camera")
    camera_data.lens = lens
    camera = bpy.data.objects.new("camera", camera_data)
    scene.collection.objects.link(camera)
    camera.location = (0.0, -distance, FACE_CENTER_Z_M)
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.camera = camera
    if engine == "cycles":
        use_cycles(scene, size, distance)
    else:
        use_workbench(
            scene, color_type="TEXTURE", size_px=size, background_rgb=BACKGROUND_RGB, specular=False
        )
    return scene, obj, mesh


def use_cycles(scene, size: int, distance: float) -> None:
    """Path-traced alternative to Workbench (another renderer for the same face): Cycles on the
    CPU, a key light above the camera and a dim grey world, :data:`CYCLES_SAMPLES` samples."""
    import bpy

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = CYCLES_SAMPLES
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    world = bpy.data.worlds.new("world")
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*BACKGROUND_RGB, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = CYCLES_WORLD_STRENGTH
    scene.world = world
    light_data = bpy.data.lights.new("key", "AREA")
    light_data.energy = CYCLES_KEY_W
    light_data.size = CYCLES_KEY_SIZE_M
    light = bpy.data.objects.new("key", light_data)
    light.location = (0.25, -distance, 0.35)
    light.rotation_euler = (math.radians(60.0), 0.0, math.radians(20.0))
    scene.collection.objects.link(light)


def render(
    sequence: Path, out_dir: Path, size: int, lens: float, distance: float, engine: str = "workbench"
) -> int:
    import bpy

    data = np.load(sequence, allow_pickle=False)
    positions = data["positions"]
    count = len(positions)
    rotation = data["rotation"] if "rotation" in data else np.zeros((count, 3))
    location = data["location"] if "location" in data else np.zeros((count, 3))
    scene, obj, mesh = build_scene(
        data["faces"], data["uv"], positions[0], data["albedo"], size, lens, distance, engine
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    for t in range(count):
        mesh.vertices.foreach_set("co", positions[t].astype(np.float32).ravel())
        mesh.update()
        obj.rotation_euler = tuple(float(v) for v in rotation[t])
        obj.location = tuple(float(v) for v in location[t])
        scene.render.filepath = str(out_dir / f"frame_{t:05d}.png")
        bpy.ops.render.render(write_still=True)
    return count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequence", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--size", type=int, default=480)
    parser.add_argument("--lens", type=float, default=LENS_MM)
    parser.add_argument("--distance", type=float, default=DISTANCE_M)
    parser.add_argument("--engine", choices=("workbench", "cycles"), default="workbench")
    args = parser.parse_args(argv)
    count = render(args.sequence, args.out_dir, args.size, args.lens, args.distance, args.engine)
    print(f"rendered {count} frames to {args.out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
