"""``facepersona bench expressions``: tracked expression weights against the truth.

The set (``tools/make_expression_set.py``): Cycles renders of identities no net trained on,
independent frames in random head poses, each neutral or showing 1-3 ARKit channels with
known weights.  Each identity goes through the real front end (``analyze`` on its frames,
``personalize``, ``track``), once with the front end's landmarks and once with the projected
true landmark vertices in their place, so detector error and solver error stay apart.  Rows:

* ``tracknet``: TrackNet alone (no landmark solve, no photometric blink);
* ``landmarks``: the landmark solve alone (every frame from the neutral frontal face, the
  detector's response not undone);
* ``final``: the shipped pipeline (:class:`~ml_backend.track.TrackOptions` defaults, no
  smoothing: the frames are independent).

Per row: Pearson r and mean absolute error of each benchmark channel over all frames, the mean
MAE over the channels, and the 3D expression error on strong frames (any true weight >= 0.5):
the mean distance between the tracked deformation (the persona's blendshape offsets times the
tracked weights) and the true one (the frame's mesh minus the identity's neutral), beside the
zero-motion baseline (the true deformation's mean length).  The embedded sample's scripted
channels are correlated with the full pipeline as ``facepersona demo`` tracks them.

With a peer's weights (``--peer``: MediaPipe's Face Landmarker on the same frames,
``tools/peer_mediapipe.py``) one more row scores the peer's blendshape scores the same way (its
3D error on the front-end persona's blendshapes).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..formats.peer_weights import PeerWeights, identity_key
from ..runtime.face_models import DEFAULT_MESH_MODEL, MESH_MODELS
from ..template import load as load_template
from ..track.pipeline import TrackOptions, track
from .common import add_peer_argument, add_set_arguments, load_peer, machine

SET_FORMAT = "facepersona.expression_set"
SET_VERSION = 1
CHANNELS = (
    "jawOpen",
    "mouthClose",
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthFunnel",
    "mouthPucker",
    "browInnerUp",
    "browDownLeft",
    "browDownRight",
    "cheekPuff",
    "eyeSquintLeft",
    "eyeSquintRight",
)
"""The channels the set exercises (``tools/make_expression_set.py``'s groups)."""
TARGET_CHANNELS = (
    "jawOpen",
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "mouthSmileLeft",
    "mouthSmileRight",
    "browInnerUp",
    "mouthPucker",
    "mouthFunnel",
)
"""Channels with the r >= 0.85 target."""
STRONG_WEIGHT = 0.5
"""A frame is strong when any true weight reaches this."""
ROWS: dict[str, TrackOptions] = {
    "tracknet": TrackOptions(
        refine="never", photometric_blink=False, smooth=False, response=False, couple_blinks=False
    ),
    "landmarks": TrackOptions(
        tracknet=False,
        refine="always",
        photometric_blink=False,
        smooth=False,
        response=False,
        couple_blinks=False,
    ),
    "final": TrackOptions(smooth=False),
}
LANDMARK_SOURCES = ("front end", "truth")
PEER_SOURCE = "own mesh"
"""The landmarks column of the peer's row: it runs its own detector and mesh."""
PEER_ROW = "MediaPipe"


@dataclass(frozen=True)
class RowResult:
    """One row: per channel r and MAE, and the strong frames' 3D errors (mm)."""

    row: str
    source: str
    r: dict[str, float]
    mae: dict[str, float]
    expression_mm: float
    zero_motion_mm: float

    @property
    def mean_mae(self) -> float:
        return float(np.mean(list(self.mae.values())))


def load_set(root: Path) -> tuple[dict, list[Path]]:
    """The set's manifest and its identity folders (validated)."""
    path = Path(root) / "expression_set.json"
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise InputError(
            f"{path}: no expression set here ({error}); render one with "
            "`python tools/make_expression_set.py OUT`"
        ) from error
    if meta.get("format") != SET_FORMAT or meta.get("version") != SET_VERSION:
        raise FormatError(f"{path}: expected {SET_FORMAT} v{SET_VERSION}; render the set again")
    folders = [Path(root) / str(seed) for seed in meta["seeds"]]
    missing = [f for f in folders if not (f / "truth.npz").exists()]
    if missing:
        raise InputError(
            f"{missing[0]}: identity not rendered; run tools/make_expression_set.py again to finish"
        )
    return meta, folders


def with_true_landmarks(workdir: Path, true_px: np.ndarray, out: Path) -> Path:
    """A copy of analysis ``workdir`` whose landmarks are ``true_px (T, 468, 2)`` source px."""
    from ..video import load_analysis
    from ..video.crops import transform_points

    shutil.copytree(workdir, out)
    analysis = load_analysis(out)
    crop = np.stack([transform_points(p, m) for p, m in zip(true_px, analysis.crop_matrices, strict=True)])
    np.save(analysis.data_dir / "landmarks.npy", true_px.astype(np.float32))
    np.save(analysis.data_dir / "crop_landmarks.npy", crop.astype(np.float32))
    return out


def track_identity(folder: Path, work: Path, mesh_model: str) -> dict[str, dict[str, np.ndarray]]:
    """Tracked weights ``(T, K)`` and the persona's deltas per landmark source and row."""
    from ..personalize.feedforward import personalize
    from ..texture.persona_texture import TextureSource
    from ..video import analyze

    truth = np.load(folder / "truth.npz", allow_pickle=False)
    frames = len(truth["weights"])
    detected = work / "front_end"
    analysis = analyze(folder / "frames", detected, select=frames, mesh_model=mesh_model)
    if not bool(np.all(analysis.found)):
        raise InputError(f"{folder}: the front end missed a frame; render the set again")
    sources = {
        "front end": detected,
        "truth": with_true_landmarks(detected, truth["landmarks468"], work / "truth"),
    }
    out: dict[str, dict[str, np.ndarray]] = {}
    for source, workdir in sources.items():
        persona = personalize(workdir, texture=TextureSource.MODEL)
        deltas = (persona.blendshapes - persona.neutral[None]).astype(np.float32)
        tracked = {row: track(workdir, persona, options).weights for row, options in ROWS.items()}
        out[source] = {"deltas": deltas, "names": np.asarray(persona.blendshape_names), **tracked}
    return out


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson r of two (N,) series (NaN when either is constant)."""
    if np.std(a) < 1e-9 or np.std(b) < 1e-9:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def score_row(collected: list[dict], truths: list[dict], source: str, row: str) -> RowResult:
    """Per channel r and MAE and the strong frames' 3D errors of one row over every identity."""
    names = [str(n) for n in collected[0][source]["names"]]
    tracked = np.concatenate([c[source][row] for c in collected])
    true = np.concatenate([t["weights"] for t in truths])
    columns = [names.index(c) for c in CHANNELS]
    r = {c: pearson(tracked[:, j], true[:, j]) for c, j in zip(CHANNELS, columns, strict=True)}
    mae = {
        c: float(np.abs(tracked[:, j] - true[:, j]).mean()) for c, j in zip(CHANNELS, columns, strict=True)
    }
    errors, baseline = [], []
    for c, t in zip(collected, truths, strict=True):
        strong = t["weights"].max(axis=1) >= STRONG_WEIGHT
        deform_true = t["vertices"][strong] - t["neutral"][None]
        deform = np.einsum("tk,kvc->tvc", c[source][row][strong], c[source]["deltas"])
        errors.append(np.linalg.norm(deform - deform_true, axis=-1).mean(axis=1))
        baseline.append(np.linalg.norm(deform_true, axis=-1).mean(axis=1))
    return RowResult(
        row,
        source,
        r,
        mae,
        1000 * float(np.concatenate(errors).mean()),
        1000 * float(np.concatenate(baseline).mean()),
    )


def score_rows(collected: list[dict], truths: list[dict]) -> list[RowResult]:
    """:class:`RowResult` per landmark source and row over every identity's frames, and the
    peer's row where ``collected`` holds one (:func:`add_peer`)."""
    pairs = [(source, row) for source in LANDMARK_SOURCES for row in ROWS]
    if PEER_SOURCE in collected[0]:
        pairs.append((PEER_SOURCE, PEER_ROW))
    return [score_row(collected, truths, source, row) for source, row in pairs]


def add_peer(tracked: dict[str, dict[str, np.ndarray]], peer: PeerWeights, seed: str) -> None:
    """Put the peer's weights of identity ``seed`` into ``tracked`` (one identity's
    :func:`track_identity` result) as the row ``PEER_SOURCE`` / ``PEER_ROW``, in the persona's
    channel order and on the front-end persona's blendshapes (for the 3D error).  Frames where
    the peer found no face count as no expression."""
    own = tracked["front end"]
    names = tuple(str(n) for n in own["names"])
    weights = np.nan_to_num(peer.for_channels(identity_key(seed), names), nan=0.0)
    frames = len(own["final"])
    if len(weights) != frames:
        raise InputError(
            f"the peer weights have {len(weights)} frames of identity {seed}, the set {frames}; "
            "rerun tools/peer_mediapipe.py on this set"
        )
    tracked[PEER_SOURCE] = {
        "deltas": own["deltas"],
        "names": own["names"],
        PEER_ROW: weights.astype(np.float32),
    }


def sample_correlations(options: TrackOptions | None = None) -> dict[str, float]:
    """Pearson r of each scripted channel of the embedded sample, tracked as the demo tracks it."""
    from ..personalize.feedforward import personalize
    from ..texture.persona_texture import TextureSource
    from ..video import SAMPLE_VIDEO, analyze

    truth = json.loads(SAMPLE_VIDEO.with_suffix(".json").read_text())
    with tempfile.TemporaryDirectory(prefix="facepersona-bench-") as tmp:
        analyze(SAMPLE_VIDEO, Path(tmp) / "work")
        persona = personalize(Path(tmp) / "work", texture=TextureSource.MODEL)
        motion = track(Path(tmp) / "work", persona, options or TrackOptions())
    frames = np.asarray(motion.frames)
    return {
        name: pearson(motion.weights[:, motion.names.index(name)], np.asarray(values)[frames])
        for name, values in truth["weights"].items()
    }


def run(
    root: Path,
    mesh_model: str = DEFAULT_MESH_MODEL,
    identities: int | None = None,
    peer: PeerWeights | None = None,
) -> tuple[list[RowResult], dict]:
    """Every row on the set at ``root`` (the first ``identities`` of it; with the ``peer``'s
    row); returns the rows and a summary dict (also the JSON ``--json`` writes)."""
    load_template()
    meta, folders = load_set(root)
    folders = folders[:identities] if identities else folders
    collected, truths = [], []
    for folder in folders:
        with tempfile.TemporaryDirectory(prefix="facepersona-bench-") as tmp:
            collected.append(track_identity(folder, Path(tmp), mesh_model))
        if peer is not None:
            add_peer(collected[-1], peer, folder.name)
        with np.load(folder / "truth.npz", allow_pickle=False) as data:
            truths.append({k: data[k] for k in ("weights", "vertices", "neutral")})
    results = score_rows(collected, truths)
    summary = {
        "set": str(root),
        "engine": meta.get("engine"),
        "identities": len(folders),
        "frames": int(sum(len(t["weights"]) for t in truths)),
        "mesh_model": mesh_model,
        "rows": [
            {
                "row": r.row,
                "landmarks": r.source,
                "r": r.r,
                "mae": r.mae,
                "mean_mae": r.mean_mae,
                "expression_mm": r.expression_mm,
                "zero_motion_mm": r.zero_motion_mm,
            }
            for r in results
        ],
    }
    return results, summary


SHORT = {
    "jawOpen": "jaw",
    "mouthClose": "mClose",
    "eyeBlinkLeft": "blinkL",
    "eyeBlinkRight": "blinkR",
    "mouthSmileLeft": "smileL",
    "mouthSmileRight": "smileR",
    "mouthFunnel": "funnel",
    "mouthPucker": "pucker",
    "browInnerUp": "browUp",
    "browDownLeft": "browDnL",
    "browDownRight": "browDnR",
    "cheekPuff": "puff",
    "eyeSquintLeft": "sqL",
    "eyeSquintRight": "sqR",
}


def format_table(results: list[RowResult], sample: dict[str, float] | None = None) -> str:
    """Markdown tables: r per channel, then MAE and the 3D errors, one line per row."""
    head = "| row | landmarks | " + " | ".join(SHORT[c] for c in CHANNELS) + " |"
    rule = "|" + "---|" * (len(CHANNELS) + 2)
    lines = ["Pearson r (tracked vs true weight, all frames)", "", head, rule]
    for r in results:
        lines.append(f"| {r.row} | {r.source} | " + " | ".join(f"{r.r[c]:.2f}" for c in CHANNELS) + " |")
    lines += ["", "Mean absolute error", "", head, rule]
    for r in results:
        lines.append(f"| {r.row} | {r.source} | " + " | ".join(f"{r.mae[c]:.3f}" for c in CHANNELS) + " |")
    lines += [
        "",
        "| row | landmarks | mean MAE | 3D expression error (strong frames) | zero motion | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        ratio = r.expression_mm / max(r.zero_motion_mm, 1e-9)
        lines.append(
            f"| {r.row} | {r.source} | {r.mean_mae:.3f} | {r.expression_mm:.2f} mm | {r.zero_motion_mm:.2f} mm | {ratio:.2f}x |"
        )
    if sample:
        lines += ["", "Embedded sample, scripted channels (final pipeline with smoothing)", ""]
        lines.append("| " + " | ".join(sample) + " |")
        lines.append("|" + "---|" * len(sample))
        lines.append("| " + " | ".join(f"{v:.2f}" for v in sample.values()) + " |")
    return "\n".join(lines)


DESCRIPTION = (
    "Per channel r and MAE and the 3D expression error of TrackNet alone, the landmark solve "
    "alone and the final pipeline, each with the front end's and with the true landmarks "
    "(ml_backend/bench/expressions.py); the set comes from tools/make_expression_set.py."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    add_set_arguments(parser)
    parser.add_argument(
        "--mesh-model",
        choices=sorted(MESH_MODELS),
        default=DEFAULT_MESH_MODEL,
        help="the front end's landmark model",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    parser.add_argument("--no-sample", action="store_true", help="skip the embedded sample's correlations")
    add_peer_argument(parser)


def command(args: argparse.Namespace) -> int:
    import json

    results, summary = run(args.set, args.mesh_model, args.identities, load_peer(args))
    sample = None if args.no_sample else sample_correlations()
    if sample is not None:
        summary["sample_r"] = sample
    print(
        f"{summary['identities']} identities x {summary['frames'] // max(summary['identities'], 1)} frames "
        f"({summary['engine']}), front end: {args.mesh_model} mesh; {machine()}"
    )
    print(format_table(results, sample))
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=1) + "\n")
    return 0
