"""Is eq. 5 (the parsing loss) at its minimum at the true face?  (torch, CPU, no nets)

For corpus identities (seed 4242, N frames each) the true per-frame meshes are posed in each
crop's camera by refitting the rigid pose to the true landmarks (exact, so the landmark residual
is printed as a check), and the crop renderer draws their parsing map.  Against the corpus's
parsing targets this prints, per identity, eq. 5's value at the truth and its gradient with
respect to a shared identity offset Delta_0 (V, 3): its norm, its mean (a translation), and how
alike the identities' gradients are (mean cosine to the other identities').  A gradient that is
large and the same for every face is a bias of the loss, which training turns into the common
deformation D_S adds to every identity (session 7's probe).  The same numbers for the landmark
loss (which is at its minimum at the truth) show the scale.

Usage: ``python bench/probe_parsing_at_truth.py [--identities 8] [--frames 4]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PROBE_SEED = 4242
"""Corpus seed (neither the training seed nor Table 1's)."""
REFIT_ITERATIONS = 50
"""Levenberg-Marquardt iterations of the true pose's refit (exact landmarks: it converges)."""


def eq5_at(renderer, posed, target_parsing, albedo, offset):
    """(eq. 5's value, its gradient (V, 3)) for the posed frames moved by a shared ``offset (V, 3)``.

    ``posed``: (vertices (N, V, 3), euler (N, 3), translation (N, 3)) of the true frames.
    """
    import torch

    from ml_backend.render.pose import pose_to_camera
    from ml_backend.train import losses

    vertices, euler, shift = posed
    delta = offset.clone().requires_grad_(True)
    cam = pose_to_camera(vertices + delta, euler, shift)
    out = renderer(cam, albedo, torch.zeros(vertices.shape[0], 27))
    value = losses.parsing_loss(out.parsing, target_parsing)
    return float(value.detach()), torch.autograd.grad(value, delta)[0]


def landmark_at_truth(renderer, posed, target_px, image_px: int):
    """(mean landmark residual in px, the landmark loss's gradient (V, 3)) at the true frames."""
    import torch

    from ml_backend.render.pose import pose_to_camera
    from ml_backend.render.projection import project
    from ml_backend.train import losses

    vertices, euler, shift = posed
    delta = torch.zeros(vertices.shape[1], 3, requires_grad=True)
    points = project(pose_to_camera(vertices + delta, euler, shift)[:, renderer.landmarks468_idx], renderer.k)
    value = losses.landmark_l2(points, target_px, image_px)
    residual = float((points.detach() - target_px).norm(dim=-1).mean())
    return residual, torch.autograd.grad(value, delta)[0]


def main() -> None:
    import torch

    from ml_backend import template as template_io
    from ml_backend.nets.config import TrainingConfig
    from ml_backend.train.compose import FaceModelTensors
    from ml_backend.train.corpus import SyntheticCorpus
    from ml_backend.train.pose_refit import refit_pose

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--identities", type=int, default=8)
    parser.add_argument("--frames", type=int, default=4)
    args = parser.parse_args()

    torch.set_num_threads(1)
    template = template_io.load()
    config = TrainingConfig()
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=PROBE_SEED, frames=args.frames)
    renderer = FaceModelTensors(template, config.dims, torch.device("cpu")).renderer
    albedo = torch.as_tensor(np.ascontiguousarray(template.albedo.transpose(2, 0, 1)), dtype=torch.float32)
    grads: dict[str, list[np.ndarray]] = {"parsing": [], "landmark": []}
    print("identity  eq5 at truth  lm residual px  |grad eq5| (mean-translation part)  |grad lm|")
    along = []
    for i in range(args.identities):
        s = corpus[i]
        vertices = torch.from_numpy(s.vertices).double()
        target_lm = torch.from_numpy(s.landmarks468).double()
        euler, shift = refit_pose(
            vertices[:, renderer.landmarks468_idx],
            torch.from_numpy(s.euler_rad).double(),
            torch.from_numpy(s.translation_m).double(),
            target_lm,
            renderer.k.double(),
            iterations=REFIT_ITERATIONS,
        )
        posed = (vertices.float(), euler.float(), shift.float())
        target_parsing = torch.from_numpy(s.parsing)
        towards_truth = torch.from_numpy(s.identity.neutral - template.neutral).float()
        unit = towards_truth / towards_truth.norm()
        value, g_parsing = eq5_at(renderer, posed, target_parsing, albedo, torch.zeros_like(towards_truth))
        at_template, g_template = eq5_at(renderer, posed, target_parsing, albedo, -towards_truth)
        g_half = eq5_at(renderer, posed, target_parsing, albedo, -0.5 * towards_truth)[1]
        slopes = [float((g * unit).sum()) for g in (g_template, g_half, g_parsing)]
        along.append((at_template, *slopes))
        residual, g_lm = landmark_at_truth(renderer, posed, target_lm.float(), config.dims.image_px)
        grads["parsing"].append(g_parsing.numpy().ravel())
        grads["landmark"].append(g_lm.numpy().ravel())
        translation_part = np.linalg.norm(g_parsing.mean(0)) * np.sqrt(len(g_parsing))
        print(
            f"{i:8d}  {value:12.4f}  {residual:14.4f}  {np.linalg.norm(g_parsing):10.4g} "
            f"({translation_part:8.3g})  {np.linalg.norm(g_lm):10.4g}"
        )
    print(
        "\nalong the true identity direction u (template -> truth): eq. 5 at the template identity, "
        "and its slope g . u at the template, halfway and the truth (negative: descends toward the truth)"
    )
    for i, (at_template, s_template, s_half, s_truth) in enumerate(along):
        print(f"{i:8d}  {at_template:.4f}  slopes {s_template:+.4f}  {s_half:+.4f}  {s_truth:+.4f}")
    for name, rows in grads.items():
        g = np.stack(rows)
        unit = g / np.linalg.norm(g, axis=1, keepdims=True).clip(1e-30)
        cos = unit @ unit.T
        off = cos[~np.eye(len(g), dtype=bool)]
        common = np.linalg.norm(g.mean(0)) / np.linalg.norm(g, axis=1).mean()
        print(
            f"{name}: mean cosine between identities' gradients {off.mean():.3f} "
            f"(min {off.min():.3f}); |mean gradient| / mean |gradient| = {common:.3f} "
            f"(independent directions: {1 / np.sqrt(len(g)):.3f})"
        )


if __name__ == "__main__":
    main()
