"""``facepersona bench``: one table of the engine's speed and accuracy on this machine.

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
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..runtime.face_models import DEFAULT_MESH_MODEL, MESH_MODELS

ASTRONAUT_FRAMES = 24
ASTRONAUT_SIZE = (640, 480)
ASTRONAUT_FACE = (225.0, 135.0)
"""Approximate face center in the astronaut photo (px)."""
JITTER = {"angle_deg": 12.0, "scale": (0.9, 1.2), "shift_px": (40.0, 30.0)}


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo, else platform)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    """One line: nproc, CPU model, load average."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{os.cpu_count()} CPUs ({len(os.sched_getaffinity(0))} usable), {cpu_model()}, load {load:.1f}"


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
        from ..train.table1 import aligned_error_mm
    except ImportError as error:
        return f"not measured ({error}; install the training extras)"
    ours = aligned_error_mm(np.asarray(persona.neutral, np.float64), neutral, skin)
    prior = aligned_error_mm(template.neutral, neutral, skin)
    return f"{ours:.3f} mm (template {prior:.3f} mm; skin, after rigid alignment)"


def run_bench(finetune_seconds: float, models: Path | None, video: Path | None) -> list[tuple[str, str]]:
    """Run every measurement; returns the table rows (name, value)."""
    from ..personalize.feedforward import personalize
    from ..runtime.nets import MODELS_DIR, has_nets, read_info
    from ..video import SAMPLE_VIDEO, analyze
    from .demo import SELECT_FRAMES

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


def register(subparsers: argparse._SubParsersAction) -> None:
    """Make ``facepersona bench`` (no sub-benchmark) print the engine table; ``bench engine`` too.

    ``bench`` may already exist with sub-benchmarks (``bench table1`` of the training verbs):
    then the engine table becomes its default and its ``engine`` entry.
    """
    bench = subparsers.choices.get("bench")
    if bench is None:
        bench = subparsers.add_parser("bench", help="benchmarks (no argument: the engine table)")
        which = bench.add_subparsers(dest="bench", metavar="BENCH")
    else:
        which = next(a for a in bench._actions if isinstance(a, argparse._SubParsersAction))
    engine = which.add_parser(
        "engine",
        help="one table: analyze fps, personalize / fine-tune time and gain, tracking ms/frame and NME",
        description="Measure the engine on the embedded sample (or --video) and a jittered astronaut clip; "
        "prints one table with the machine described.",
    )
    for parser in (bench, engine):
        parser.add_argument("--video", type=Path, help="video to measure (default: the embedded sample)")
        parser.add_argument("--models", type=Path, help="ONNX nets folder (default: ml_backend/models)")
        parser.add_argument(
            "--finetune-seconds", type=float, default=60.0, help="fine-tuning budget (0: skip)"
        )
    bench.set_defaults(func=_run)
    engine.set_defaults(func=_run)
    expressions = which.add_parser(
        "expressions",
        help="tracked expression weights vs the truth on Cycles renders of unseen identities",
        description="Per channel r and MAE and the 3D expression error of TrackNet alone, the landmark solve "
        "alone and the final pipeline, each with the front end's and with the true landmarks "
        "(ml_backend/track/expression_bench.py); the set comes from tools/make_expression_set.py.",
    )
    _add_set_arguments(expressions)
    expressions.add_argument(
        "--mesh-model",
        choices=sorted(MESH_MODELS),
        default=DEFAULT_MESH_MODEL,
        help="the front end's landmark model",
    )
    expressions.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    expressions.add_argument(
        "--no-sample", action="store_true", help="skip the embedded sample's correlations"
    )
    _add_peer_argument(expressions)
    expressions.set_defaults(func=_run_expressions)
    real = which.add_parser(
        "real",
        help="tracking on real clips against labels made by eye (docs/real_clips.md)",
        description="jawOpen against the inner-lip opening, labelled blinks and open eyes, per clip "
        "(ml_backend/track/real_clip_bench.py).",
    )
    real.add_argument("--clips", type=Path, default=Path("out/real_clips"), help="folder with the clips")
    real.add_argument(
        "--labels", type=Path, default=Path("docs/real_clip_labels.json"), help="the labels file"
    )
    real.add_argument("--work", type=Path, default=Path("out/real_work"), help="analysis cache folder")
    _add_peer_argument(real)
    real.set_defaults(func=_run_real)
    texture = which.add_parser(
        "texture",
        help="photometric error at held-out frames: the net's albedo vs the texture baked from frames",
        description="On the Cycles expression set (made from frames 0-5, measured at 6-9) and on analyzed real "
        "clips (ml_backend/texture/texture_bench.py); also the skin tone against the truth on the set.",
    )
    _add_set_arguments(texture)
    texture.add_argument(
        "--real-work",
        type=Path,
        default=Path("out/real_work"),
        help="analyzed real clips (bench real's cache)",
    )
    texture.set_defaults(func=_run_texture)
    neutral = which.add_parser(
        "neutral",
        help="the persona's neutral against the truth on the Cycles expression set",
        description="Analyze and personalize each identity of the set; the neutral's skin error after "
        "rigid alignment beside the template's (ml_backend/personalize/neutral_bench.py).",
    )
    _add_set_arguments(neutral)
    neutral.add_argument("--work", type=Path, default=Path("out/neutral_work"), help="analysis cache folder")
    neutral.add_argument(
        "--gain-factors",
        type=float,
        nargs="+",
        default=[1.0],
        help="also measure the lift with its gains scaled by these (1: as shipped)",
    )
    neutral.set_defaults(func=_run_neutral)


def _add_set_arguments(parser: argparse.ArgumentParser) -> None:
    """``--set`` (the Cycles expression set, ``tools/make_expression_set.py``) and ``--identities``."""
    parser.add_argument(
        "--set",
        type=Path,
        default=Path("out/expressions"),
        help="the expression set folder (default out/expressions)",
    )
    parser.add_argument("--identities", type=int, default=None, help="only the first N identities")


def _add_peer_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--peer",
        type=Path,
        default=None,
        help="peer weights of the same frames (tools/peer_mediapipe.py): scored beside FacePersona's",
    )


def _peer(args: argparse.Namespace):
    """The ``--peer`` file, loaded and validated, or None."""
    from ..formats import peer_weights

    return peer_weights.load(args.peer) if args.peer else None


def _run_expressions(args: argparse.Namespace) -> int:
    import json

    from ..track import expression_bench

    results, summary = expression_bench.run(args.set, args.mesh_model, args.identities, _peer(args))
    sample = None if args.no_sample else expression_bench.sample_correlations()
    if sample is not None:
        summary["sample_r"] = sample
    print(
        f"{summary['identities']} identities x {summary['frames'] // max(summary['identities'], 1)} frames "
        f"({summary['engine']}), front end: {args.mesh_model} mesh; {machine()}"
    )
    print(expression_bench.format_table(results, sample))
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


def _run_real(args: argparse.Namespace) -> int:
    from ..track import real_clip_bench

    results = real_clip_bench.run(args.clips, args.labels, args.work, peer=_peer(args))
    print(f"{len(results)} real clips; {machine()}")
    print(real_clip_bench.format_table(results))
    return 0


def _run_neutral(args: argparse.Namespace) -> int:
    from ..personalize import neutral_bench

    factors = tuple(args.gain_factors)
    rows = neutral_bench.run(args.set, args.work, factors, args.identities)
    print(f"{len(rows)} Cycles identities of {args.set}; {machine()}")
    print(neutral_bench.format_table(rows, factors))
    return 0


def _run_texture(args: argparse.Namespace) -> int:
    from ..texture import texture_bench

    print(f"texture from frames; {machine()}")
    if args.set.exists():
        print(texture_bench.format_table(texture_bench.run_set(args.set, args.identities), "Cycles identity"))
    else:
        print(f"{args.set}: no expression set (python tools/make_expression_set.py {args.set})")
    if args.real_work.exists():
        print()
        print(texture_bench.format_table(texture_bench.run_real(args.real_work), "real clip"))
    return 0


def _run(args: argparse.Namespace) -> int:
    print(format_table(run_bench(args.finetune_seconds, args.models, args.video)))
    return 0
