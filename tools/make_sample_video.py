"""Make the embedded sample: a synthetic person performing scripted expressions, rendered by Blender.

The identity comes from the training corpus's generator (``ml_backend.train.corpus.make_identity``:
template + smooth identity correction + per-blendshape corrections + skin tone and albedo
variation).  It performs, at 24 fps: neutral, jawOpen, a smile, a blink, a brow raise, a pucker
and a second blink, with a slow head motion (yaw, pitch, roll).  Frames are rendered with
Blender Workbench (textured, studio light) in a child Python with bpy (``tools/render_frames.py``),
encoded as MPEG-4 and then checked: ``facepersona analyze`` must find the face in every frame.
The static albedo is the person's (dynamic albedo is not rendered: Workbench shows one texture).

Writes ``ml_backend/assets/sample/sample_expressions.mp4`` and ``sample_expressions.json``
(the scripted weights and head rotation per frame: ground truth for the demo and the bench).

Usage: ``python tools/make_sample_video.py [--out DIR] [--seed N] [--no-verify]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

DEFAULT_OUT = REPO_ROOT / "ml_backend" / "assets" / "sample"
NAME = "sample_expressions"
FPS = 24
SIZE_PX = 480
FRAMES = 96
"""4 s at 24 fps."""
SEED = 2026
SCRIPT: tuple[tuple[tuple[str, ...], float, int, int], ...] = (
    (("jawOpen",), 0.8, 10, 26),
    (("mouthSmileLeft", "mouthSmileRight"), 0.9, 26, 42),
    (("eyeBlinkLeft", "eyeBlinkRight"), 1.0, 42, 49),
    (("browInnerUp", "browOuterUpLeft", "browOuterUpRight"), 0.9, 50, 66),
    (("mouthPucker",), 0.9, 66, 82),
    (("eyeBlinkLeft", "eyeBlinkRight"), 1.0, 86, 92),
)
"""(channels, peak weight, first frame, end frame): each a smooth sin^2 bump."""
HEAD_DEG = (6.0, 4.0, 12.0)
"""Peak pitch, roll, yaw of the slow head motion."""


def scripted_weights(names: tuple[str, ...]) -> np.ndarray:
    """(FRAMES, K) weights of :data:`SCRIPT`."""
    weights = np.zeros((FRAMES, len(names)), np.float32)
    t = np.arange(FRAMES)
    for channels, peak, start, end in SCRIPT:
        inside = (t >= start) & (t < end)
        bump = np.where(inside, np.sin(np.pi * (t - start) / (end - start)) ** 2, 0.0) * peak
        for channel in channels:
            column = names.index(channel)
            weights[:, column] = np.maximum(weights[:, column], bump)
    return weights


def head_rotation() -> np.ndarray:
    """(FRAMES, 3) Blender 'XYZ' Euler radians: pitch, roll, yaw as slow sines."""
    t = np.arange(FRAMES) / FRAMES
    pitch, roll, yaw = (np.radians(d) for d in HEAD_DEG)
    return np.stack(
        [pitch * np.sin(4 * np.pi * t), roll * np.sin(2 * np.pi * t / 0.7), yaw * np.sin(2 * np.pi * t)],
        axis=1,
    ).astype(np.float32)


def person(seed: int):
    """The synthetic identity and its display albedo (512 px, the template's detail, the person's tone)."""
    import cv2

    from ml_backend.nets.config import CorpusConfig
    from ml_backend.template import load
    from ml_backend.train.corpus import make_identity, uv_sampler

    template = load()
    identity = make_identity(template, CorpusConfig(), np.random.default_rng(seed), uv_sampler(template))
    hires = template.albedo_hires
    ratio = identity.albedo / np.maximum(template.albedo, 1e-3)
    ratio = cv2.resize(ratio, hires.shape[:2][::-1], interpolation=cv2.INTER_CUBIC)
    return template, identity, np.clip(hires * ratio, 0.0, 1.0).astype(np.float32)


def random_takes(
    rng: np.random.Generator, frames: int, pose_deg: tuple[float, float, float], neutral_fraction: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Random frames of a turning head: ``weights (T, K)`` (the corpus's sparse expressions, or
    none with probability ``neutral_fraction``) and Blender 'XYZ' ``rotation (T, 3)`` radians,
    uniform within +-``pose_deg`` (pitch, roll, yaw)."""
    from ml_backend.nets.config import CorpusConfig
    from ml_backend.template import load
    from ml_backend.train.corpus import sparse_weights

    k = load().num_blendshapes
    cfg = CorpusConfig()
    weights = np.stack(
        [
            np.zeros(k, np.float32)
            if neutral_fraction > 0.0 and rng.random() < neutral_fraction
            else sparse_weights(rng, k, cfg)
            for _ in range(frames)
        ]
    )
    rotation = np.radians(rng.uniform(-1.0, 1.0, (frames, 3)) * np.array(pose_deg)).astype(np.float32)
    return weights, rotation


def encode(frames_dir: Path, path: Path) -> None:
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (SIZE_PX, SIZE_PX))
    if not writer.isOpened():
        raise SystemExit("OpenCV cannot write mp4v video here")
    for file in sorted(frames_dir.glob("frame_*.png")):
        writer.write(cv2.imread(str(file)))
    writer.release()


def render_video(
    template,
    identity,
    albedo: np.ndarray,
    weights: np.ndarray,
    rotation: np.ndarray,
    video: Path,
    work: Path,
    engine: str = "workbench",
) -> np.ndarray:
    """Render ``identity`` with per-frame ``weights (T, K)`` and head ``rotation (T, 3)`` with
    Workbench, or Cycles (``tools/render_frames.py --engine``, in a child Python), into the
    MPEG-4 ``video``; ``work`` holds the intermediate sequence and frames.  Returns the unposed
    per-frame meshes rendered, ``(T, V, 3)`` m."""
    deltas = identity.blendshapes - identity.neutral[None]
    positions = identity.neutral[None] + np.einsum("tk,kvc->tvc", weights, deltas)
    sequence = work / "sequence.npz"
    np.savez(
        sequence,
        faces=template.faces,
        uv=template.uv,
        positions=positions.astype(np.float32),
        rotation=rotation,
        albedo=albedo,
    )
    frames = work / "frames"
    subprocess.run(
        [
            sys.executable,
            str(REPO_ROOT / "tools" / "render_frames.py"),
            str(sequence),
            str(frames),
            "--size",
            str(SIZE_PX),
            "--engine",
            engine,
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    encode(frames, video)
    return positions


def verify(video: Path) -> int:
    from ml_backend.video import analyze

    with tempfile.TemporaryDirectory() as tmp:
        analysis = analyze(video, Path(tmp) / "work", select=4)
        found = int(analysis.found.sum())
    if found != FRAMES:
        raise SystemExit(f"analyze found the face in {found}/{FRAMES} frames; adjust the render")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--no-verify", action="store_true")
    args = parser.parse_args(argv)
    template, identity, albedo = person(args.seed)
    weights = scripted_weights(template.names)
    rotation = head_rotation()
    args.out.mkdir(parents=True, exist_ok=True)
    video = args.out / f"{NAME}.mp4"
    with tempfile.TemporaryDirectory() as tmp:
        render_video(template, identity, albedo, weights, rotation, video, Path(tmp))
    truth = {
        "format": "facepersona.sample_truth",
        "version": 1,
        "video": video.name,
        "fps": FPS,
        "seed": args.seed,
        "names": [n for n in template.names if weights[:, template.names.index(n)].any()],
        "weights": {
            n: weights[:, template.names.index(n)].round(4).tolist()
            for n in template.names
            if weights[:, template.names.index(n)].any()
        },
        "rotation_rad": rotation.round(5).tolist(),
        "note": "Blender Workbench render of a synthetic identity (training corpus generator); static albedo only",
    }
    (args.out / f"{NAME}.json").write_text(json.dumps(truth) + "\n")
    message = f"{video}: {FRAMES} frames, {video.stat().st_size / 1e6:.2f} MB"
    if not args.no_verify:
        message += f", face found in {verify(video)}/{FRAMES} frames"
    print(message)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
