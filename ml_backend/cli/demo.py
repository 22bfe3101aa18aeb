"""``facepersona demo``: the main job end to end on the embedded sample (``make demo``).

analyze the sample video -> personalize (feed-forward ModelNet) -> train-personalization
(short budget) -> track (with the fine-tuned TrackNet) -> Live Link CSV -> ``blend`` (the
persona .blend with its animation) -> ``retarget`` onto ``sample_rigs/stylized_head.blend`` ->
a side-by-side preview video (input with the tracked landmarks | reconstruction | retargeted rig).  The reconstruction is
the persona (eq. 1 shape, eq. 2 dynamic albedo, tracked SH light and head rotation) rendered by
the project's renderer, the rig by Blender Workbench in a child Python (``tools/render_rig_frames.py``).
Every step says what it used; with no trained nets in ``ml_backend/models`` the demo still
runs and says so (template prior persona, landmark-fitting tracker, fine-tuning from whatever
nets there are).  Also personalizes the public-domain astronaut photo (scikit-image) and
animates it with the sample's motion (one person's motion on another's model, paper 3.3).
"""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..outputs import check_output_dir
from ..progress import ProgressCallback, TerminalBar, sub_progress
from ..video import SAMPLE_VIDEO
from .preview import PANEL_PX, render_reconstruction, write_preview

LOG = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[2]
SAMPLE_RIG = REPO_ROOT / "sample_rigs" / "stylized_head.blend"
RIG_RENDER_TOOL = REPO_ROOT / "tools" / "render_rig_frames.py"
SELECT_FRAMES = 16
"""Frames chosen for personalization (the fine-tuning target: 16 frames)."""
DEFAULT_FINETUNE_S = 150.0
"""Fine-tuning budget inside the demo's 10 minutes."""
PERSONAS_WRITTEN = 4
"""Persona files the demo writes: feed-forward, fine-tuned, the one it tracks with, the astronaut's."""
BLENDS_WRITTEN = 3
"""``.blend`` files the demo writes: the animated persona, the retargeted rig, the astronaut."""
PREVIEW_COLUMNS = 3
"""Panels side by side in the demo's preview: input, reconstruction, retargeted rig."""
ASTRONAUT_PX = 512
"""Side of the astronaut photo the demo writes and analyzes."""


def demo_bytes(models_dir: Path, preview_step: int) -> int:
    """Upper estimate of everything the demo writes into its folder (analyses, personas,
    fine-tuned nets, motion, CSV, blends, rig frames and the preview)."""
    from ..outputs import blend_bytes, livelink_csv_bytes, motion_bytes, persona_estimate, rgb_image_bytes
    from ..personalize.finetune_output import nets_bytes
    from ..template import load as load_template
    from ..texture.persona_texture import DEFAULT_TEXTURE_SIZE
    from ..video.pipeline import estimate_bytes
    from ..video.sources import open_source
    from .preview import preview_bytes

    frames = open_source(SAMPLE_VIDEO).frame_count
    channels = load_template().num_blendshapes
    persona = persona_estimate(DEFAULT_TEXTURE_SIZE)
    shown = -(-frames // max(1, preview_step))
    analyses = estimate_bytes(frames) + estimate_bytes(1) + rgb_image_bytes(ASTRONAUT_PX, ASTRONAUT_PX)
    tracked = motion_bytes(frames, channels) + livelink_csv_bytes(frames)
    blends = BLENDS_WRITTEN * blend_bytes(persona, frames * channels)
    preview = preview_bytes(shown, PREVIEW_COLUMNS) + shown * rgb_image_bytes(PANEL_PX, PANEL_PX)
    return analyses + PERSONAS_WRITTEN * persona + nets_bytes(models_dir) + tracked + blends + preview


def _say(lines: list[str], text: str) -> None:
    lines.append(text)
    print(f"demo: {text}", flush=True)


def _timed(times: dict[str, float], name: str, start: float) -> None:
    times[name] = round(time.monotonic() - start, 2)


def render_rig(blend: Path, frames: np.ndarray, fps: float, out_dir: Path) -> list[np.ndarray]:
    """Retargeted rig frames via Blender Workbench in a child Python (RGB panels)."""
    import cv2

    command = [
        sys.executable,
        str(RIG_RENDER_TOOL),
        str(blend),
        str(out_dir),
        "--frames",
        ",".join(str(int(f)) for f in frames),
        "--source-fps",
        str(fps),
        "--size",
        str(PANEL_PX),
    ]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise InputError(f"rendering the rig failed ({result.stderr.strip()[-400:]}); check that bpy works")
    panels = []
    for i in range(len(frames)):
        bgr = cv2.imread(str(out_dir / f"frame_{i:05d}.png"))
        panels.append(
            cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            if bgr is not None
            else np.zeros((PANEL_PX, PANEL_PX, 3), np.uint8)
        )
    return panels


@dataclass
class _Log:
    """What the demo says, how long each step took and the files it wrote (the report)."""

    said: list[str] = field(default_factory=list)
    times: dict[str, float] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    nme: float = float("nan")

    def say(self, text: str) -> None:
        _say(self.said, text)


def _fine_tune(out: Path, models_dir: Path, seconds: float, log: _Log, progress: ProgressCallback) -> Any:
    """train-personalization on the sample (None when skipped); says what it gained."""
    if seconds <= 0:
        log.say("fine-tuning skipped (--finetune-seconds 0)")
        return None
    try:
        from ..personalize.finetune import FinetuneOptions, finetune
    except ImportError as error:  # pragma: no cover - torch missing
        log.say(f"fine-tuning skipped: {error} (install the [train] extras)")
        return None
    start = time.monotonic()
    result = finetune(
        out / "work",
        out / "finetune",
        options=FinetuneOptions(max_seconds=seconds, models_dir=models_dir),
        progress=progress,
    )
    _timed(log.times, "finetune_s", start)
    log.files.update(persona_finetuned=str(result.persona_path), finetuned_models=str(result.models_dir))
    b, a = result.before, result.after
    log.say(
        f"fine-tuned {result.steps} steps in {result.seconds:.0f} s ({result.stopped}) from {result.start}: "
        f"held-out landmark NME {b['landmark_nme']:.4f} -> {a['landmark_nme']:.4f}, "
        f"photometric {b['photometric_l21']:.4f} -> {a['photometric_l21']:.4f}"
    )
    for note in result.notes:
        log.say(f"  fine-tune: {note}")
    return result


def _track(
    out: Path, persona: Any, models_dir: Path, log: _Log, progress: ProgressCallback
) -> tuple[Any, Path, dict]:
    """Track the sample, write the motion and its Live Link CSV; returns the motion, its path and
    the scripted-vs-tracked correlations."""
    from ..formats import livelink
    from ..formats import motion as motion_format
    from ..track import TrackOptions, track_with_report

    start = time.monotonic()
    motion, report = track_with_report(
        out / "work", persona, TrackOptions(models_dir=models_dir, neutral_frame="auto"), progress
    )
    _timed(log.times, "track_s", start)
    log.times["track_ms_per_frame"] = round(1000 * log.times["track_s"] / motion.num_frames, 1)
    motion_path = motion_format.save(motion, out / "motion.npz")
    csv_path = out / "motion_livelink.csv"
    for warning in livelink.write_csv(motion, csv_path):
        log.say(f"warning: {csv_path.name}: {warning}")
    log.files.update(motion=str(motion_path), livelink_csv=str(csv_path))
    log.nme = float(report.nme_source.mean())
    log.say(
        f"tracked {motion.num_frames} frames, landmark NME {log.nme:.4f}, "
        f"{int(report.refined.sum())} refined by landmark fitting"
    )
    for note in report.notes:
        log.say(f"  track: {note}")
    truth = _compare_with_truth(motion)
    if truth:
        log.say("scripted vs tracked (correlation): " + ", ".join(f"{k} {v:.2f}" for k, v in truth.items()))
    return motion, motion_path, truth


def _blender_steps(out: Path, persona_path: Path, motion_path: Path, log: _Log) -> Path:
    """``blend`` the persona with its motion and ``retarget`` the motion onto the sample rig;
    returns the retargeted rig's path."""
    from .blender_bridge import run_in_blender

    start = time.monotonic()
    blend_path = out / "persona_animated.blend"
    arguments = ["--persona", str(persona_path), "--motion", str(motion_path), "--out", str(blend_path)]
    if run_in_blender("blend", [*arguments, "--overwrite"]):
        raise InputError("the blend step failed (see above)")
    rig_path = out / "stylized_head_retargeted.blend"
    arguments = ["--motion", str(motion_path), "--rig", str(SAMPLE_RIG), "--out", str(rig_path)]
    if run_in_blender("retarget", [*arguments, "--overwrite"]):
        raise InputError("the retarget step failed (see above)")
    _timed(log.times, "blender_s", start)
    log.files.update(persona_blend=str(blend_path), retargeted_rig=str(rig_path))
    return rig_path


def _preview(
    out: Path, analysis: Any, persona: Any, motion: Any, rig_path: Path, step: int, log: _Log
) -> None:
    """The side-by-side preview: input + tracked landmarks | reconstruction | retargeted rig."""
    from ..template import load as load_template
    from .preview import annotated_input, source_panels

    start = time.monotonic()
    positions = np.arange(0, motion.num_frames, max(1, step))
    frames = motion.frames[positions]
    ids = load_template().landmarks468
    panels = source_panels(analysis, frames, PANEL_PX)
    blank = np.zeros((PANEL_PX, PANEL_PX, 3), np.uint8)
    columns = [
        [
            annotated_input(panels.get(int(f), blank), analysis, persona, motion, int(p), ids)
            for f, p in zip(frames, positions, strict=True)
        ],
        render_reconstruction(persona, motion, positions, 224),
        render_rig(rig_path, frames, motion.fps, out / "rig_frames"),
    ]
    preview = write_preview(
        out / "preview.mp4",
        columns,
        ["input + tracked landmarks", "reconstruction", "retargeted rig"],
        motion.fps / max(1, step),
    )
    _timed(log.times, "preview_s", start)
    log.files["preview"] = str(preview)


def run_demo(
    out: Path,
    *,
    finetune_seconds: float = DEFAULT_FINETUNE_S,
    preview_step: int = 2,
    models_dir: Path | None = None,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """Run the whole demo into ``out``; returns the report (also written to ``out/demo_report.json``)."""
    from ..formats import persona as persona_format
    from ..formats.nets_info import has_nets, read_info
    from ..personalize.feedforward import personalize
    from ..runtime.nets import MODELS_DIR
    from ..video import analyze

    progress = progress or TerminalBar("demo")
    models_dir = models_dir or MODELS_DIR
    if not SAMPLE_VIDEO.is_file():
        raise InputError(
            f"the sample video {SAMPLE_VIDEO} is missing; make it with `python tools/make_sample_video.py`"
        )
    out = check_output_dir(out, demo_bytes(models_dir, preview_step))
    out.mkdir(parents=True, exist_ok=True)
    log = _Log()
    begin = time.monotonic()
    if has_nets(models_dir):
        log.say(f"nets: {read_info(models_dir).describe()}")
    else:
        log.say(
            f"nets: no ModelNet/TrackNet ONNX in {models_dir}: the persona is the template prior and "
            "tracking is landmark fitting"
        )

    start = time.monotonic()
    analysis = analyze(
        SAMPLE_VIDEO, out / "work", select=SELECT_FRAMES, progress=sub_progress(progress, 0.0, 0.1)
    )
    _timed(log.times, "analyze_s", start)
    log.times["analyze_fps"] = round(len(analysis.frame_indices) / max(log.times["analyze_s"], 1e-6), 1)
    log.say(
        f"analyzed {len(analysis.frame_indices)} frames ({int(analysis.found.sum())} with a face), "
        f"selected {len(analysis.selected)}"
    )

    start = time.monotonic()
    persona = personalize(out / "work", progress=sub_progress(progress, 0.1, 0.15), models_dir=models_dir)
    persona_format.save(persona, out / "persona_feedforward.persona")
    _timed(log.times, "personalize_s", start)
    log.files["persona_feedforward"] = str(out / "persona_feedforward.persona")
    log.say(f"personalize (feed-forward ModelNet): {persona.metadata['model']}")

    tuned = _fine_tune(out, models_dir, finetune_seconds, log, sub_progress(progress, 0.15, 0.55))
    track_models = models_dir
    if tuned is not None:
        persona, track_models = persona_format.load(tuned.persona_path), tuned.models_dir
    persona_path = out / "persona.persona"
    persona_format.save(persona, persona_path)
    log.files["persona"] = str(persona_path)

    motion, motion_path, truth = _track(out, persona, track_models, log, sub_progress(progress, 0.55, 0.7))
    rig_path = _blender_steps(out, persona_path, motion_path, log)
    progress(0.8, "rendering the preview")
    _preview(out, analysis, persona, motion, rig_path, preview_step, log)
    try:
        log.files.update(_astronaut(out, models_dir, motion_path))
    except ImportError as error:
        log.say(f"astronaut step skipped: {error} (scikit-image provides the photo)")
    log.times["total_s"] = round(time.monotonic() - begin, 1)
    result_report = {
        "said": log.said,
        "times": log.times,
        "files": log.files,
        "nme": log.nme,
        "finetune": tuned.to_json() if tuned is not None else None,
        "truth_correlation": truth,
    }
    (out / "demo_report.json").write_text(json.dumps(result_report, indent=2) + "\n")
    progress(1.0, "done")
    print("\nFacePersona demo finished in {:.0f} s. Files:".format(log.times["total_s"]))
    for name, path in log.files.items():
        print(f"  {name:22s} {path}")
    print(f"  {'report':22s} {out / 'demo_report.json'}")
    return result_report


def _compare_with_truth(motion: Any) -> dict[str, float]:
    """Correlation of tracked and scripted weights per scripted channel (the sample's JSON)."""
    truth_path = SAMPLE_VIDEO.with_suffix(".json")
    if not truth_path.is_file():
        return {}
    truth = json.loads(truth_path.read_text())
    out: dict[str, float] = {}
    for name, values in truth["weights"].items():
        if name not in motion.names:
            continue
        scripted = np.asarray(values, np.float64)[motion.frames]
        tracked = motion.weights[:, motion.names.index(name)].astype(np.float64)
        if scripted.std() > 0 and tracked.std() > 0:
            out[name] = round(float(np.corrcoef(scripted, tracked)[0, 1]), 3)
    return out


def _astronaut(out: Path, models_dir: Path, motion_path: Path) -> dict[str, str]:
    """Personalize the astronaut photo and animate it with the sample's motion (another identity)."""
    import cv2
    import skimage.data

    from ..formats import persona as persona_format
    from ..personalize.feedforward import personalize
    from ..video import analyze
    from .blender_bridge import run_in_blender

    photo = out / "astronaut.png"
    cv2.imwrite(str(photo), cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR))
    analyze(photo, out / "astronaut_work", select=1)
    persona = personalize(out / "astronaut_work", models_dir=models_dir)
    path = persona_format.save(persona, out / "astronaut.persona")
    blend = out / "astronaut_animated.blend"
    if run_in_blender(
        "blend", ["--persona", str(path), "--motion", str(motion_path), "--out", str(blend), "--overwrite"]
    ):
        raise InputError("the astronaut blend step failed (see above)")
    print(
        f"demo: astronaut persona ({persona.metadata['model']}) animated with the sample's motion", flush=True
    )
    return {"astronaut_persona": str(path), "astronaut_blend": str(blend)}


DESCRIPTION = (
    "Analyze the embedded sample video, personalize and fine-tune, track, write the persona "
    ".blend with animation, retarget onto sample_rigs/stylized_head.blend and render a side-by-side "
    "preview (input | reconstruction | retargeted rig) into --out."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``demo`` verb's options."""
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    parser.add_argument(
        "--finetune-seconds", type=float, default=DEFAULT_FINETUNE_S, help="fine-tuning budget (0: skip)"
    )
    parser.add_argument(
        "--preview-step", type=int, default=2, help="render every n-th frame in the preview (default 2)"
    )
    parser.add_argument("--models", type=Path, help="ONNX nets folder (default: ml_backend/models)")


def command(args: argparse.Namespace) -> int:
    run_demo(
        args.out,
        finetune_seconds=args.finetune_seconds,
        preview_step=args.preview_step,
        models_dir=args.models,
    )
    return 0
