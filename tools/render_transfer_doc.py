"""Render docs/transfer_neutral_smile.png: the no-UV sample rig wearing a transferred (synthetic) persona texture.

Steps: open ``sample_rigs/nouv_head.blend`` (a decimated template head, no UV map, Live Link
names, its own green material); build the synthetic persona of ``tests/transfer_synth.py``
(template albedo + wrinkle rings in the smile masks; no person was captured); mark the
``fp_*`` landmark vertex groups on the rig (here by nearest vertex, because the rig was
decimated from the template in the same frame; an artist paints them); run
``facepersona.transfer_albedo`` (xatlas makes the UV layer, the material is assigned with
Replace Material); render neutral and ``MouthSmileLeft/Right = 1`` with Cycles CPU.

Usage: ``.venv/bin/python tools/render_transfer_doc.py [--out docs/transfer_neutral_smile.png]``
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import bpy
import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from transfer_synth import synthetic_persona  # noqa: E402

import facepersona_addon  # noqa: E402
from facepersona_addon.blender_io import images, mesh  # noqa: E402
from ml_backend import template as template_module  # noqa: E402
from ml_backend.formats import persona as persona_format  # noqa: E402
from ml_backend.transfer.alignment import landmark_vertices  # noqa: E402

RIG_FILE = REPO / "sample_rigs" / "nouv_head.blend"
RIG = "nouv_head"
SMILE_KEYS = ("MouthSmileLeft", "MouthSmileRight")
SIZE = (360, 420)
SAMPLES = 32
SUN_ANGLE = math.radians(20)
"""Soft sun shadows, so the nose's shadow is not mistaken for a texture seam."""
TEXTURE = 1024
CAMERA_LOCATION = (0.0, -0.34, 0.0)
"""The face looks toward -Y: the camera sits in front of it, looking along +Y."""


def setup_scene(scene: bpy.types.Scene) -> None:
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = SAMPLES
    scene.cycles.use_denoising = True
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    scene.render.film_transparent = False
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.location = CAMERA_LOCATION
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)
    camera.data.lens = 55
    scene.collection.objects.link(camera)
    scene.camera = camera
    for name, energy, rotation in (("Key", 3.0, (1.0, 0.0, -0.5)), ("Fill", 1.2, (1.3, 0.0, 0.8))):
        light = bpy.data.objects.new(name, bpy.data.lights.new(name, "SUN"))
        light.data.energy = energy
        light.data.angle = SUN_ANGLE
        light.rotation_euler = rotation
        scene.collection.objects.link(light)
    world = bpy.data.worlds.new("World")
    world.color = (0.05, 0.05, 0.06)
    scene.world = world


def mark_landmarks(rig: bpy.types.Object) -> None:
    face = template_module.load()
    points = mesh.read_vertices(rig.data)
    for name, vertex in landmark_vertices(face.landmarks468).items():
        nearest = int(np.argmin(np.linalg.norm(points - face.neutral[vertex], axis=1)))
        rig.vertex_groups.new(name=name).add([nearest], 1.0, "REPLACE")


def render(scene: bpy.types.Scene, path: Path) -> np.ndarray:
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return cv2.imread(str(path))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "transfer_neutral_smile.png")
    args = parser.parse_args()
    facepersona_addon.register()
    bpy.ops.wm.open_mainfile(filepath=str(RIG_FILE))
    scene = bpy.context.scene
    work = Path(tempfile.mkdtemp(prefix="fp-transfer-doc-"))
    persona_path = work / "synthetic.fpersona"
    persona_format.save(synthetic_persona(), persona_path)
    assert bpy.ops.facepersona.build_persona(filepath=str(persona_path), object_name="Persona") == {
        "FINISHED"
    }
    persona_obj = bpy.data.objects["Persona"]
    rig = bpy.data.objects[RIG]
    mark_landmarks(rig)
    start = time.perf_counter()
    result = bpy.ops.facepersona.transfer_albedo(
        source_name=persona_obj.name, target_name=rig.name, resolution=TEXTURE, replace_material=True
    )
    print(f"transfer_albedo {result} in {time.perf_counter() - start:.1f} s")
    persona_obj.hide_render = True
    setup_scene(scene)
    frames = []
    for weight in (0.0, 1.0):
        for key in SMILE_KEYS:
            rig.data.shape_keys.key_blocks[key].value = weight
        frames.append(render(scene, work / f"smile_{weight:.0f}.png"))
    for frame, label in zip(frames, ("neutral", "smile (MouthSmileLeft/Right = 1)"), strict=True):
        cv2.putText(frame, label, (12, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), np.concatenate(frames, axis=1))
    albedo = rig.data.materials[-1].node_tree.nodes["fp_albedo_static"].image
    cv2.imwrite(
        str(work / "albedo.png"),
        (np.clip(images.read_image(albedo)[..., 2::-1], 0, 1) * 255).astype(np.uint8),
    )
    print(f"wrote {args.out} (work files in {work})")


if __name__ == "__main__":
    main()
