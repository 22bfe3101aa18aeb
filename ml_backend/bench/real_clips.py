"""``facepersona bench real``: tracking on real footage against labels made by eye.

Each clip (``docs/real_clips.md`` lists where to get them) is analyzed, personalized and
tracked with :class:`~ml_backend.track.TrackOptions`.  Labels (``docs/real_clip_labels.json``,
format ``facepersona.real_clip_labels`` v1) give, per clip, source frames where both eyes are
closed (``blink``), clearly open (``open``), the mouth clearly open or closed.  Per clip:

* speech: Pearson r of the tracked ``jawOpen`` with the inner-lip opening the front end sees
  (landmarks 13-14 over the eye distance), and ``jawOpen``'s 95th percentile;
* blinks: the share of labelled blink frames where both ``eyeBlink`` channels reach
  :data:`BLINK_ON`, and of open-eye frames where both stay at or below :data:`BLINK_OFF`;
* mouth: median ``jawOpen`` on open-mouth and on closed-mouth frames.

With a peer's weights (``--peer``, :mod:`ml_backend.formats.peer_weights`) each clip also gets
the peer's row, scored the same way on the same frames against the same lip opening.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..formats.peer_weights import PeerWeights, clip_key
from ..geometry.fitting import EYE_CORNERS, INNER_LIPS
from ..track.pipeline import TrackOptions, track
from .common import add_peer_argument, load_peer, machine

LABELS_FORMAT = "facepersona.real_clip_labels"
LABELS_VERSION = 1
BLINK_ON = 0.7
"""A labelled blink counts as tracked when both eyeBlink channels reach this."""
BLINK_OFF = 0.2
"""An open-eye frame counts as tracked when both eyeBlink channels stay at or below this."""


@dataclass(frozen=True)
class ClipResult:
    """One clip's figures (module docstring)."""

    clip: str
    tracker: str
    frames: int
    jaw_r: float
    jaw_p95: float
    blinks_caught: float
    open_kept: float
    jaw_mouth_open: float
    jaw_mouth_closed: float
    blink_frames: int
    open_frames: int


def load_labels(path: Path) -> dict:
    """The labels file, validated."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise InputError(f"{path}: cannot read the clip labels ({error})") from error
    if data.get("format") != LABELS_FORMAT or data.get("version") != LABELS_VERSION:
        raise FormatError(f"{path}: expected {LABELS_FORMAT} v{LABELS_VERSION}")
    return data


def lip_opening(landmarks_px: np.ndarray) -> np.ndarray:
    """Inner-lip gap over the eye distance, ``(T,)``, of landmarks ``(T, 468, 2)`` px."""
    eye = np.linalg.norm(landmarks_px[:, EYE_CORNERS[0]] - landmarks_px[:, EYE_CORNERS[1]], axis=1)
    gap = np.linalg.norm(landmarks_px[:, INNER_LIPS[0]] - landmarks_px[:, INNER_LIPS[1]], axis=1)
    return gap / np.maximum(eye, 1e-6)


TRACKER = "FacePersona"
"""The tracker column of FacePersona's own rows."""
PEER_TRACKER = "MediaPipe"
"""The tracker column of a peer's rows."""


def score_clip(name: str, workdir: Path, labels: dict, options: TrackOptions) -> ClipResult:
    """Track the analyzed clip in ``workdir`` and score it against its ``labels`` entry."""
    from ..personalize.feedforward import personalize
    from ..texture.persona_texture import TextureSource
    from ..video import load_analysis

    analysis = load_analysis(workdir)
    motion = track(workdir, personalize(workdir, texture=TextureSource.MODEL), options)
    return score_weights(
        name, TRACKER, analysis, np.asarray(motion.frames), list(motion.names), motion.weights, labels
    )


def score_peer(name: str, workdir: Path, labels: dict, peer: PeerWeights) -> ClipResult:
    """The peer's weights of the clip, scored as :func:`score_clip` scores FacePersona's; frames
    where the peer found no face hold its last weights, as the tracker holds its own."""
    from ..video import load_analysis

    analysis = load_analysis(workdir)
    names = ["jawOpen", "eyeBlinkLeft", "eyeBlinkRight"]
    weights = _held(peer.for_channels(clip_key(name), names))
    return score_weights(name, PEER_TRACKER, analysis, np.arange(len(weights)), names, weights, labels)


def _held(weights: np.ndarray) -> np.ndarray:
    """NaN rows replaced by the last finite row (0 before the first)."""
    out = np.array(weights, np.float64)
    last = np.zeros(out.shape[1])
    for row in out:
        if np.isfinite(row).all():
            last = row.copy()
        else:
            row[:] = last
    return out


def score_weights(
    name: str,
    tracker: str,
    analysis,
    frames: np.ndarray,
    names: list[str],
    weights: np.ndarray,
    labels: dict,
) -> ClipResult:
    """Figures of ``weights (T, K)`` at source ``frames (T,)`` against the clip's labels and the
    lip opening the front end saw (module docstring)."""
    rows = {int(f): i for i, f in enumerate(frames)}
    # Frames without a face are held in the motion; speech is scored on those with one.
    with_face = [int(p) for p in np.flatnonzero(analysis.found) if int(analysis.frame_indices[p]) in rows]
    opening = lip_opening(np.asarray(analysis.landmarks)[with_face])
    jaw_all = weights[:, names.index("jawOpen")]
    jaw = jaw_all[[rows[int(analysis.frame_indices[p])] for p in with_face]]
    lids = weights[:, [names.index("eyeBlinkLeft"), names.index("eyeBlinkRight")]]
    blink, worst_open = lids.min(axis=1), lids.max(axis=1)

    def at(frame_list: list[int], values: np.ndarray) -> np.ndarray:
        return np.array([values[rows[f]] for f in frame_list if f in rows])

    blinks, opens = at(labels.get("blink", []), blink), at(labels.get("open", []), worst_open)
    mouth_open = at(labels.get("mouth_open", []), jaw_all)
    mouth_closed = at(labels.get("mouth_closed", []), jaw_all)
    return ClipResult(
        clip=name,
        tracker=tracker,
        frames=len(jaw),
        jaw_r=float(np.corrcoef(jaw, opening)[0, 1]) if np.std(jaw) > 1e-9 else float("nan"),
        jaw_p95=float(np.percentile(jaw, 95)),
        blinks_caught=float(np.mean(blinks >= BLINK_ON)) if blinks.size else float("nan"),
        open_kept=float(np.mean(opens <= BLINK_OFF)) if opens.size else float("nan"),
        jaw_mouth_open=float(np.median(mouth_open)) if mouth_open.size else float("nan"),
        jaw_mouth_closed=float(np.median(mouth_closed)) if mouth_closed.size else float("nan"),
        blink_frames=int(blinks.size),
        open_frames=int(opens.size),
    )


def run(
    clips_dir: Path,
    labels_path: Path,
    work: Path,
    options: TrackOptions | None = None,
    peer: PeerWeights | None = None,
) -> list[ClipResult]:
    """Analyze (cached in ``work/<clip>``) and score every labelled clip found in ``clips_dir``
    (and the ``peer``'s weights of it)."""
    from ..video import analyze

    labels = load_labels(labels_path)
    results = []
    for name, entry in labels["clips"].items():
        matches = sorted(Path(clips_dir).glob(f"{name}.*"))
        if not matches:
            continue
        analyze(matches[0], Path(work) / name, select=16)
        results.append(score_clip(name, Path(work) / name, entry, options or TrackOptions()))
        if peer is not None and clip_key(name) in peer.items:  # a peer run before the clip was added
            results.append(score_peer(name, Path(work) / name, entry, peer))
    if not results:
        raise InputError(
            f"{clips_dir}: none of the labelled clips is there; see docs/real_clips.md to get them"
        )
    return results


def _figure(value: float) -> str:
    """Two decimals, or "-" where the clip has no such label."""
    return "-" if np.isnan(value) else f"{value:.2f}"


def format_table(results: list[ClipResult]) -> str:
    """One markdown row per clip."""
    lines = [
        "| clip | tracker | frames | jawOpen r vs lip gap | jawOpen p95 | blinks >= 0.7 | open eyes <= 0.2 "
        "| jawOpen mouth open / closed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r.clip} | {r.tracker} | {r.frames} | {r.jaw_r:.2f} | {r.jaw_p95:.2f} | {100 * r.blinks_caught:.0f} % of "
            f"{r.blink_frames} | {100 * r.open_kept:.0f} % of {r.open_frames} | "
            f"{_figure(r.jaw_mouth_open)} / {_figure(r.jaw_mouth_closed)} |"
        )
    return "\n".join(lines)


DESCRIPTION = (
    "jawOpen against the inner-lip opening, labelled blinks and open eyes, per clip "
    "(ml_backend/bench/real_clips.py)."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    parser.add_argument("--clips", type=Path, default=Path("out/real_clips"), help="folder with the clips")
    parser.add_argument(
        "--labels", type=Path, default=Path("docs/real_clip_labels.json"), help="the labels file"
    )
    parser.add_argument("--work", type=Path, default=Path("out/real_work"), help="analysis cache folder")
    add_peer_argument(parser)


def command(args: argparse.Namespace) -> int:
    results = run(args.clips, args.labels, args.work, peer=load_peer(args))
    print(f"{len(results)} real clips; {machine()}")
    print(format_table(results))
    return 0
