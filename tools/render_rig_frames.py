"""Render frames of an animated rig .blend with Blender Workbench, from the front (needs bpy).

Opens the .blend (e.g. the output of ``facepersona retarget``), frames the mesh with the most
shape keys from its front (-Y, the template convention), maps the motion's source frames to
scene frames as the extension keys them (``scene.frame_start`` + offset x scene fps / motion
fps), and renders them to
``OUT_DIR/frame_00000.png`` ... in order.  Used by the demo's preview (the retargeted-rig panel).

Usage: ``python tools/render_rig_frames.py RIG.blend OUT_DIR --frames 0,2,4 --source-fps 24 [--size PX]``
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from workbench_scene import use_workbench  # beside this script

LENS_MM = 85.0
MARGIN = 1.35
"""Frame the mesh's bounding box with this much room around it."""
BACKGROUND_RGB = (0.32, 0.34, 0.38)


def _face_mesh():
    import bpy

    meshes = [o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys is not None]
    if not meshes:
        raise SystemExit("the .blend has no mesh with shape keys")
    return max(meshes, key=lambda o: len(o.data.shape_keys.key_blocks))


def setup(size: int):
    import bpy

    scene = bpy.context.scene
    obj = _face_mesh()
    from mathutils import Vector

    corners = np.array([tuple(obj.matrix_world @ Vector(c)) for c in obj.bound_box], dtype=np.float64)
    center = 0.5 * (corners.min(0) + corners.max(0))
    extent = float(max(np.ptp(corners[:, 0]), np.ptp(corners[:, 2]))) * MARGIN
    sensor = 36.0
    distance = extent * LENS_MM / sensor
    camera_data = bpy.data.cameras.new("preview_camera")
    camera_data.lens = LENS_MM
    camera_data.clip_end = max(100.0, distance * 10)
    camera = bpy.data.objects.new("preview_camera", camera_data)
    scene.collection.objects.link(camera)
    camera.location = (center[0], center[1] - distance - float(np.ptp(corners[:, 1])), center[2])
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.camera = camera
    use_workbench(scene, color_type="MATERIAL", size_px=size, background_rgb=BACKGROUND_RGB)
    return scene


def main(argv: list[str] | None = None) -> int:
    import bpy

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("blend", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--frames", required=True, help="comma-separated source frame indices of the motion")
    parser.add_argument("--source-fps", type=float, required=True, help="the motion's frame rate")
    parser.add_argument("--size", type=int, default=320)
    args = parser.parse_args(argv)
    bpy.ops.wm.open_mainfile(filepath=str(args.blend.resolve()))
    scene = setup(args.size)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    source = [int(f) for f in args.frames.split(",") if f]
    ratio = scene.render.fps / scene.render.fps_base / args.source_fps
    frames = [scene.frame_start + (f - source[0]) * ratio for f in source]
    for i, frame in enumerate(frames):
        scene.frame_set(math.floor(frame), subframe=frame - math.floor(frame))
        scene.render.filepath = str(args.out_dir / f"frame_{i:05d}.png")
        bpy.ops.render.render(write_still=True)
    print(f"rendered {len(frames)} frames to {args.out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
