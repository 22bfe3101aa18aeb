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
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..progress import ProgressCallback, TerminalBar, sub_progress
from ..video import SAMPLE_VIDEO
from .preview import PANEL_PX, render_reconstruction, write_preview

LOG = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[2]
SAMPLE_RIG = REPO_ROOT / "sample_rigs" / "stylized_head.blend"
RIG_RENDER_TOOL = REPO_ROOT / "tools" / "render_rig_frames.py"
SELECT_FRAMES = 16
"""Frames chosen for personalization (the issue's fine-tuning target: 16 frames)."""
DEFAULT_FINETUNE_S = 150.0
"""Fine-tuning budget inside the demo's 10 minutes."""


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


def run_demo(
    out: Path,
    *,
    finetune_seconds: float = DEFAULT_FINETUNE_S,
    preview_step: int = 2,
    models_dir: Path | None = None,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """Run the whole demo into ``out``; returns the report (also written to ``out/demo_report.json``)."""
    from ..formats import livelink
    from ..formats import motion as motion_format
    from ..formats import persona as persona_format
    from ..personalize.feedforward import personalize
    from ..runtime.nets import MODELS_DIR, has_nets, read_info
    from ..track import TrackOptions, track_with_report
    from ..video import analyze
    from .blender_bridge import run_in_blender

    progress = progress or TerminalBar("demo")
    models_dir = models_dir or MODELS_DIR
    if not SAMPLE_VIDEO.is_file():
        raise InputError(
            f"the sample video {SAMPLE_VIDEO} is missing; make it with `python tools/make_sample_video.py`"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    said: list[str] = []
    times: dict[str, float] = {}
    files: dict[str, str] = {}
    begin = time.monotonic()

    if has_nets(models_dir):
        info = read_info(models_dir)
        _say(said, f"nets: {info.describe()}")
    else:
        _say(
            said,
            f"nets: no ModelNet/TrackNet ONNX in {models_dir}: the persona is the template prior and tracking is landmark fitting",
        )

    start = time.monotonic()
    analysis = analyze(
        SAMPLE_VIDEO, out / "work", select=SELECT_FRAMES, progress=sub_progress(progress, 0.0, 0.1)
    )
    _timed(times, "analyze_s", start)
    times["analyze_fps"] = round(len(analysis.frame_indices) / max(times["analyze_s"], 1e-6), 1)
    _say(
        said,
        f"analyzed {len(analysis.frame_indices)} frames ({int(analysis.found.sum())} with a face), selected {len(analysis.selected)}",
    )

    start = time.monotonic()
    plain = personalize(out / "work", progress=sub_progress(progress, 0.1, 0.15), models_dir=models_dir)
    persona_format.save(plain, out / "persona_feedforward.persona")
    _timed(times, "personalize_s", start)
    files["persona_feedforward"] = str(out / "persona_feedforward.persona")
    _say(said, f"personalize (feed-forward ModelNet): {plain.metadata['model']}")

    persona = plain
    track_models = models_dir
    finetune_report: dict[str, Any] | None = None
    if finetune_seconds > 0:
        try:
            from ..personalize.finetune import FinetuneOptions, finetune
        except ImportError as error:  # pragma: no cover - torch missing
            _say(said, f"fine-tuning skipped: {error} (install the [train] extras)")
        else:
            start = time.monotonic()
            result = finetune(
                out / "work",
                out / "finetune",
                options=FinetuneOptions(max_seconds=finetune_seconds, models_dir=models_dir),
                progress=sub_progress(progress, 0.15, 0.55),
            )
            _timed(times, "finetune_s", start)
            persona = persona_format.load(result.persona_path)
            track_models = result.models_dir
            finetune_report = result.to_json()
            files["persona_finetuned"] = str(result.persona_path)
            files["finetuned_models"] = str(result.models_dir)
            b, a = result.before, result.after
            _say(
                said,
                f"fine-tuned {result.steps} steps in {result.seconds:.0f} s ({result.stopped}) from {result.start}: "
                f"held-out landmark NME {b['landmark_nme']:.4f} -> {a['landmark_nme']:.4f}, "
                f"photometric {b['photometric_l21']:.4f} -> {a['photometric_l21']:.4f}",
            )
            for note in result.notes:
                _say(said, f"  fine-tune: {note}")
    else:
        _say(said, "fine-tuning skipped (--finetune-seconds 0)")
    persona_path = out / "persona.persona"
    persona_format.save(persona, persona_path)
    files["persona"] = str(persona_path)

    start = time.monotonic()
    motion, report = track_with_report(
        out / "work",
        persona,
        TrackOptions(models_dir=track_models, neutral_frame="auto"),
        sub_progress(progress, 0.55, 0.7),
    )
    _timed(times, "track_s", start)
    times["track_ms_per_frame"] = round(1000 * times["track_s"] / motion.num_frames, 1)
    motion_path = motion_format.save(motion, out / "motion.npz")
    csv_path = out / "motion_livelink.csv"
    livelink.write_csv(motion, csv_path)
    files.update(motion=str(motion_path), livelink_csv=str(csv_path))
    nme = float(report.nme_source.mean())
    _say(
        said,
        f"tracked {motion.num_frames} frames, landmark NME {nme:.4f}, {int(report.refined.sum())} refined by landmark fitting",
    )
    for note in report.notes:
        _say(said, f"  track: {note}")
    truth = _compare_with_truth(motion)
    if truth:
        _say(
            said, "scripted vs tracked (correlation): " + ", ".join(f"{k} {v:.2f}" for k, v in truth.items())
        )

    start = time.monotonic()
    blend_path = out / "persona_animated.blend"
    if run_in_blender(
        "blend",
        [
            "--persona",
            str(persona_path),
            "--motion",
            str(motion_path),
            "--out",
            str(blend_path),
            "--overwrite",
        ],
    ):
        raise InputError("the blend step failed (see above)")
    rig_path = out / "stylized_head_retargeted.blend"
    if run_in_blender(
        "retarget",
        ["--motion", str(motion_path), "--rig", str(SAMPLE_RIG), "--out", str(rig_path), "--overwrite"],
    ):
        raise InputError("the retarget step failed (see above)")
    _timed(times, "blender_s", start)
    files.update(persona_blend=str(blend_path), retargeted_rig=str(rig_path))
    progress(0.8, "rendering the preview")

    start = time.monotonic()
    from ..template import load as load_template
    from .preview import annotated_input, source_panels

    positions = np.arange(0, motion.num_frames, max(1, preview_step))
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
        motion.fps / max(1, preview_step),
    )
    _timed(times, "preview_s", start)
    files["preview"] = str(preview)

    try:
        files.update(_astronaut(out, models_dir, motion_path))
    except ImportError as error:
        _say(said, f"astronaut step skipped: {error} (scikit-image provides the photo)")
    times["total_s"] = round(time.monotonic() - begin, 1)
    result_report = {
        "said": said,
        "times": times,
        "files": files,
        "nme": nme,
        "finetune": finetune_report,
        "truth_correlation": truth,
    }
    (out / "demo_report.json").write_text(json.dumps(result_report, indent=2) + "\n")
    progress(1.0, "done")
    print("\nFacePersona demo finished in {:.0f} s. Files:".format(times["total_s"]))
    for name, path in files.items():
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


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demo``."""
    p = subparsers.add_parser(
        "demo",
        help="the main job end to end on the embedded sample (make demo)",
        description="Analyze the embedded sample video, personalize and fine-tune, track, write the persona "
        ".blend with animation, retarget onto sample_rigs/stylized_head.blend and render a side-by-side "
        "preview (input | reconstruction | retargeted rig) into --out.",
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument(
        "--finetune-seconds", type=float, default=DEFAULT_FINETUNE_S, help="fine-tuning budget (0: skip)"
    )
    p.add_argument(
        "--preview-step", type=int, default=2, help="render every n-th frame in the preview (default 2)"
    )
    p.add_argument("--models", type=Path, help="ONNX nets folder (default: ml_backend/models)")
    p.set_defaults(func=lambda args: _run(args))


def _run(args: argparse.Namespace) -> int:
    run_demo(
        args.out,
        finetune_seconds=args.finetune_seconds,
        preview_step=args.preview_step,
        models_dir=args.models,
    )
    return 0
