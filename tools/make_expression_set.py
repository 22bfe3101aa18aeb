"""Render the expression benchmark's frames: unseen identities, known ARKit weights, Cycles.

Each identity comes from the corpus generator at a seed no net trained on (from
:data:`FIRST_SEED`), and performs :data:`FRAMES_PER_IDENTITY` independent frames in random head
poses: one neutral, the others one of :data:`EXPRESSION_GROUPS` (1-3 channels, each weight
uniform in :data:`WEIGHT_RANGE`), so every group is covered evenly across the set.  Frames are
rendered by Blender (``tools/render_frames.py``; Cycles by default: another renderer than the
one the nets trained with) as an image folder per identity, which ``facepersona analyze``
reads like a set of photos (the detector runs on every frame).

Writes ``OUT/<seed>/frames/frame_*.png`` and ``OUT/<seed>/truth.npz`` (``weights (T, K)``,
``rotation (T, 3)`` Blender 'XYZ' radians, ``vertices (T, V, 3)`` m unposed, ``neutral (V, 3)``,
``landmarks468 (T, 468, 2)`` source px: the true landmark vertices projected, ``names``,
``albedo (512, 512, 3)`` the rendered texture), plus ``OUT/expression_set.json`` (format, version, seeds, engine).  Identities
already rendered are kept, so an interrupted run resumes.

Usage: ``python tools/make_expression_set.py OUT [--identities 24] [--engine cycles]``
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_heldout_set import project_render  # noqa: E402  (beside this script)
from make_sample_video import SIZE_PX, person, render_video  # noqa: E402

SET_FORMAT = "facepersona.expression_set"
SET_VERSION = 1
FIRST_SEED = 11000
"""Identities use seeds FIRST_SEED, FIRST_SEED + 1, ... (no training, calibration, Table 1 or
held-out set uses these)."""
FRAMES_PER_IDENTITY = 10
WEIGHT_RANGE = (0.35, 1.0)
POSE_DEG = (12.0, 6.0, 30.0)
"""Uniform head-pose ranges (pitch, roll, yaw), degrees."""
EXPRESSION_GROUPS: tuple[tuple[str, ...], ...] = (
    ("jawOpen",),
    ("jawOpen", "mouthClose"),
    ("eyeBlinkLeft", "eyeBlinkRight"),
    ("eyeBlinkLeft",),
    ("eyeBlinkRight",),
    ("mouthSmileLeft", "mouthSmileRight"),
    ("mouthSmileLeft",),
    ("mouthSmileRight",),
    ("mouthFunnel",),
    ("mouthPucker",),
    ("browInnerUp",),
    ("browDownLeft", "browDownRight"),
    ("cheekPuff",),
    ("eyeSquintLeft", "eyeSquintRight"),
    ("jawOpen", "mouthSmileLeft", "mouthSmileRight"),
    ("eyeBlinkLeft", "eyeBlinkRight", "browInnerUp"),
    ("jawOpen", "mouthFunnel"),
    ("mouthPucker", "browInnerUp"),
)
"""Channel groups a frame shows together (each channel with its own weight)."""


def identity_takes(
    index: int, names: tuple[str, ...], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``weights (T, K)`` and ``rotation (T, 3)`` for identity number ``index`` of the set: frame
    0 neutral, frame j the group ``(index * (T - 1) + j - 1) % len(EXPRESSION_GROUPS)``."""
    t = FRAMES_PER_IDENTITY
    weights = np.zeros((t, len(names)), np.float32)
    for j in range(1, t):
        group = EXPRESSION_GROUPS[(index * (t - 1) + j - 1) % len(EXPRESSION_GROUPS)]
        for name in group:
            weights[j, names.index(name)] = rng.uniform(*WEIGHT_RANGE)
    rotation = np.radians(rng.uniform(-1.0, 1.0, (t, 3)) * np.array(POSE_DEG)).astype(np.float32)
    rotation[0] *= 0.3  # the neutral frame near frontal, as a user's reference frame would be
    return weights, rotation


def render_identity(index: int, seed: int, engine: str, out: Path) -> None:
    """Render identity ``seed`` into ``out/<seed>/`` (frames and truth)."""
    template, identity, albedo = person(seed)
    weights, rotation = identity_takes(index, template.names, np.random.default_rng(seed + 1))
    folder = out / str(seed)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        vertices = render_video(template, identity, albedo, weights, rotation, work / "v.mp4", work, engine)
        frames = folder / "frames"
        frames.mkdir(parents=True, exist_ok=True)
        for png in sorted((work / "frames").glob("frame_*.png")):
            png.replace(frames / png.name)
    landmarks = np.stack(
        [
            project_render(v, r, SIZE_PX)[template.landmarks468]
            for v, r in zip(vertices, rotation, strict=True)
        ]
    )
    np.savez_compressed(
        folder / "truth.npz",
        weights=weights,
        rotation=rotation,
        vertices=vertices.astype(np.float32),
        neutral=identity.neutral.astype(np.float32),
        landmarks468=landmarks.astype(np.float32),
        names=np.asarray(template.names),
        albedo=albedo.astype(np.float32),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the folder to write")
    parser.add_argument("--identities", type=int, default=24)
    parser.add_argument("--engine", choices=("workbench", "cycles"), default="cycles")
    parser.add_argument("--first-seed", type=int, default=FIRST_SEED)
    args = parser.parse_args(argv)
    if args.identities < 1:
        raise SystemExit("--identities must be at least 1")
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = [args.first_seed + i for i in range(args.identities)]
    for index, seed in enumerate(seeds):
        if (args.out / str(seed) / "truth.npz").exists():
            continue
        render_identity(index, seed, args.engine, args.out)
        print(f"identity {seed}: {index + 1}/{len(seeds)}", flush=True)
    meta = {
        "format": SET_FORMAT,
        "version": SET_VERSION,
        "seeds": seeds,
        "engine": args.engine,
        "frames_per_identity": FRAMES_PER_IDENTITY,
        "size_px": SIZE_PX,
        "groups": [list(g) for g in EXPRESSION_GROUPS],
    }
    (args.out / "expression_set.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {args.out}: {len(seeds)} identities x {FRAMES_PER_IDENTITY} frames ({args.engine})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
