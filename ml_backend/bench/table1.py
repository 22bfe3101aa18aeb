"""``facepersona bench table1``: the paper's Table 1 (ablation) on a held-out synthetic set.

Each row is a checkpoint trained with the matching ``ABLATION_ROWS`` switches.  Every row is
evaluated on the same held-out identities (``SyntheticCorpus`` with a seed never used for
training, N frames each, all frames fed to ModelNet, TrackNet per frame):

* 3D error (mm): per frame, the reconstructed unposed face (eq. 1) against the ground-truth
  mesh after a rigid (rotation + translation, Kabsch) alignment on the skin vertices, mean
  per-vertex distance; "model" error: the personalized neutral and blendshapes against theirs
  (aligned by the neutral's transform).  Mean and SD over identities.
* NME (%): mean 68-landmark distance divided by the ground-truth landmarks' bounding-box size
  sqrt(w h) (AFLW2000-3D style).
* Photo error: mean per-pixel RGB l2 error inside the rendered face mask, 0-255 scale.
* Expression metric (Table 3): mean |w_pred - w_gt| over frames and blendshapes.

``--set FILE`` evaluates on a held-out set file instead (``ml_backend.train.heldout``: another
renderer's frames through the real front end, e.g. ``tools/make_heldout_set.py``'s Cycles renders).
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry.alignment import aligned_error_mm, rigid_align
from ..nets.config import ABLATION_ROWS
from ..train.heldout import HeldoutSet
from ..train.heldout import load as load_heldout

HELDOUT_SEED = 31337
"""Seed of the held-out set: distinct from TrainingConfig.seed and the parity seed."""
DEFAULT_IDENTITIES = 50
DEFAULT_FRAMES = 8
DEFAULT_ROOT = Path("out/table1")
MM_PER_M = 1000.0
PIXEL_SCALE = 255.0
PERCENT = 100.0
MIN_IMPROVEMENT = 0.20
"""The final row must beat the prior-only row's 3D error by at least this fraction."""
ROW_LABELS = {
    "A_prior": "Template prior (A)",
    "B_blendshapes": "A + shape corrections (B)",
    "C_albedo": "B + albedo corrections (C)",
    "D_parsing": "C + parsing loss (D)",
    "final": "D + gradient loss (final)",
}


def landmark_nme(pred: np.ndarray, truth: np.ndarray) -> float:
    """NME (%) of (68, 2) landmarks, normalised by sqrt(w h) of the ground truth's bounding box."""
    size = np.sqrt(np.prod(truth.max(0) - truth.min(0)))
    return float(np.linalg.norm(pred - truth, axis=1).mean() / max(size, 1e-6) * PERCENT)


@dataclass(frozen=True)
class RowResult:
    """Per-row metrics (mean and SD over identities for the 3D errors)."""

    frame_mm: float
    frame_mm_sd: float
    model_mm: float
    model_mm_sd: float
    nme: float
    photo: float
    expression: float
    frame_mm_per_identity: tuple[float, ...] = ()
    """Per-identity 3D frame errors, for the paired comparisons between rows."""


def paired_change(upper: RowResult, lower: RowResult) -> tuple[float, float] | None:
    """Mean and standard error (mm) of the per-identity change in 3D frame error from ``upper`` to
    ``lower`` (the same held-out identities), or None without per-identity errors."""
    a, b = np.asarray(upper.frame_mm_per_identity), np.asarray(lower.frame_mm_per_identity)
    if a.size < 2 or a.shape != b.shape:
        return None
    diff = b - a
    return float(diff.mean()), float(diff.std(ddof=1) / np.sqrt(diff.size))


@dataclass(frozen=True)
class EvalSample:
    """One held-out identity as Table 1 reads it (P: the nets' input side).

    images (N, P, P, 3) float32 in [0, 1]; landmarks468 (N, 468, 2) and landmarks68 (N, 68, 2)
    crop px at P; weights (N, K) true; vertices (N, V, 3) m true unposed frames; neutral (V, 3)
    and blendshapes (K, V, 3) m the true personalized model.
    """

    images: np.ndarray
    landmarks468: np.ndarray
    landmarks68: np.ndarray
    weights: np.ndarray
    vertices: np.ndarray
    neutral: np.ndarray
    blendshapes: np.ndarray


def corpus_samples(template, config, identities: int, frames: int, seed: int) -> Iterator[EvalSample]:
    """The synthetic held-out identities (``SyntheticCorpus`` at ``seed``, our renderer)."""
    from ..train.corpus import SyntheticCorpus

    if seed == config.seed:
        raise InputError(
            f"bench table1: seed {seed} is the training seed; evaluate on another (held-out) seed"
        )
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=seed, frames=frames)
    return (_corpus_sample(corpus[index]) for index in range(identities))


def _corpus_sample(s) -> EvalSample:
    identity = s.identity
    return EvalSample(
        s.images, s.landmarks468, s.landmarks68, s.weights, s.vertices, identity.neutral, identity.blendshapes
    )


def heldout_samples(heldout: HeldoutSet, image_px: int) -> Iterator[EvalSample]:
    """A held-out set file's identities at the nets' input size (crops resized as at run time)."""
    from ..runtime.nets import prepare_images

    scale = image_px / heldout.crops.shape[2]
    for i in range(heldout.identities):
        yield EvalSample(
            prepare_images(heldout.crops[i], image_px).transpose(0, 2, 3, 1),
            heldout.landmarks468[i] * scale,
            heldout.landmarks68[i] * scale,
            heldout.weights[i],
            heldout.vertices[i],
            heldout.neutral[i],
            heldout.blendshapes[i],
        )


def evaluate_checkpoint(
    checkpoint: Path,
    identities: int,
    frames: int,
    seed: int,
    heldout: HeldoutSet | None = None,
    calibration: Path | None = None,
) -> RowResult:
    """All Table 1 metrics of one checkpoint on the held-out set: the synthetic one at ``seed``
    (``identities`` x ``frames``), or ``heldout`` (all of it).  With a set's FaceMesh landmarks
    the landmark lift is corrected by a calibration, as ``personalize`` does: ``calibration``
    (``tools/calibrate_facemesh_lift.py`` run for these nets), else the shipped one."""
    import torch

    from ..geometry.lift_calibration import load as load_calibration
    from ..template import SKIN, load
    from ..train.compose import corrected_blendshapes, personal_neutral
    from ..train.loop import load_joint_model

    template = load()
    config, joint = load_joint_model(checkpoint, template)
    face = joint.face
    if heldout is None:
        samples = corpus_samples(template, config, identities, frames, seed)
    else:
        if heldout.template_id != template.template_id:
            raise InputError(
                f"bench table1: the held-out set was made on template {heldout.template_id!r}, this "
                f"FacePersona ships {template.template_id!r}; regenerate it with tools/make_heldout_set.py"
            )
        samples = heldout_samples(heldout, config.dims.image_px)
    if heldout is not None and heldout.landmark_source == "facemesh" and config.dims.landmark_lift:
        joint.lift_calibration = load_calibration() if calibration is None else load_calibration(calibration)
    skin = template.vertex_part == SKIN
    frame_err, model_err, nme, photo, expression = [], [], [], [], []
    for sample in samples:
        count = len(sample.images)
        images = torch.from_numpy(np.ascontiguousarray(sample.images)).permute(0, 3, 1, 2).unsqueeze(0)
        with torch.no_grad():
            rec = joint.reconstruct(
                images.contiguous().float(), landmarks468=torch.from_numpy(sample.landmarks468).float()[None]
            )
        shapes = rec.shapes.numpy()
        frame_err.append(
            np.mean([aligned_error_mm(shapes[f], sample.vertices[f], skin) for f in range(count)])
        )
        neutral = personal_neutral(rec.model, face)[0].numpy()
        blend = corrected_blendshapes(rec.model, face)[0].numpy() + (neutral - template.neutral)
        rotation, shift = rigid_align(neutral[skin], sample.neutral[skin])
        errors = [np.linalg.norm(neutral[skin] @ rotation.T + shift - sample.neutral[skin], axis=1).mean()]
        for k in range(template.num_blendshapes):
            moved = blend[k][skin] @ rotation.T + shift
            errors.append(np.linalg.norm(moved - sample.blendshapes[k][skin], axis=1).mean())
        model_err.append(float(np.mean(errors)) * MM_PER_M)
        lm = rec.render.landmarks68.numpy()
        nme.append(np.mean([landmark_nme(lm[f], sample.landmarks68[f]) for f in range(count)]))
        mask = rec.render.mask.numpy()[:, 0] > 0
        diff = np.linalg.norm(rec.render.image.numpy().transpose(0, 2, 3, 1) - sample.images, axis=-1)
        photo.append(float(diff[mask].mean() * PIXEL_SCALE) if mask.any() else float("nan"))
        expression.append(float(np.abs(rec.track.weights.numpy() - sample.weights).mean()))
    return RowResult(
        frame_mm=float(np.mean(frame_err)),
        frame_mm_sd=float(np.std(frame_err)),
        model_mm=float(np.mean(model_err)),
        model_mm_sd=float(np.std(model_err)),
        nme=float(np.mean(nme)),
        photo=float(np.nanmean(photo)),
        expression=float(np.mean(expression)),
        frame_mm_per_identity=tuple(float(e) for e in frame_err),
    )


def format_table(results: dict[str, RowResult | None]) -> str:
    """The table, one line per row (rows without a checkpoint say so), plus the two checks."""
    header = (
        f"{'Method':<28} {'3D frame mm':>12} {'SD':>6} {'3D model mm':>12} {'SD':>6} "
        f"{'NME %':>7} {'Photo':>7} {'Expr':>7}"
    )
    lines = [header, "-" * len(header)]
    for row, label in ROW_LABELS.items():
        r = results.get(row)
        if r is None:
            lines.append(f"{label:<28} (no checkpoint: train it with --ablation {row})")
            continue
        lines.append(
            f"{label:<28} {r.frame_mm:12.3f} {r.frame_mm_sd:6.3f} {r.model_mm:12.3f} {r.model_mm_sd:6.3f} "
            f"{r.nme:7.3f} {r.photo:7.2f} {r.expression:7.4f}"
        )
    present = [(row, r) for row, r in results.items() if r is not None]
    for (upper, ra), (lower, rb) in itertools.pairwise(present):
        change = paired_change(ra, rb)
        if change is not None:
            lines.append(
                f"3D frame error {lower} vs {upper}: {change[0]:+.3f} +- {change[1]:.3f} mm "
                "(paired mean +- standard error over identities)"
            )
    lines.extend(check_lines(results))
    return "\n".join(lines)


def check_lines(results: dict[str, RowResult | None]) -> list[str]:
    """The acceptance checks on the 3D frame error."""
    out = []
    prior, final = results.get("A_prior"), results.get("final")
    if prior is not None and final is not None:
        gain = 1.0 - final.frame_mm / prior.frame_mm
        verdict = "PASS" if gain >= MIN_IMPROVEMENT else "FAIL"
        change = f"{gain * PERCENT:+.1f}% better" if gain >= 0 else f"{-gain * PERCENT:.1f}% worse"
        out.append(f"final vs prior 3D error: {change} (need >= {MIN_IMPROVEMENT:.0%} better): {verdict}")
    present = [(row, r) for row, r in results.items() if r is not None]
    worse = [b for (_, ra), (b, rb) in itertools.pairwise(present) if rb.frame_mm > ra.frame_mm]
    if len(present) > 1:
        out.append(
            "monotone rows: PASS" if not worse else f"monotone rows: FAIL (worse than the row above: {worse})"
        )
    return out


ROW_CALIBRATION_NAME = "facemesh_lift.npz"
"""A FaceMesh lift calibration measured for a row's nets, beside its checkpoint
(``tools/calibrate_table1_rows.sh``); read for FaceMesh sets unless ``--calibration`` says another."""


def configure(table: argparse.ArgumentParser) -> None:
    """The ``bench table1`` options."""
    table.add_argument(
        "--root", type=Path, default=DEFAULT_ROOT, help="folder with one <row>/checkpoint per row"
    )
    table.add_argument(
        "--row",
        action="append",
        default=[],
        metavar="ROW=CHECKPOINT",
        help="a row's checkpoint (overrides --root)",
    )
    table.add_argument("--identities", type=int, default=DEFAULT_IDENTITIES)
    table.add_argument("--frames", type=int, default=DEFAULT_FRAMES)
    table.add_argument("--seed", type=int, default=HELDOUT_SEED, help="held-out seed (never a training seed)")
    table.add_argument(
        "--set",
        type=Path,
        default=None,
        metavar="HELDOUT.npz",
        help="evaluate on this held-out set file (another renderer's frames, tools/make_heldout_set.py) "
        "instead of the synthetic one; --identities, --frames and --seed are then ignored",
    )
    table.add_argument(
        "--calibration",
        action="append",
        default=[],
        metavar="ROW=CALIBRATION.npz",
        help="with a FaceMesh --set: that row's FaceMesh lift calibration, measured for its nets by "
        "tools/calibrate_facemesh_lift.py (default: facemesh_lift.npz beside the row's checkpoint, "
        "tools/calibrate_table1_rows.sh; else the shipped one, measured for the shipped nets)",
    )


def _row_paths(items: list[str], option: str, value: str) -> dict[str, Path]:
    """``ROW=PATH`` options -> {row: path}, naming the rows when one is unknown."""
    paths = {}
    for item in items:
        row, _, path = item.partition("=")
        if row not in ABLATION_ROWS or not path:
            raise InputError(
                f"bench table1: {option} must be ROW={value} with ROW in {sorted(ABLATION_ROWS)}"
            )
        paths[row] = Path(path)
    return paths


def command(args: argparse.Namespace) -> int:
    """Evaluate every available row and print the table."""
    from ..train.loop import CHECKPOINT_NAME

    if args.identities < 1 or args.frames < 1:
        raise InputError("bench table1: --identities and --frames must be at least 1")
    paths = {row: args.root / row / CHECKPOINT_NAME for row in ABLATION_ROWS}
    paths.update(_row_paths(args.row, "--row", "CHECKPOINT"))
    given = _row_paths(args.calibration, "--calibration", "CALIBRATION.npz")
    heldout = load_heldout(args.set) if args.set is not None else None
    facemesh = heldout is not None and heldout.landmark_source == "facemesh"
    if given and not facemesh:
        raise InputError(
            "bench table1: --calibration corrects FaceMesh landmarks; give a held-out set with FaceMesh "
            "landmarks (--set, tools/make_heldout_set.py) or drop --calibration"
        )
    calibrations = {}
    if facemesh:
        found = ((row, path.parent / ROW_CALIBRATION_NAME) for row, path in paths.items())
        calibrations = {row: file for row, file in found if file.is_file()}
        calibrations.update(given)
    results: dict[str, RowResult | None] = {}
    for row, path in paths.items():
        results[row] = (
            evaluate_checkpoint(path, args.identities, args.frames, args.seed, heldout, calibrations.get(row))
            if path.exists()
            else None
        )
    if heldout is None:
        print(
            f"held-out synthetic set: seed {args.seed}, {args.identities} identities x {args.frames} frames"
        )
    else:
        print(f"held-out set {args.set}: {heldout.describe()}")
    if facemesh:
        read = [f"{row} {calibrations.get(row, 'shipped')}" for row in paths if results[row] is not None]
        print("FaceMesh lift calibration per row: " + ", ".join(read))
    print(format_table(results))
    if not math.isfinite(sum(r.frame_mm for r in results.values() if r is not None) or 0.0):
        return 1
    return 0
