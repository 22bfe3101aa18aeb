"""Write a held-out set from Blender renders (``ml_backend.train.heldout``) for ``bench table1 --set``.

Table 1's default held-out set is drawn by the renderer the nets trained on.  This renders new
synthetic identities (corpus generator, seeds from :data:`FIRST_SEED`: never used by training,
Table 1, the probes or the lift calibration) with Blender -- Workbench or Cycles, through
``tools/render_frames.py`` -- in random head poses with the corpus's sparse expressions, runs
the real front end on the video (``facepersona analyze``: BlazeFace, FaceMesh, cropping) and
keeps, per frame, the front end's crop and landmarks with the ground truth: the expression
weights, the unposed mesh, the true iBUG-68 points projected into the crop, and the identity's
neutral and blendshapes.

``--landmarks truth`` stores the projected true vertices instead of FaceMesh's 468 landmarks
(the nets' landmark input then has no detector error).  Every run prints how far FaceMesh's
landmarks lie from the projected truth, in % of the eye distance: a check that the camera model
here matches the render.

Usage: ``python tools/make_heldout_set.py OUT.npz [--identities 16] [--frames 8]
[--engine workbench|cycles] [--landmarks facemesh|truth] [--other-out OTHER.npz]``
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

from make_sample_video import SIZE_PX, person, random_takes, render_video  # noqa: E402  (beside this script)
from render_frames import DISTANCE_M, LENS_MM  # noqa: E402

FIRST_SEED = 9800
"""Held-out identities use seeds FIRST_SEED, FIRST_SEED + 1, ... (calibration: 9000+, its
checks 9500+, the sample 2026, Table 1 31337, the probes 4242, training 20200823)."""
YAW_DEG, PITCH_DEG, ROLL_DEG = 35.0, 15.0, 8.0
"""Uniform head-pose ranges: where the front end finds every face (40 degrees yaw was 60 of 60)."""
SENSOR_WIDTH_MM = 36.0
"""Blender's default camera sensor width (``render_frames`` does not change it)."""
EYE_OUTER = (33, 263)
"""MediaPipe landmarks of the outer eye corners (subject's right, left): the distance unit."""


def project_render(vertices: np.ndarray, rotation: np.ndarray, size: int) -> np.ndarray:
    """Pixels (V, 2) of unposed vertices (V, 3) m in a ``render_frames`` frame of ``size`` px."""
    from ml_backend.formats.motion import euler_xyz_to_matrix
    from ml_backend.model.camera import blender_to_camera, intrinsics, project

    posed = vertices @ euler_xyz_to_matrix(rotation).T
    focal = LENS_MM / SENSOR_WIDTH_MM * size
    return project(blender_to_camera(posed, DISTANCE_M), intrinsics(size, focal_px=focal))


def render_identity(seed: int, frames: int, engine: str, work: Path) -> dict[str, np.ndarray] | None:
    """One identity's arrays (the held-out set's, without the identity axis), or None when the
    front end missed a frame."""
    from ml_backend.video import analyze, load_analysis
    from ml_backend.video.crops import transform_points

    template, identity, albedo = person(seed)
    weights, rotation = random_takes(np.random.default_rng(seed + 1), frames, (PITCH_DEG, ROLL_DEG, YAW_DEG))
    video = work / "heldout.mp4"
    vertices = render_video(template, identity, albedo, weights, rotation, video, work, engine)
    analyze(video, work / "analysis", select=frames)
    analysis = load_analysis(work / "analysis")
    if not bool(np.all(analysis.found)) or len(analysis.frame_indices) != frames:
        return None
    truth468, truth68 = [], []
    for row, t in enumerate(analysis.frame_indices):
        pixels = project_render(vertices[t], rotation[t], SIZE_PX)
        crop = transform_points(pixels, analysis.crop_matrices[row])
        truth468.append(crop[template.landmarks468])
        truth68.append(crop[template.landmarks68])
    order = np.asarray(analysis.frame_indices)
    return {
        "crops": np.asarray(analysis.crops),
        "facemesh468": np.asarray(analysis.crop_landmarks, np.float32),
        "truth468": np.asarray(truth468, np.float32),
        "landmarks68": np.asarray(truth68, np.float32),
        "weights": weights[order],
        "vertices": vertices[order].astype(np.float32),
        "neutral": identity.neutral.astype(np.float32),
        "blendshapes": identity.blendshapes.astype(np.float32),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the held-out set file to write (.npz)")
    parser.add_argument("--identities", type=int, default=16)
    parser.add_argument("--frames", type=int, default=8, help="frames per identity (all fed to ModelNet)")
    parser.add_argument("--engine", choices=("workbench", "cycles"), default="workbench", help="renderer")
    parser.add_argument("--landmarks", choices=("facemesh", "truth"), default="facemesh")
    parser.add_argument("--first-seed", type=int, default=FIRST_SEED)
    parser.add_argument(
        "--other-out",
        type=Path,
        default=None,
        help="also write the same frames with the other landmark source (truth for facemesh and back)",
    )
    args = parser.parse_args(argv)
    if args.identities < 1 or args.frames < 1:
        raise SystemExit("--identities and --frames must be at least 1")
    from ml_backend.template import load
    from ml_backend.train.heldout import save

    template = load()
    kept: list[dict[str, np.ndarray]] = []
    seeds: list[int] = []
    seed = args.first_seed
    while len(kept) < args.identities:
        with tempfile.TemporaryDirectory() as tmp:
            arrays = render_identity(seed, args.frames, args.engine, Path(tmp))
        if arrays is None:
            print(f"identity {seed}: the front end missed a frame; skipped", flush=True)
        else:
            kept.append(arrays)
            seeds.append(seed)
            print(f"identity {seed}: {len(kept)}/{args.identities}", flush=True)
        seed += 1
        if seed - args.first_seed > 2 * args.identities + 4:
            raise SystemExit("the front end missed too many identities; check the renders")
    stack = {name: np.stack([k[name] for k in kept]) for name in kept[0]}
    eye = np.linalg.norm(
        stack["truth468"][:, :, EYE_OUTER[0]] - stack["truth468"][:, :, EYE_OUTER[1]], axis=-1
    )
    miss = np.linalg.norm(stack["facemesh468"] - stack["truth468"], axis=-1).mean(-1) / eye
    print(
        f"FaceMesh vs the projected true vertices: {100 * np.median(miss):.2f}% of the eye distance "
        f"(median over frames; the front end's known error is 3-8%)"
    )
    for path, source in ((args.out, args.landmarks), (args.other_out, OTHER_SOURCE[args.landmarks])):
        if path is not None:
            heldout = make_set(stack, source, template, args.engine, seeds)
            print(f"wrote {save(heldout, path)}: {heldout.describe()}")
    return 0


OTHER_SOURCE = {"facemesh": "truth", "truth": "facemesh"}


def make_set(stack: dict[str, np.ndarray], source: str, template, engine: str, seeds: list[int]):
    from ml_backend.train.heldout import HeldoutSet

    return HeldoutSet(
        crops=stack["crops"],
        landmarks468=stack["facemesh468" if source == "facemesh" else "truth468"],
        landmarks68=stack["landmarks68"],
        weights=stack["weights"],
        vertices=stack["vertices"],
        neutral=stack["neutral"],
        blendshapes=stack["blendshapes"],
        template_id=template.template_id,
        renderer=f"Blender {engine}",
        landmark_source=source,
        note=f"tools/make_heldout_set.py, seeds {seeds[0]}-{seeds[-1]}, {SIZE_PX} px frames",
    )


if __name__ == "__main__":
    raise SystemExit(main())
