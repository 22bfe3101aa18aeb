"""``facepersona bench render``: the differentiable renderer (paper section 3.3) on the CPU; prints a table.

For each mesh (the template, ~8.4K vertices, and a 12.4K-vertex UV sphere), image size (128,
224) and batch (4, 8): rasterize-only time (numba z-buffer, serial and with 2 threads),
forward time (pose + rasterize + interpolation + texture + SH + outputs + loss) and
forward + backward time, as medians over a few repeats, and the peak RSS of a fresh process
running that configuration (minus its RSS after setup).  The loss is the sum of the
photometric l2,1 term (eq. 4), the parsing term (eq. 5) and the landmark term, so every
output's backward path is exercised.  A second table times eq. 1 + eq. 2 (template, K = 56).

Usage: ``facepersona bench render [--repeats 5] [--threads 2] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

MESHES = ("template", "sphere12k")
SIZES = (128, 224)
BATCHES = (4, 8)
WARMUP = 2
CHILD = "ml_backend.bench.render"
"""Each configuration runs in a fresh ``python -m`` of this module, so its peak RSS is its own."""


def _median_ms(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and process-CPU milliseconds of ``fn()``.

    With one torch thread and the serial z-buffer the CPU time is the work itself, robust to
    other jobs on a shared machine; the wall time also counts waiting for a core.
    """
    for _ in range(WARMUP):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def _rss_mb() -> float:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize() / 2**20


def _mesh(name: str):
    import numpy as np

    from .. import template
    from ..render.meshes import uv_sphere
    from ..render.renderer import FaceRenderer

    if name == "template":
        face = template.load()
        return np.array(face.neutral), np.array(face.albedo), FaceRenderer.from_template
    sphere = uv_sphere(78, 156, 0.09)
    rng = np.random.default_rng(0)

    def make(_unused, size_px):
        return FaceRenderer(
            sphere.faces, sphere.uv, landmarks68=np.arange(0, 12000, 176)[:68], size_px=size_px
        )

    return sphere.vertices, rng.uniform(size=(128, 128, 3)), lambda _t, size_px: make(None, size_px)


def run_one(mesh_name: str, size: int, batch: int, repeats: int, threads: int) -> dict:
    """Time one configuration in this process; returns milliseconds and MiB."""
    import numpy as np
    import torch

    from .. import template
    from ..model.camera import DEFAULT_DISTANCE_M
    from ..render.pose import pose_to_camera
    from ..render.raster import rasterize
    from ..render.shading import neutral_sh

    torch.set_num_threads(threads)
    vertices_np, albedo_np, make = _mesh(mesh_name)
    renderer = make(template.load() if mesh_name == "template" else None, size_px=size)
    gen = torch.Generator().manual_seed(0)
    vertices = torch.as_tensor(vertices_np, dtype=torch.float32).expand(batch, -1, -1).contiguous()
    vertices.requires_grad_()
    euler = ((torch.rand(batch, 3, generator=gen) * 2 - 1) * 0.3).requires_grad_()
    translation = torch.tensor([[0.0, 0.0, DEFAULT_DISTANCE_M]]).repeat(batch, 1).requires_grad_()
    albedo = torch.as_tensor(albedo_np, dtype=torch.float32).permute(2, 0, 1).expand(batch, -1, -1, -1)
    albedo = albedo.contiguous().requires_grad_()
    sh = neutral_sh(batch, device="cpu", dtype=torch.float32).requires_grad_()
    target = torch.rand(batch, 3, size, size, generator=gen)
    target_parsing = torch.rand(batch, renderer.parsing_onehot.shape[0], size, size, generator=gen)
    target_landmarks = torch.rand(batch, 68, 2, generator=gen) * size

    def forward():
        out = renderer(pose_to_camera(vertices, euler, translation), albedo, sh)
        residual = torch.sqrt(((out.image - target) * out.mask).square().sum(1) + 1e-8)  # eq. 4, l2,1
        photometric = (residual.sum((1, 2)) / out.mask.sum((1, 2, 3)).clamp_min(1)).sum()
        parsing = torch.sqrt((out.parsing - target_parsing).square().sum((1, 2, 3)) + 1e-8).sum()  # eq. 5
        landmarks = (out.landmarks68 - target_landmarks).square().sum(-1).mean()
        return photometric + parsing + 1e-3 * landmarks

    def forward_backward():
        forward().backward()

    with torch.no_grad():
        cam = pose_to_camera(vertices, euler, translation)
        screen = torch.cat(
            [renderer.k[0, 0] * cam[..., :2] / cam[..., 2:] + size / 2, cam[..., 2:]], -1
        ).numpy()
    faces = renderer.faces.numpy()
    rss_setup = _rss_mb()
    result = {
        "raster_serial_ms": _median_ms(lambda: rasterize(screen, faces, size, size, threads=1), repeats),
        "forward_ms": _median_ms(lambda: torch.no_grad()(forward)(), repeats),
        "forward_backward_ms": _median_ms(forward_backward, repeats),
    }
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    result["peak_rss_mib"] = peak_mb - rss_setup
    result["raster_2threads_ms"] = _median_ms(
        lambda: rasterize(screen, faces, size, size, threads=2), repeats
    )
    result["pixels_covered"] = int(np.count_nonzero(rasterize(screen, faces, size, size)[0] >= 0)) // batch
    return result


def run_facemodel(batch: int, repeats: int, threads: int) -> dict:
    """Eq. 1 + eq. 2 forward and forward + backward (template, K = 56, 128 x 128 UV maps)."""
    import torch

    from .. import template
    from ..model.facemodel import FaceModel

    torch.set_num_threads(threads)
    model = FaceModel.from_template(template.load())
    k = model.num_blendshapes
    weights = torch.rand(batch, k).requires_grad_()
    shape_uv = (torch.randn(3, 128, 128) * 1e-3).requires_grad_()
    shapes_uv = (torch.randn(k, 3, 128, 128) * 1e-3).requires_grad_()
    albedo_uv = (torch.randn(3, 128, 128) * 1e-2).requires_grad_()
    albedos_uv = (torch.randn(k, 3, 128, 128) * 1e-2).requires_grad_()

    def forward():
        return (
            model.shape(weights, shape_uv, shapes_uv).sum()
            + model.albedo(weights, albedo_uv, albedos_uv).sum()
        )

    return {
        "forward_ms": _median_ms(lambda: torch.no_grad()(forward)(), repeats),
        "forward_backward_ms": _median_ms(lambda: forward().backward(), repeats),
    }


def _pair(wall_cpu: list[float]) -> str:
    return f"{wall_cpu[0]:.1f}/{wall_cpu[1]:.1f}"


def _child(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-m", CHILD, *args], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


DESCRIPTION = "The differentiable renderer on the CPU: raster, forward and forward + backward time and peak memory per mesh, size and batch; eq. 1 + eq. 2 time."


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options (and the hidden ones of its child processes)."""
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per configuration (default 5)")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--quick", action="store_true", help="only the 224 px, batch 4 rows")
    parser.add_argument("--one", nargs=3, metavar=("MESH", "SIZE", "BATCH"), help=argparse.SUPPRESS)
    parser.add_argument("--facemodel", type=int, metavar="BATCH", help=argparse.SUPPRESS)


def command(args: argparse.Namespace) -> int:
    if args.one:
        print(
            json.dumps(run_one(args.one[0], int(args.one[1]), int(args.one[2]), args.repeats, args.threads))
        )
        return 0
    if args.facemodel:
        print(json.dumps(run_facemodel(args.facemodel, args.repeats, args.threads)))
        return 0
    common = ["--repeats", str(args.repeats), "--threads", str(args.threads)]
    print(
        f"renderer, torch threads = {args.threads}, median of {args.repeats} (ms; peak RSS over setup, MiB)"
    )
    print("each time as wall / process CPU; raster2t = z-buffer with 2 numba threads")
    header = (
        f"{'mesh':<10} {'size':>4} {'B':>2} {'px/img':>6} {'raster':>11} {'raster2t':>11} {'fwd':>13} "
        f"{'fwd+bwd':>13} {'RSS':>5}"
    )
    print(header)
    sizes, batches = ((224,), (4,)) if args.quick else (SIZES, BATCHES)
    for mesh in MESHES:
        for size in sizes:
            for batch in batches:
                r = _child(["--one", mesh, str(size), str(batch), *common])
                cells = [_pair(r[key]) for key in ("raster_serial_ms", "raster_2threads_ms")]
                cells += [_pair(r[key]) for key in ("forward_ms", "forward_backward_ms")]
                print(
                    f"{mesh:<10} {size:>4} {batch:>2} {r['pixels_covered']:>6} {cells[0]:>11} {cells[1]:>11} "
                    f"{cells[2]:>13} {cells[3]:>13} {r['peak_rss_mib']:>5.0f}"
                )
    print(f"\nface model eq. 1 + eq. 2 (template, K = 56, 128 x 128 UV), torch threads = {args.threads}")
    print(f"{'B':>2} {'fwd':>13} {'fwd+bwd':>13}")
    for batch in batches:
        r = _child(["--facemodel", str(batch), *common])
        print(f"{batch:>2} {_pair(r['forward_ms']):>13} {_pair(r['forward_backward_ms']):>13}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":  # a child process of command(): one configuration
    _parser = argparse.ArgumentParser(prog=CHILD)
    configure(_parser)
    raise SystemExit(command(_parser.parse_args()))
