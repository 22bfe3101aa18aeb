"""Calibrate the landmark lift for FaceMesh's landmarks on Blender renders of synthetic identities.

Why: in training the lift (``ml_backend.landmark_lift``) sees exact landmarks; at run time it
sees FaceMesh's, whose error against the true vertices (3-4 % of the eye distance) is larger
than the identity differences it should recover.  Lifted raw, FaceMesh landmarks made the
sample's neutral worse (2.2 -> 4.0 mm).  Most of that error is the same for every face (its
correlation between identities is ~0.7), so it can be measured and removed.

For each calibration identity (corpus generator, seeds from :data:`FIRST_SEED`, never used
elsewhere) this renders FRAMES random head poses and sparse expressions with Blender Workbench
(``tools/render_frames.py``), runs the real front end (``facepersona analyze``: BlazeFace,
FaceMesh, frame selection) and lifts the selected frames with the shipped TrackNet, as
``personalize`` does (``--models``: another nets folder's TrackNet; recalibrate whenever the
shipped nets change).  The calibration is ``offset = gain * (lift - bias)``: ``bias (468, 3)``
is the mean of (lift - true offset) over the identities and ``gain`` the value in [0, 1] with
the lowest leave-one-out neutral error (each identity corrected with the others' bias).  The
table printed shows that error per identity; with gain 0 the lift is switched off for FaceMesh.

Writes ``ml_backend/assets/facemesh_lift_v1.npz`` (read by ``ml_backend.lift_calibration``).

Usage: ``python tools/calibrate_facemesh_lift.py [--identities 12] [--frames 24] [--out PATH]
[--models DIR] [--engine cycles] [--check CALIBRATION]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_sample_video import person, random_takes, render_video  # noqa: E402  (beside this script)

FIRST_SEED = 9000
"""Calibration identities use seeds FIRST_SEED, FIRST_SEED + 1, ... (not the sample's 2026, the
corpus's, Table 1's 31337 or the probes' 4242)."""
YAW_DEG, PITCH_DEG, ROLL_DEG = 35.0, 15.0, 8.0
"""Uniform head-pose ranges of the calibration frames: a turning head, as an artist films."""
NEUTRAL_FRACTION = 0.5
"""Share of frames with no expression (the rest: the corpus's sparse expressions)."""
CHECK_SEED = 9500
"""``--check`` identities start here (not calibration seeds)."""
GAINS = tuple(np.round(np.linspace(0.0, 1.0, 11), 2))
SELECT = 16
"""Frames ``analyze`` selects per identity (the demo's SELECT_FRAMES)."""


def render_identity(
    seed: int, frames: int, work: Path, models: Path, engine: str = "workbench"
) -> tuple[np.ndarray, np.ndarray]:
    """Render, analyze and lift one identity; returns its raw lift (468, 3) m and its true
    neutral (V, 3) m."""
    from ml_backend.personalize import raw_lift_offsets, usable_positions
    from ml_backend.runtime.nets import FaceNets, prepare_images
    from ml_backend.video import analyze, load_analysis

    template, identity, albedo = person(seed)
    weights, rotation = random_takes(
        np.random.default_rng(seed + 1), frames, (PITCH_DEG, ROLL_DEG, YAW_DEG), NEUTRAL_FRACTION
    )
    video = work / "calibration.mp4"
    render_video(template, identity, albedo, weights, rotation, video, work, engine)
    analyze(video, work / "analysis", select=SELECT)
    analysis = load_analysis(work / "analysis")
    positions_used = usable_positions(analysis, None)
    nets = FaceNets(models)
    images = prepare_images(np.asarray(analysis.crops[positions_used]), nets.info.image_px)
    lift = raw_lift_offsets(template, nets, images, np.asarray(analysis.crop_landmarks[positions_used]))
    return lift, identity.neutral


def neutral_error_mm(template, offsets: np.ndarray, truth_neutral: np.ndarray, spread: np.ndarray) -> float:
    from ml_backend.landmark_lift import lift_to_uv
    from ml_backend.template import SKIN
    from ml_backend.train.table1 import aligned_error_mm
    from ml_backend.uvmap import sample_uv_map

    dense = sample_uv_map(lift_to_uv(offsets, spread).transpose(1, 2, 0), template.uv)
    return aligned_error_mm(template.neutral + dense, truth_neutral, template.vertex_part == SKIN)


def check(
    calibration, template, seeds: list[int], lifts: np.ndarray, neutrals: np.ndarray, spread: np.ndarray, args
) -> int:
    """Print the neutral error of the template, the raw lift and the calibrated lift on ``seeds``
    (``lifts (I, 468, 3)`` raw, ``neutrals (I, V, 3)`` the identities' true neutrals)."""
    rows: dict[str, list[float]] = {"template": [], "raw lift": [], "calibrated lift": []}
    for lift, truth in zip(lifts, neutrals, strict=True):
        rows["template"].append(neutral_error_mm(template, np.zeros_like(lift), truth, spread))
        rows["raw lift"].append(neutral_error_mm(template, lift, truth, spread))
        rows["calibrated lift"].append(neutral_error_mm(template, calibration.apply(lift), truth, spread))
    print(
        f"{args.check} on {len(seeds)} new identities (seeds {seeds[0]}-{seeds[-1]}) x {args.frames} frames, "
        f"{args.engine} renders; neutral error mm (skin, rigid alignment):"
    )
    for name, values in rows.items():
        print(f"  {name:<16} {np.mean(values):.3f} (SD {np.std(values):.3f})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--identities", type=int, default=12)
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--models", type=Path, default=None, help="nets folder (default: the shipped nets)")
    parser.add_argument("--engine", choices=("workbench", "cycles"), default="workbench", help="renderer")
    parser.add_argument(
        "--check",
        type=Path,
        metavar="CALIBRATION",
        help="do not calibrate: measure this calibration file on new identities (seeds from "
        f"{CHECK_SEED}), e.g. rendered with --engine cycles",
    )
    parser.add_argument(
        "--out", type=Path, default=REPO_ROOT / "ml_backend" / "assets" / "facemesh_lift_v1.npz"
    )
    args = parser.parse_args(argv)
    if args.identities < (1 if args.check else 3):
        raise SystemExit("--identities must be at least 3 (the gain is chosen leave-one-out)")
    from ml_backend.landmark_lift import uv_spread_matrix
    from ml_backend.lift_calibration import LiftCalibration, save
    from ml_backend.lift_calibration import load as load_calibration
    from ml_backend.runtime.nets import MODELS_DIR, read_info
    from ml_backend.template import load

    models = args.models or MODELS_DIR
    template = load()
    spread = uv_spread_matrix(template.uv[template.landmarks468], template.masks.shape[-1])
    first = CHECK_SEED if args.check else FIRST_SEED
    seeds = [first + i for i in range(args.identities)]
    lifts, neutrals = [], []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            lift, neutral = render_identity(seed, args.frames, Path(tmp), models, args.engine)
        lifts.append(lift)
        neutrals.append(neutral)
        print(f"identity {seed}: rendered and lifted", flush=True)
    lift_all, neutral_all = np.stack(lifts), np.stack(neutrals)
    if args.check:
        return check(load_calibration(args.check), template, seeds, lift_all, neutral_all, spread, args)
    idx = template.landmarks468
    errors = lift_all - (neutral_all - template.neutral[None])[:, idx]
    table = {g: [] for g in GAINS}
    template_err, raw = [], []
    for i, truth in enumerate(neutral_all):
        others = np.delete(errors, i, axis=0).mean(0)
        template_err.append(neutral_error_mm(template, np.zeros_like(lift_all[i]), truth, spread))
        raw.append(neutral_error_mm(template, lift_all[i], truth, spread))
        for gain in GAINS:
            table[gain].append(neutral_error_mm(template, gain * (lift_all[i] - others), truth, spread))
    best = min(GAINS, key=lambda g: float(np.mean(table[g])))
    print(
        f"held-out neutral error (mm, skin, leave-one-out over {len(seeds)} identities x {args.frames} frames):"
    )
    print(f"  template {np.mean(template_err):.3f}; raw lift {np.mean(raw):.3f}")
    for gain in GAINS:
        mark = "  <- chosen" if gain == best else ""
        print(f"  gain {gain:.1f}: {np.mean(table[gain]):.3f} (SD {np.std(table[gain]):.3f}){mark}")
    calibration = LiftCalibration(
        bias_m=errors.mean(0).astype(np.float32),
        gain=float(best),
        template_id=template.template_id,
        note=(
            f"{len(seeds)} {args.engine}-rendered identities (seeds {seeds[0]}-{seeds[-1]}) x {args.frames} frames, "
            f"{read_info(models).describe()}; leave-one-out neutral error {np.mean(template_err):.3f} mm (template) -> "
            f"{np.mean(table[best]):.3f} mm (gain {best:.1f}); raw lift {np.mean(raw):.3f} mm"
        ),
    )
    save(calibration, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
