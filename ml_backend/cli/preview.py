"""``facepersona preview WORKDIR --out preview.mp4``: does tracking follow the face?

For an analyzed video (and its persona and motion: ``WORKDIR/persona.persona`` and
``WORKDIR/motion.npz`` when present, else the persona is made and the video tracked here) this
writes a side-by-side MPEG-4: the input frame with the tracked persona's landmarks drawn on it
(projected with the motion's head pose), and the persona rendered at that frame's pose,
expression and lighting, with the strongest channels written under it.  A user sees at once
whether the jaw, lids and brows move with the person.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..outputs import check_output_file

LANDMARK_COLOR = (80, 230, 120)
"""RGB of the drawn landmarks."""
TEXT_COLOR = (240, 240, 240)
FLAG_COLOR = (255, 90, 70)
"""RGB of a doubtful frame's flags (``ml_backend.track.frame_flags``) on the input panel."""
SHOWN_CHANNELS = 3
"""How many of the frame's strongest channels are written under the render."""
MOTION_NAME = "motion.npz"
PANEL_PX = 320
"""Side of each preview panel, px."""
PREVIEW_LABELS = ("input + tracked landmarks", "persona")
"""The columns of ``facepersona preview``, left to right."""
BACKGROUND = 0.33
"""Gray of the reconstruction panel's background."""
PREVIEW_BYTES_PER_PANEL = 20_000
"""Upper estimate of one encoded panel of one preview frame (mp4v; about 8.5 KB measured on the
test footage, doubled for busier frames), for the free-space check."""


def _motion_for(workdir: Path, persona: Any, motion_path: Path | None) -> Any:
    """The motion to show: ``motion_path`` (a motion ``.npz`` or a Live Link ``.csv`` take, its
    channels matched to the persona's by name), else ``WORKDIR/motion.npz``, else tracked now."""
    from ..formats.motion import load as load_motion
    from ..track import track

    path = motion_path or workdir / MOTION_NAME
    if path.suffix.lower() == ".csv":
        from ..formats import livelink

        return on_channels(livelink.read_csv(path), persona.blendshape_names)
    if path.exists():
        return load_motion(path)
    if motion_path is not None:
        raise InputError(f"{motion_path}: no such motion; pass a motion .npz or a Live Link .csv take")
    return track(workdir, persona)


def on_channels(motion: Any, names: tuple[str, ...]) -> Any:
    """``motion`` with its weights over ``names`` (matched by name; channels it lacks stay 0)."""
    import dataclasses

    weights = np.zeros((motion.num_frames, len(names)), np.float32)
    for i, name in enumerate(motion.names):
        if name in names:
            weights[:, names.index(name)] = motion.weights[:, i]
    return dataclasses.replace(motion, names=tuple(names), weights=weights)


def source_panels(analysis: Any, frames: np.ndarray, panel_px: int) -> dict[int, np.ndarray]:
    """Source frames ``frames`` of the analyzed input as RGB ``(panel_px, panel_px, 3)``
    letterboxed squares (any input ``analyze`` reads: video, image folder, image)."""
    return {index: letterbox_panel(rgb, panel_px) for index, rgb in analysis.source_frames(frames).items()}


def letterbox_panel(image: np.ndarray, panel_px: int) -> np.ndarray:
    """``image (H, W, 3)`` centered in a black square (offsets ``(side - H) // 2``, ``(side - W)
    // 2``), resized to ``(panel_px, panel_px, 3)``."""
    import cv2

    h, w = image.shape[:2]
    side = max(h, w)
    square = np.zeros((side, side, 3), image.dtype)
    square[(side - h) // 2 : (side - h) // 2 + h, (side - w) // 2 : (side - w) // 2 + w] = image
    return cv2.resize(square, (panel_px, panel_px))


def annotated_input(
    panel: np.ndarray, analysis: Any, persona: Any, motion: Any, row: int, landmark_ids: np.ndarray
) -> np.ndarray:
    """``panel`` (the source frame of motion frame ``row``, as :func:`letterbox_panel` makes it)
    with the persona's 468 landmarks drawn where the motion's head pose projects them."""
    import cv2

    from ..track.pose import project_source

    width, height = analysis.source_size
    side = max(width, height)
    points = persona.evaluate(motion.weights[row])[landmark_ids]
    pixels = project_source(points, motion.rotation[row], motion.translation[row], analysis.source_size)
    pixels = (pixels + np.array([side - width, side - height]) // 2) * (panel.shape[0] / side)
    out = np.ascontiguousarray(panel).copy()
    for x, y in np.rint(pixels).astype(int):
        cv2.circle(out, (int(x), int(y)), 1, LANDMARK_COLOR, -1, cv2.LINE_AA)
    return out


def caption(panel: np.ndarray, motion: Any, row: int) -> np.ndarray:
    """``panel`` with the frame's :data:`SHOWN_CHANNELS` strongest channels written at its foot."""
    import cv2

    weights = motion.weights[row]
    order = [i for i in np.argsort(-weights) if not motion.names[i].startswith("eyeLook")][:SHOWN_CHANNELS]
    text = "  ".join(f"{motion.names[i]} {weights[i]:.2f}" for i in order)
    out = np.ascontiguousarray(panel)
    cv2.putText(out, text, (6, out.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.38, TEXT_COLOR, 1, cv2.LINE_AA)
    return out


def motion_flags(analysis: Any, motion: Any) -> dict[int, tuple[str, ...]]:
    """Source frame -> why its tracking is doubtful, for the motion's frames
    (:func:`ml_backend.track.frame_flags.frame_flags` on the analysis and the motion's yaw)."""
    from ..track.frame_flags import frame_flags
    from ..track.pipeline import YAW_AXIS

    position = {int(f): i for i, f in enumerate(analysis.frame_indices)}
    rows = [r for r, f in enumerate(motion.frames) if int(f) in position and analysis.found[position[int(f)]]]
    faceless = [int(f) for f in motion.frames if int(f) in position and not analysis.found[position[int(f)]]]
    positions = np.array([position[int(motion.frames[r])] for r in rows], np.int64)
    return frame_flags(analysis, positions, np.asarray(motion.rotation)[rows, YAW_AXIS], faceless)


def flagged(panel: np.ndarray, reasons: tuple[str, ...]) -> np.ndarray:
    """``panel`` with ``reasons`` written at its foot (unchanged without any)."""
    import cv2

    out = np.ascontiguousarray(panel)
    if reasons:
        text = "doubtful: " + ", ".join(reasons)
        cv2.putText(
            out, text, (6, out.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.42, FLAG_COLOR, 1, cv2.LINE_AA
        )
    return out


def write_tracking_preview(
    workdir: str | Path, out: str | Path, motion_path: Path | None = None, step: int = 1
) -> Path:
    """Write the preview of ``workdir`` to ``out`` (every ``step``-th tracked frame); returns ``out``."""
    from ..formats.persona import PERSONA_NAME
    from ..formats.persona import load as load_persona
    from ..personalize.feedforward import personalize
    from ..template import load as load_template
    from ..video import load_analysis

    workdir, out = Path(workdir), Path(out)
    if step < 1:
        raise InputError(f"--step must be at least 1, got {step}")
    analysis = load_analysis(workdir)
    shown = -(-len(analysis.frame_indices) // step)
    check_output_file(out, preview_bytes(shown, len(PREVIEW_LABELS)), create_folder=True)
    persona_path = workdir / PERSONA_NAME
    persona = load_persona(persona_path) if persona_path.exists() else personalize(workdir)
    motion = _motion_for(workdir, persona, motion_path)
    rows = np.arange(0, motion.num_frames, step)
    renders = render_reconstruction(persona, motion, rows, PANEL_PX)
    panels = source_panels(analysis, motion.frames[rows], PANEL_PX)
    blank = np.zeros((PANEL_PX, PANEL_PX, 3), np.uint8)
    ids = load_template().landmarks468
    placed = bool(np.any(motion.translation))  # a Live Link take has no head position to draw at
    inputs = [
        annotated_input(panels.get(int(motion.frames[r]), blank), analysis, persona, motion, int(r), ids)
        if placed
        else panels.get(int(motion.frames[r]), blank)
        for r in rows
    ]
    renders = [caption(p, motion, int(r)) for p, r in zip(renders, rows, strict=True)]
    flags = motion_flags(analysis, motion)
    inputs = [flagged(p, flags.get(int(motion.frames[r]), ())) for p, r in zip(inputs, rows, strict=True)]
    out.parent.mkdir(parents=True, exist_ok=True)
    return write_preview(out, [inputs, renders], list(PREVIEW_LABELS), motion.fps / step)


def preview_bytes(frames: int, columns: int) -> int:
    """Upper estimate of a preview mp4 of ``frames`` frames of ``columns`` panels side by side."""
    return frames * columns * PREVIEW_BYTES_PER_PANEL


def render_reconstruction(persona: Any, motion: Any, indices: np.ndarray, size: int) -> list[np.ndarray]:
    """The persona performing ``motion`` frames ``indices``, rendered by the project's renderer.

    Returns RGB uint8 ``(size, size, 3)`` panels; the head is centered (translation dropped).
    """
    import cv2
    import torch

    from ..model.camera import DEFAULT_DISTANCE_M
    from ..render.pose import pose_to_camera
    from ..render.renderer import FaceRenderer

    renderer = FaceRenderer(persona.faces, persona.uv, size_px=size)
    panels = []
    for i in indices:
        w = motion.weights[i]
        shape = torch.from_numpy(persona.evaluate(w)[None].astype(np.float32))
        euler = torch.from_numpy(motion.rotation[i][None].astype(np.float32))
        t = torch.tensor([[0.0, 0.0, DEFAULT_DISTANCE_M]])
        albedo = torch.from_numpy(persona.albedo_at(w)).permute(2, 0, 1)[None].float()
        with torch.no_grad():
            out = renderer(
                pose_to_camera(shape, euler, t),
                albedo,
                torch.from_numpy(motion.sh[i][None].astype(np.float32)),
                background=torch.full((1, 3, size, size), BACKGROUND),
            )
        image = out.image[0].clamp(0, 1).permute(1, 2, 0).numpy()
        panels.append(cv2.resize((image * 255 + 0.5).astype(np.uint8), (PANEL_PX, PANEL_PX)))
    return panels


def write_preview(path: Path, columns: list[list[np.ndarray]], labels: list[str], fps: float) -> Path:
    """Side-by-side mp4 of equally long panel lists, each column labelled."""
    import cv2

    count = len(columns[0])
    width = PANEL_PX * len(columns)
    tmp = path.with_name(path.stem + ".tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, PANEL_PX))
    if not writer.isOpened():
        check_output_file(path)  # a folder that cannot be written is named as such, not as the codec
        raise InputError(
            f"OpenCV cannot encode mp4v video into {tmp}; the preview frames could not be encoded"
        )
    for t in range(count):
        row = np.hstack([column[t] for column in columns])
        bgr = cv2.cvtColor(row, cv2.COLOR_RGB2BGR)
        for c, label in enumerate(labels):
            cv2.putText(
                bgr,
                label,
                (c * PANEL_PX + 8, 20),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.5,
                (240, 240, 240),
                1,
                cv2.LINE_AA,
            )
        writer.write(bgr)
    writer.release()
    tmp.replace(path)
    return path


DESCRIPTION = (
    "Write a side-by-side video of an analyzed WORKDIR: each input frame with the tracked "
    "persona's landmarks drawn on it, beside the persona rendered at the tracked pose, expression and "
    "light.  Uses WORKDIR/persona.persona and WORKDIR/motion.npz when present."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``preview`` verb's options."""
    parser.add_argument("workdir", type=Path, help="an analysis work directory (facepersona analyze)")
    parser.add_argument("--out", type=Path, required=True, help="the .mp4 to write")
    parser.add_argument(
        "--motion",
        type=Path,
        default=None,
        help="a motion .npz or Live Link .csv take (default: WORKDIR/motion.npz or track now)",
    )
    parser.add_argument("--step", type=int, default=1, help="every n-th frame (default 1)")
    parser.add_argument(
        "--progress-json", action="store_true", help="end with a JSON line naming the preview"
    )


def command(args: argparse.Namespace) -> int:
    import json

    path = write_tracking_preview(args.workdir, args.out, args.motion, args.step)
    if args.progress_json:
        print(
            json.dumps({"progress": 1.0, "message": "preview written", "preview_path": str(path)}), flush=True
        )
    else:
        print(f"wrote {path}")
    return 0
