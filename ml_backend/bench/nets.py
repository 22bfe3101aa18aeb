"""``facepersona bench nets``: latency of the shipped ONNX nets on onnxruntime (CPU, 2 threads), against a plain ResNet-18 at 224.

Prints one table: per-frame TrackNet and ModelNet-encoder latency (batch 1), the decoder per
identity, and the reference ResNet-18 (64..512 widths, 224 px, exported here with random
weights) under the same session options.  The paper reports 15.4 ms/frame on a GPU.

Choices (see docs/training.md): TrackNet input 128 px and half-width ResNet-18 stages
(32..256), BatchNorm folded into the convolutions by onnxruntime's graph optimizer
(``ORT_ENABLE_ALL``), sequential execution, 2 intra-op threads.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ..formats import nets_info

REPO = Path(__file__).resolve().parents[2]

THREADS = 2
WARMUP = 5
RUNS = 40
PAPER_MS = 15.4
REFERENCE_PX = 224
REFERENCE_WIDTHS = (64, 128, 256, 512)
REFERENCE_CALM_MS = 17.8
"""The plain ResNet-18 at 224 px on a 2-core CPU, idle."""


def session(path: Path):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = THREADS
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def median_ms(run) -> float:
    for _ in range(WARMUP):
        run()
    times = []
    for _ in range(RUNS):
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(times)


def reference_resnet(folder: Path) -> Path:
    """A plain ResNet-18 (torchvision widths) at 224 px, exported with the project's TrackNet code."""
    import torch

    from ..nets import export
    from ..nets.config import NetDims
    from ..nets.tracknet import TrackNet

    net = TrackNet(NetDims(image_px=REFERENCE_PX, track_widths=REFERENCE_WIDTHS)).eval()
    path = folder / "resnet18_224.onnx"
    export._export(
        export.TrackNetForExport(net),
        (torch.rand(1, 3, REFERENCE_PX, REFERENCE_PX),),
        path,
        ("images",),
        export.TRACK_OUTPUTS,
        "frames",
    )
    return path


DESCRIPTION = (
    "Latency of the shipped ONNX nets on onnxruntime (CPU, 2 threads), against a plain ResNet-18 at 224 px."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    parser.add_argument(
        "--models", type=Path, default=REPO / "ml_backend" / "models", help="folder of the ONNX nets"
    )


def command(args: argparse.Namespace) -> int:
    from ..nets import export

    models = args.models
    meta = nets_info.read_metadata(models)
    px = meta["image_px"]
    rng = np.random.default_rng(0)
    frame = rng.random((1, 3, px, px), dtype=np.float32)
    track = session(models / export.TRACKNET_FILE)
    encoder = session(models / export.ENCODER_FILE)
    decoder = session(models / export.DECODER_FILE)
    features = encoder.run(None, {"images": frame})
    names = export.feature_names(len(features))
    rows = [
        (f"TrackNet ({px} px), per frame", median_ms(lambda: track.run(None, {"images": frame}))),
        (f"ModelNet encoder ({px} px), per frame", median_ms(lambda: encoder.run(None, {"images": frame}))),
        (
            "ModelNet decoder, per identity",
            median_ms(lambda: decoder.run(None, dict(zip(names, features, strict=True)))),
        ),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        reference = session(reference_resnet(Path(tmp)))
        big = rng.random((1, 3, REFERENCE_PX, REFERENCE_PX), dtype=np.float32)
        rows.append(
            (
                f"plain ResNet-18 ({REFERENCE_PX} px), reference",
                median_ms(lambda: reference.run(None, {"images": big})),
            )
        )
    per_frame = rows[0][1] + rows[1][1]
    load = os.getloadavg()[0]
    print(
        f"onnxruntime CPU, {THREADS} threads, ORT_ENABLE_ALL, median of {RUNS} runs (1-min load average {load:.1f})"
    )
    print(f"{'model':<42} {'ms':>8}")
    for name, ms in rows:
        print(f"{name:<42} {ms:8.2f}")
    print(f"{'tracking + modeling features, per frame':<42} {per_frame:8.2f}")
    verdict = "beats" if rows[0][1] < PAPER_MS else "does not beat"
    print(f"TrackNet {rows[0][1]:.2f} ms/frame {verdict} the paper's {PAPER_MS} ms/frame (GPU)")
    ratio = rows[0][1] / rows[3][1]
    print(
        f"TrackNet / reference = {ratio:.3f}: {ratio * REFERENCE_CALM_MS:.2f} ms/frame at the reference's "
        f"{REFERENCE_CALM_MS} ms measured on an idle machine (use this when the load average is high)"
    )
    return 0
