"""Calibrate the landmark lift for FaceMesh's landmarks on Blender renders of synthetic identities.

Why: in training the lift (``ml_backend.geometry.landmark_lift``) sees exact landmarks; at run time it
sees FaceMesh's, whose error against the true vertices (3-4 % of the eye distance) is larger
than the identity differences it should recover.  Lifted raw, FaceMesh landmarks made the
sample's neutral worse (2.2 -> 4.0 mm).  Most of that error is the same for every face (its
correlation between identities is ~0.7), so it can be measured and removed.

For each calibration identity (corpus generator, seeds from :data:`FIRST_SEED`, never used
elsewhere) this renders FRAMES random head poses and sparse expressions with Blender Workbench
(``tools/render_frames.py``), runs the real front end (``facepersona analyze``: BlazeFace,
FaceMesh, frame selection) and lifts the selected frames with the shipped TrackNet, as
``personalize`` does (``--models``: another nets folder's TrackNet; recalibrate whenever the
shipped nets change).  The calibration is ``offset = gain * (lift - bias)``, measured per number
of frames lifted (:data:`FRAME_COUNTS`; random subsets of each identity's selected frames): the
lift of few frames is noisier, so it wants a smaller gain.  ``bias (468, 3)`` is the mean of
(lift - true offset) over the identities and ``gain`` the value in [0, 1] with the lowest
leave-one-out neutral error (each identity corrected with the others' bias).  The table printed
shows that error per frame count and gain; with gain 0 the lift is switched off for FaceMesh.

The gains written are those times ``--renderer-shrink`` (default :data:`RENDERER_SHRINK`, 1).

Writes ``ml_backend/assets/facemesh_lift.npz`` (read by ``ml_backend.geometry.lift_calibration``).

Usage: ``python tools/calibrate_facemesh_lift.py [--identities 12] [--frames 24] [--out PATH]
[--models DIR] [--engine cycles] [--check CALIBRATION] [--renders DIR]``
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


FRAME_COUNTS = (2, 4, 8, 16)
"""Frame counts the bias and gain are measured at (16 = :data:`SELECT`, every selected frame)."""
SUBSETS = 3
"""Random frame subsets per identity for each count below :data:`SELECT`."""


def render_identity(
    seed: int, frames: int, work: Path, nets, engine: str = "workbench", renders: Path | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render and analyze one identity; returns the selected frames' net inputs (F, 3, P, P),
    their crop landmarks (F, 468, 2) and the true neutral (V, 3) m.  With ``renders`` the front
    end's output is kept there and reused (it does not depend on the nets being calibrated)."""
    from ml_backend.runtime.nets import prepare_images

    template, identity, albedo = person(seed)
    cached = None if renders is None else renders / f"identity_{seed}_{engine}_{frames}.npz"
    if cached is not None and cached.is_file():
        with np.load(cached, allow_pickle=False) as data:
            crops, landmarks = data["crops"], data["landmarks"]
    else:
        crops, landmarks = _front_end(seed, frames, work, engine, (template, identity, albedo))
        if cached is not None:
            cached.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(cached, crops=crops, landmarks=landmarks)
    return prepare_images(crops, nets.info.image_px), landmarks, identity.neutral


def _front_end(seed: int, frames: int, work: Path, engine: str, face) -> tuple[np.ndarray, np.ndarray]:
    """Crops (F, 224, 224, 3) uint8 and crop landmarks (F, 468, 2) of the selected frames of
    ``face`` (:func:`person`'s template, identity and albedo for ``seed``)."""
    from ml_backend.personalize.feedforward import usable_positions
    from ml_backend.video import analyze, load_analysis

    template, identity, albedo = face
    weights, rotation = random_takes(
        np.random.default_rng(seed + 1), frames, (PITCH_DEG, ROLL_DEG, YAW_DEG), NEUTRAL_FRACTION
    )
    video = work / "calibration.mp4"
    render_video(template, identity, albedo, weights, rotation, video, work, engine)
    analyze(video, work / "analysis", select=SELECT)
    analysis = load_analysis(work / "analysis")
    used = usable_positions(analysis, None)
    return np.asarray(analysis.crops[used]), np.asarray(analysis.crop_landmarks[used], np.float32)


def subset_lifts(
    template, nets, images: np.ndarray, landmarks: np.ndarray, seed: int
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per count in :data:`FRAME_COUNTS`: raw lifts (S, 468, 3) of random frame subsets and
    ModelNet's own Delta_0^S of the same subsets at the vertices (S, V, 3), m (all frames once
    for the counts the identity has no fewer frames than)."""
    from ml_backend.model.uvmap import sample_uv_map
    from ml_backend.personalize.feedforward import raw_lift_offsets

    rng = np.random.default_rng(seed + 2)
    out = {}
    for count in FRAME_COUNTS:
        if count >= len(images):
            subsets = [np.arange(len(images))]
        else:
            subsets = [np.sort(rng.choice(len(images), count, replace=False)) for _ in range(SUBSETS)]
        lifts = [raw_lift_offsets(template, nets, images[s], landmarks[s]) for s in subsets]
        own = [
            sample_uv_map(nets.decode(nets.encode_mean(images[s])).shape_identity, template.uv)
            for s in subsets
        ]
        out[count] = (np.stack(lifts), np.stack(own))
    return out


def neutral_error_mm(
    template, offsets: np.ndarray, truth_neutral: np.ndarray, spread: np.ndarray, own: np.ndarray
) -> float:
    """Neutral error (mm) of the template + ModelNet's own Delta_0^S ``own (V, 3)`` + the spread
    lift ``offsets (468, 3)``."""
    from ml_backend.geometry.alignment import aligned_error_mm
    from ml_backend.geometry.landmark_lift import lift_to_uv
    from ml_backend.model.uvmap import sample_uv_map
    from ml_backend.template import SKIN

    dense = sample_uv_map(lift_to_uv(offsets, spread).transpose(1, 2, 0), template.uv)
    return aligned_error_mm(template.neutral + own + dense, truth_neutral, template.vertex_part == SKIN)


def mean_error(
    template, lifted, truth: np.ndarray, spread: np.ndarray, correct, with_own: bool = True
) -> float:
    """Mean neutral error (mm) over an identity's subsets (``lifted``: :func:`subset_lifts`'s pair)
    of ModelNet's Delta_0^S (unless ``with_own`` is False) + ``correct(lift)``."""
    lifts, own = lifted
    return float(
        np.mean(
            [
                neutral_error_mm(template, correct(lift), truth, spread, o if with_own else np.zeros_like(o))
                for lift, o in zip(lifts, own, strict=True)
            ]
        )
    )


def check(
    calibration,
    template,
    seeds: list[int],
    lifts: list[dict],
    selected: list[int],
    neutrals: np.ndarray,
    spread,
    args,
) -> int:
    """Print the neutral error of the template, the nets without and with the calibrated lift on
    ``seeds``, per frame count (``lifts``: per identity, :func:`subset_lifts` of its ``selected``
    frames; ``neutrals (I, V, 3)`` true)."""
    print(
        f"{args.check} on {len(seeds)} new identities (seeds {seeds[0]}-{seeds[-1]}) x {args.frames} frames, "
        f"{args.engine} renders; neutral error mm (skin, rigid alignment):"
    )
    print(f"  {'frames':>6} {'template':>9} {'no lift':>9} {'raw lift':>9} {'calibrated':>11}")
    for count in FRAME_COUNTS:
        rows = {"template": [], "no lift": [], "raw": [], "calibrated": []}
        for per_identity, available, truth in zip(lifts, selected, neutrals, strict=True):
            lifted = per_identity[count]
            n = min(count, available)
            rows["template"].append(
                mean_error(template, lifted, truth, spread, np.zeros_like, with_own=False)
            )
            rows["no lift"].append(mean_error(template, lifted, truth, spread, np.zeros_like))
            rows["raw"].append(mean_error(template, lifted, truth, spread, lambda x: x))
            rows["calibrated"].append(
                mean_error(template, lifted, truth, spread, lambda x, n=n: calibration.apply(x, n))
            )
        print(f"  {count:>6} " + " ".join(f"{np.mean(v):>9.3f}" for v in rows.values()))
    return 0


RENDERER_SHRINK = 1.0
"""Factor on the leave-one-out gains.  0.4 makes the neutral better on another renderer's faces
(Cycles set 1.008x -> 0.958x the template's error, the sample 2.57 -> 2.13 mm) but the
tracked blinks read lower on the shrunk personas (Katie Hill's labelled blinks reaching 0.7
56 -> 22 %, also with the response refitted; docs/experiments.md, 2026-12-21)."""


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
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "ml_backend" / "assets" / "facemesh_lift.npz")
    parser.add_argument(
        "--renderer-shrink",
        type=float,
        default=RENDERER_SHRINK,
        help=f"factor on the chosen gains (default {RENDERER_SHRINK}; 1: the calibration renders' own)",
    )
    parser.add_argument(
        "--renders",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep each identity's front-end output here and reuse it (recalibrating other nets skips the renders)",
    )
    args = parser.parse_args(argv)
    if args.identities < (1 if args.check else 3):
        raise SystemExit("--identities must be at least 3 (the gain is chosen leave-one-out)")
    from ml_backend.formats.nets_info import read_info
    from ml_backend.geometry.landmark_lift import uv_spread_matrix
    from ml_backend.geometry.lift_calibration import LiftCalibration, save
    from ml_backend.geometry.lift_calibration import load as load_calibration
    from ml_backend.runtime.nets import MODELS_DIR, FaceNets
    from ml_backend.template import load

    models = args.models or MODELS_DIR
    nets = FaceNets(models)
    template = load()
    spread = uv_spread_matrix(template.uv[template.landmarks468], template.masks.shape[-1])
    first = CHECK_SEED if args.check else FIRST_SEED
    seeds = [first + i for i in range(args.identities)]
    lifts, neutrals, selected = [], [], []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            images, landmarks, neutral = render_identity(
                seed, args.frames, Path(tmp), nets, args.engine, args.renders
            )
        lifts.append(subset_lifts(template, nets, images, landmarks, seed))
        neutrals.append(neutral)
        selected.append(len(images))
        print(f"identity {seed}: rendered, {len(images)} frames selected and lifted", flush=True)
    neutral_all = np.stack(neutrals)
    if args.check:
        return check(
            load_calibration(args.check), template, seeds, lifts, selected, neutral_all, spread, args
        )
    idx = template.landmarks468
    truth = (neutral_all - template.neutral[None])[:, idx]  # (I, 468, 3)
    counts = [c for c in FRAME_COUNTS if c <= min(selected)]
    # ModelNet's identity-independent Delta_0^S at the landmarks, from every identity's full lift.
    own_at_landmarks = np.stack([per[counts[-1]][1].mean(0)[idx] for per in lifts])  # (I, 468, 3)
    biases, gains, lines = [], [], []
    print(
        f"held-out neutral error (mm, skin, leave-one-out over {len(seeds)} identities x {args.frames} frames; "
        "'nets': ModelNet's Delta_0^S with the raw lift; gains: with the calibrated lift):"
    )
    print(f"  {'frames':>6} {'template':>9} {'nets':>9} " + " ".join(f"{g:>5.1f}" for g in GAINS))
    for count in counts:
        errors = np.stack([per[count][0] - truth[i][None] for i, per in enumerate(lifts)])  # (I, S, 468, 3)
        table = {g: [] for g in GAINS}
        template_err, raw = [], []
        for i, per in enumerate(lifts):
            others = np.delete(errors, i, axis=0).mean((0, 1))
            own_mean = np.delete(own_at_landmarks, i, axis=0).mean(0)
            template_err.append(
                mean_error(template, per[count], neutral_all[i], spread, np.zeros_like, with_own=False)
            )
            raw.append(mean_error(template, per[count], neutral_all[i], spread, lambda x: x))
            for gain in GAINS:
                table[gain].append(
                    mean_error(
                        template,
                        per[count],
                        neutral_all[i],
                        spread,
                        lambda x, g=gain, o=others, m=own_mean: g * (x - o) - m,
                    )
                )
        best = min(GAINS, key=lambda g: float(np.mean(table[g])))
        biases.append(errors.mean((0, 1)))
        gains.append(float(best))
        cells = " ".join(f"{np.mean(table[g]):5.2f}" for g in GAINS)
        print(f"  {count:>6} {np.mean(template_err):9.3f} {np.mean(raw):9.3f} {cells}  best gain {best:.1f}")
        lines.append(
            f"{count} frames: {np.mean(template_err):.3f} -> {np.mean(table[best]):.3f} mm (gain {best:.1f})"
        )
    nets_text = read_info(models).describe().replace(f"{REPO_ROOT}/", "")  # no machine paths in the asset
    calibration = LiftCalibration(
        frames=np.array(counts),
        bias_m=np.stack(biases).astype(np.float32),
        gains=np.array(gains) * args.renderer_shrink,
        modelnet_mean_m=own_at_landmarks.mean(0).astype(np.float32),
        template_id=template.template_id,
        note=(
            f"{len(seeds)} {args.engine}-rendered identities (seeds {seeds[0]}-{seeds[-1]}) x {args.frames} frames, "
            f"{nets_text}; leave-one-out neutral error, template -> calibrated lift: "
            + "; ".join(lines)
            + f"; gains x {args.renderer_shrink:g} for other renderers' faces"
        ),
    )
    save(calibration, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
