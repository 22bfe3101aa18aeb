"""Render sample rigs (or any .blend rigs) at a few ARKit expressions into one labelled sheet (needs bpy).

Each expression is given in ARKit names and put onto the rig's own shape keys through the
retarget name matcher, so the sheet shows what retargeting does on every naming convention.
Workbench, solid shading, front three-quarter view.

Usage: ``python tools/render_rig_sheet.py [--out docs/sample_rigs.png] RIG.blend ...``
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import bpy
import cv2
import numpy as np
from mathutils import Vector

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from workbench_scene import use_workbench  # noqa: E402  (beside this script)

from facepersona_addon.animation.motion_io import shape_key_names  # noqa: E402
from ml_backend.retarget import match_channels  # noqa: E402

EXPRESSIONS: dict[str, dict[str, float]] = {
    "neutral": {},
    "jawOpen": {"jawOpen": 1.0},
    "smile": {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0},
    "blink": {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0},
    "browInnerUp": {"browInnerUp": 1.0},
    "pucker": {"mouthPucker": 1.0},
    "cheekPuff": {"cheekPuff": 1.0},
    "frown+browDown": {
        "mouthFrownLeft": 1.0,
        "mouthFrownRight": 1.0,
        "browDownLeft": 1.0,
        "browDownRight": 1.0,
    },
}
TILE_PX = 256
LABEL_PX = 22
CAMERA_YAW_DEG = 25.0
CAMERA_DISTANCE_M = 0.55
CAMERA_LENS_MM = 85.0
FONT_SCALE = 0.5
CYCLES_SAMPLES = 24
SUN_STRENGTH = 3.0


def rig_object() -> bpy.types.Object:
    meshes = [o for o in bpy.data.objects if shape_key_names(o)]
    return max(meshes, key=lambda o: len(shape_key_names(o)))


def setup_camera(obj: bpy.types.Object, engine: str) -> None:
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = TILE_PX
    scene.render.film_transparent = False
    if engine == "CYCLES":  # shows the materials' textures, including the driven dynamic albedo
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = CYCLES_SAMPLES
        world = bpy.data.worlds.new("sheet")
        world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.18, 0.19, 0.21, 1.0)
        scene.world = world
        sun = bpy.data.objects.new("KeyLight", bpy.data.lights.new("KeyLight", "SUN"))
        sun.data.energy = SUN_STRENGTH
        sun.rotation_euler = (math.radians(60), 0.0, math.radians(-30))
        scene.collection.objects.link(sun)
    else:
        use_workbench(scene, color_type="MATERIAL", png=False)
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    center = sum(corners, Vector()) / 8
    yaw = math.radians(CAMERA_YAW_DEG)
    camera = bpy.data.objects.new("SheetCamera", bpy.data.cameras.new("SheetCamera"))
    scene.collection.objects.link(camera)
    camera.data.lens = CAMERA_LENS_MM
    camera.location = center + Vector((math.sin(yaw), -math.cos(yaw), 0.05)) * CAMERA_DISTANCE_M
    camera.rotation_euler = (center - camera.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = camera


def render_tile(path: Path) -> np.ndarray:
    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return cv2.imread(str(path))


def label(image: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((LABEL_PX, image.shape[1], 3), 30, np.uint8)
    cv2.putText(
        bar, text, (4, LABEL_PX - 7), cv2.FONT_HERSHEY_SIMPLEX, FONT_SCALE, (235, 235, 235), 1, cv2.LINE_AA
    )
    return np.vstack([image, bar])


def render_rig(path: Path, workdir: Path, engine: str) -> list[np.ndarray]:
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = rig_object()
    setup_camera(obj, engine)
    bpy.context.scene.frame_set(0)
    keys_anim = obj.data.shape_keys.animation_data
    if keys_anim is not None:
        keys_anim.action = None  # show the shape keys, not the file's animation
    keys = obj.data.shape_keys.key_blocks
    names = shape_key_names(obj)
    tiles = []
    for title, weights in EXPRESSIONS.items():
        for name in names:
            keys[name].value = 0.0
        if weights:
            result = match_channels(list(weights), names)
            for target, value in result.apply(np.array([list(weights.values())], np.float32)).items():
                keys[target].value = float(value[0])
        tiles.append(label(render_tile(workdir / f"{path.stem}_{title}.png"), f"{path.stem}: {title}"))
    return tiles


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rigs", nargs="*", type=Path)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "sample_rigs.png")
    parser.add_argument("--engine", choices=("WORKBENCH", "CYCLES"), default="WORKBENCH")
    args = parser.parse_args(argv)
    rigs = args.rigs or sorted((REPO / "sample_rigs").glob("*.blend"))
    with tempfile.TemporaryDirectory() as tmp:
        rows = [np.hstack(render_rig(rig, Path(tmp), args.engine)) for rig in rigs]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), np.vstack(rows))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
