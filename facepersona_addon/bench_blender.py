# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender side of ``facepersona bench blender``: build a persona object, key a 10-minute motion, retarget it.

Targets: build a persona (template mesh, 56 shape keys, drivers, textures) <= 2 s;
write a 10-minute 30 fps motion (18,000 frames x 56 channels) <= 2 s; retarget it <= 2 s.
Prints a table of medians over a few repeats, measured in one run.

Usage: ``facepersona bench blender [--repeats 3]`` (``ml_backend/bench/blender.py``), which runs
``python -m facepersona_addon.bench_blender`` in a Python with bpy: the engine never imports bpy.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import bpy
import numpy as np

from ml_backend import template as template_module
from ml_backend.formats import motion as motion_format
from ml_backend.formats import persona as persona_format

from .animation import motion_io
from .persona import build

REPO = Path(__file__).resolve().parents[1]

FPS = 30
MINUTES = 10
FRAMES = FPS * 60 * MINUTES
TARGET_S = 2.0
DYNAMIC_AMPLITUDE = 0.05


def all_dynamic_persona() -> persona_format.Persona:
    """The template as a persona with all 56 dynamic albedo maps non-zero (the worst case for drivers)."""
    tpl = template_module.load()
    rng = np.random.default_rng(0)
    height, width = tpl.albedo.shape[:2]
    dynamic = rng.normal(0, DYNAMIC_AMPLITUDE, (tpl.num_blendshapes, height, width, 3)).astype(np.float32)
    return persona_format.Persona(
        template_id=tpl.template_id, blendshape_names=tpl.names, neutral=tpl.neutral, blendshapes=tpl.blendshapes,
        faces=tpl.faces, uv=tpl.uv, albedo=tpl.albedo, albedo_dynamic=dynamic, masks=tpl.masks,
    )  # fmt: skip


def long_motion(names: tuple[str, ...]) -> motion_format.Motion:
    rng = np.random.default_rng(1)
    zeros = np.zeros((FRAMES, 3), np.float32)
    weights = rng.random((FRAMES, len(names))).astype(np.float32)
    return motion_format.Motion(names, weights, zeros, zeros, np.zeros((FRAMES, 27), np.float32), float(FPS))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    persona = all_dynamic_persona()
    motion = long_motion(persona.blendshape_names)
    rig = REPO / "sample_rigs" / "cc4_head.blend"
    rows: dict[str, list[float]] = {"build persona": [], "key motion": [], "retarget": []}
    for _ in range(args.repeats):
        bpy.ops.wm.open_mainfile(filepath=str(rig))
        context = bpy.context
        context.scene.render.fps = FPS
        target = bpy.data.objects["cc4_head"]
        start = time.perf_counter()
        obj = build.build_persona_object(context, persona)
        rows["build persona"].append(time.perf_counter() - start)
        start = time.perf_counter()
        motion_io.apply_motion(context, obj, motion, "Take", head=False)
        rows["key motion"].append(time.perf_counter() - start)
        start = time.perf_counter()
        motion_io.apply_motion(context, target, motion_io.motion_from_object(obj), "Retarget", head=False)
        rows["retarget"].append(time.perf_counter() - start)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, bpy {bpy.app.version_string}"
    )
    print(f"persona: {persona.num_vertices} vertices, {persona.num_blendshapes} shape keys, "
          f"{len(persona.albedo_dynamic.items())} driven dynamic maps; motion: {FRAMES} frames x {len(motion.names)}")  # fmt: skip
    print("| step | median s | min s | target s | ok |\n|---|---|---|---|---|")
    for name, values in rows.items():
        median = statistics.median(values)
        print(
            f"| {name} | {median:.3f} | {min(values):.3f} | {TARGET_S:.1f} | {'yes' if median <= TARGET_S else 'NO'} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
