"""``facepersona bench``: one table of the engine's speed and accuracy, with the machine it ran on.

Rows: analyze fps, personalize time, the persona's neutral against the sample's true face (in mm;
the sample is a Workbench render of a corpus identity), fine-tune time and held-out gain, tracking ms/frame and
landmark NME (per inter-ocular distance; the tracked model projected into the source frames
vs FaceMesh) on the embedded sample and on a jittered astronaut clip (scikit-image's public
domain photo, random small rotations / scales / shifts per frame), with the machine described
(nproc, CPU model, load average).
"""

from __future__ import annotations

import argparse
import functools
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from .common import machine

ASTRONAUT_FRAMES = 24
ASTRONAUT_SIZE = (640, 480)
ASTRONAUT_FACE = (225.0, 135.0)
"""Approximate face center in the astronaut photo (px)."""
JITTER = {"angle_deg": 12.0, "scale": (0.9, 1.2), "shift_px": (40.0, 30.0)}


def astronaut_clip(path: Path, frames: int = ASTRONAUT_FRAMES, seed: int = 0) -> Path:
    """Write the jittered-astronaut clip (mp4) to ``path``."""
    import cv2
    import skimage.data

    rng = np.random.default_rng(seed)
    photo = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, ASTRONAUT_SIZE)
    for _ in range(frames):
        angle = rng.uniform(-JITTER["angle_deg"], JITTER["angle_deg"])
        scale = rng.uniform(*JITTER["scale"])
        shift = rng.uniform(-1, 1, size=2) * np.array(JITTER["shift_px"])
        matrix = cv2.getRotationMatrix2D(ASTRONAUT_FACE, angle, scale)
        matrix[:, 2] += np.array(ASTRONAUT_SIZE) / 2.0 + shift - np.array(ASTRONAUT_FACE)
        writer.write(cv2.warpAffine(photo, matrix, ASTRONAUT_SIZE, borderValue=(90, 90, 90)))
    writer.release()
    return path


def _track(workdir: Path, persona: Any, models: Path) -> tuple[float, float, int]:
    from ..track import TrackOptions, track_with_report

    start = time.monotonic()
    motion, report = track_with_report(workdir, persona, TrackOptions(models_dir=models))
    elapsed = time.monotonic() - start
    return 1000 * elapsed / motion.num_frames, float(report.nme_source.mean()), motion.num_frames


@functools.cache
def _sample_truth() -> tuple[Any, np.ndarray, np.ndarray]:
    """The template, the embedded sample's true neutral (V, 3) and the skin mask, built once:
    the sample's identity is the corpus generator's at the seed in ``sample_expressions.json``."""
    import json

    from ..nets.config import CorpusConfig
    from ..template import SKIN
    from ..template import load as load_template
    from ..train.corpus import make_identity, uv_sampler
    from ..video import SAMPLE_VIDEO

    truth = json.loads(SAMPLE_VIDEO.with_suffix(".json").read_text())
    template = load_template()
    identity = make_identity(
        template, CorpusConfig(), np.random.default_rng(truth["seed"]), uv_sampler(template)
    )
    return template, identity.neutral, template.vertex_part == SKIN


def sample_neutral_error(persona: Any) -> str:
    """The persona's neutral against the embedded sample's true identity (skin, rigid alignment,
    mean mm), next to the template's (needs torch for the corpus generator; said when it is
    missing)."""
    try:
        template, neutral, skin = _sample_truth()
        from ..geometry.alignment import aligned_error_mm
    except ImportError as error:
        return f"not measured ({error}; install the training extras)"
    ours = aligned_error_mm(np.asarray(persona.neutral, np.float64), neutral, skin)
    prior = aligned_error_mm(template.neutral, neutral, skin)
    return f"{ours:.3f} mm (template {prior:.3f} mm; skin, after rigid alignment)"


def run_bench(finetune_seconds: float, models: Path | None, video: Path | None) -> list[tuple[str, str]]:
    """Run every measurement; returns the table rows (name, value)."""
    from ..cli.demo import SELECT_FRAMES
    from ..formats.nets_info import has_nets, read_info
    from ..personalize.feedforward import personalize
    from ..runtime.nets import MODELS_DIR
    from ..video import SAMPLE_VIDEO, analyze

    models = models or MODELS_DIR
    video = video or SAMPLE_VIDEO
    rows: list[tuple[str, str]] = [("machine", machine())]
    rows.append(
        ("nets", read_info(models).describe() if has_nets(models) else f"none in {models} (template prior)")
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        start = time.monotonic()
        analysis = analyze(video, root / "work", select=SELECT_FRAMES)
        elapsed = time.monotonic() - start
        count = len(analysis.frame_indices)
        rows.append(
            (f"analyze ({video.name})", f"{count / elapsed:.1f} fps ({count} frames, {elapsed:.1f} s)")
        )
        start = time.monotonic()
        persona = personalize(root / "work", models_dir=models)
        rows.append(
            (
                f"personalize ({len(persona.metadata['frames_used'])} frames)",
                f"{time.monotonic() - start:.2f} s",
            )
        )
        if video == SAMPLE_VIDEO:
            rows.append(("persona neutral vs the sample's true face", sample_neutral_error(persona)))
        track_models = models
        if finetune_seconds > 0:
            from ..formats.persona import load as load_persona
            from ..personalize.finetune import FinetuneOptions, finetune

            result = finetune(
                root / "work",
                root / "ft",
                options=FinetuneOptions(max_seconds=finetune_seconds, models_dir=models),
            )
            b, a = result.before, result.after
            rows.append(
                (
                    f"fine-tune ({len(result.train_frames)} frames, {result.steps} steps, {result.stopped})",
                    f"{result.seconds:.0f} s; held-out NME {b['landmark_nme']:.4f} -> {a['landmark_nme']:.4f}, "
                    f"photometric {b['photometric_l21']:.4f} -> {a['photometric_l21']:.4f}",
                )
            )
            persona, track_models = load_persona(result.persona_path), result.models_dir
            if video == SAMPLE_VIDEO:
                rows.append(("fine-tuned persona neutral vs the true face", sample_neutral_error(persona)))
        ms, nme, frames = _track(root / "work", persona, track_models)
        rows.append((f"track ({video.name}, {frames} frames)", f"{ms:.1f} ms/frame, NME {nme:.4f}"))
        clip = astronaut_clip(root / "astronaut.mp4")
        analyze(clip, root / "astro", select=4)
        ms, nme, frames = _track(root / "astro", None, models)
        rows.append((f"track (jittered astronaut, {frames} frames)", f"{ms:.1f} ms/frame, NME {nme:.4f}"))
    return rows


def format_table(rows: list[tuple[str, str]]) -> str:
    """A two-column plain-text table."""
    width = max(len(name) for name, _ in rows)
    line = "+" + "-" * (width + 2) + "+" + "-" * (max(len(v) for _, v in rows) + 2) + "+"
    body = [f"| {name:<{width}} | {value:<{len(line) - width - 7}} |" for name, value in rows]
    return "\n".join([line, *body, line])


DESCRIPTION = (
    "Measure the engine on the embedded sample (or --video) and a jittered astronaut clip; "
    "prints one table with the machine described."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The engine table's options (also ``bench``'s own: ``facepersona bench`` alone prints it)."""
    parser.add_argument("--video", type=Path, help="video to measure (default: the embedded sample)")
    parser.add_argument("--models", type=Path, help="ONNX nets folder (default: ml_backend/models)")
    parser.add_argument("--finetune-seconds", type=float, default=60.0, help="fine-tuning budget (0: skip)")


def command(args: argparse.Namespace) -> int:
    print(format_table(run_bench(args.finetune_seconds, args.models, args.video)))
    return 0
