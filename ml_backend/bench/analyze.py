"""``facepersona bench analyze``: the video front end; prints tables (medians of one run).

1. Per-model latency on one thread: BlazeFace short/full range, the attention mesh (the
   default landmark model) and the base FaceMesh on onnxruntime,
   FaceMesh as tflite2onnx emits it (PRelu kept, converted here when tflite2onnx is
   installed) and the original TFLite model on LiteRT (when ai-edge-litert is installed).
2. ``analyze`` end to end (decode + track + crop + parse + write) on a 640 x 480 video of the
   astronaut moving smoothly.
3. Peak memory (max RSS of a fresh process) of ``analyze`` on 1080p videos of growing length,
   to show it does not grow with the length.

Usage: ``facepersona bench analyze [--frames 300] [--memory-frames 120 360]`` (from a source
checkout: the test video comes from ``tests/video_synth.py``, the original models from
``tests/data/face_models``).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError
from ..runtime.face_detector import FULL_RANGE, SHORT_RANGE, FaceDetector, detector_input
from ..runtime.face_iris import EYE_CORNERS, IrisModel, eye_roi, iris_input
from ..runtime.face_mesh import FaceMesh, mesh_input, roi_from_detection, roi_from_landmarks
from ..video import analyze

REPO = Path(__file__).resolve().parents[2]

LATENCY_RUNS = 200
SOURCES = REPO / "tests" / "data" / "face_models"
MEMORY_SCRIPT = """
import sys
sys.path.insert(0, {repo!r})
from ml_backend.video import analyze
analyze({video!r}, {work!r})
print(next(l.split()[1] for l in open("/proc/self/status") if l.startswith("VmHWM")))
"""


def median_ms(run, batch: np.ndarray, runs: int = LATENCY_RUNS) -> tuple[float, float]:
    """Median wall-clock and median CPU time (this thread) of ``run(batch)``, in ms."""
    for _ in range(10):
        run(batch)
    wall, cpu = [], []
    for _ in range(runs):
        start, start_cpu = time.perf_counter(), time.thread_time()
        run(batch)
        wall.append(time.perf_counter() - start)
        cpu.append(time.thread_time() - start_cpu)
    return float(np.median(wall) * 1e3), float(np.median(cpu) * 1e3)


def litert_runner(name: str):
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError:
        return None
    interpreter = Interpreter(model_path=str(SOURCES / f"{name}.tflite"), num_threads=1)
    interpreter.allocate_tensors()
    index = interpreter.get_input_details()[0]["index"]

    def run(batch_nchw: np.ndarray) -> None:
        interpreter.set_tensor(index, np.ascontiguousarray(batch_nchw.transpose(0, 2, 3, 1)))
        interpreter.invoke()

    return run


def unrewritten_mesh_runner(tmp: Path):
    """FaceMesh straight out of tflite2onnx (PRelu kept), for comparison."""
    try:
        import onnxruntime as ort
        import tflite2onnx
    except ImportError:
        return None
    target = tmp / "face_landmark_prelu.onnx"
    tflite2onnx.convert(str(SOURCES / "face_landmark.tflite"), str(target))
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(str(target), options, providers=["CPUExecutionProvider"])
    name = session.get_inputs()[0].name
    return lambda batch: session.run(None, {name: batch})


def video_synth():
    """``tests/video_synth.py`` of the source checkout (the astronaut photo and its smooth videos)."""
    tests = REPO / "tests"
    if not (tests / "video_synth.py").is_file():
        raise MissingDependencyError(
            f"{tests}/video_synth.py not found: run this bench from a source checkout"
        )
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    import video_synth

    return video_synth


def latency_table(tmp: Path) -> None:
    photo = video_synth().astronaut_rgb()
    detector = FaceDetector()
    mesh = FaceMesh(model="base")
    attention = FaceMesh()
    roi = roi_from_landmarks(mesh.run(photo, roi_from_detection(detector.detect(photo)[0])).landmarks)
    mesh_batch = mesh_input(photo, roi)
    rows = []
    for options in (SHORT_RANGE, FULL_RANGE):
        batch, _ = detector_input(photo, options)
        rows.append((f"{options.model} (onnxruntime)", median_ms(detector.models[options.model].run, batch)))
        reference = litert_runner(options.model)
        if reference is not None:
            rows.append((f"{options.model} (LiteRT, original)", median_ms(reference, batch)))
    rows.append(("face_landmark (onnxruntime, PRelu rewritten)", median_ms(mesh.model.run, mesh_batch)))
    unrewritten = unrewritten_mesh_runner(tmp)
    if unrewritten is not None:
        rows.append(("face_landmark (onnxruntime, PRelu as converted)", median_ms(unrewritten, mesh_batch)))
    reference = litert_runner("face_landmark")
    if reference is not None:
        rows.append(("face_landmark (LiteRT, original)", median_ms(reference, mesh_batch)))
    rows.append(("face_landmark_with_attention (onnxruntime)", median_ms(attention.model.run, mesh_batch)))
    rows.append(
        (
            "attention mesh step incl. crop + decode (tracking)",
            median_ms(lambda _: attention.run(photo, roi), mesh_batch),
        )
    )
    iris = IrisModel()
    points = mesh.run(photo, roi).landmarks
    iris_batch, _ = iris_input(photo, eye_roi(points, EYE_CORNERS[0]), mirrored=False)
    rows.append(("iris_landmark (onnxruntime, PRelu rewritten)", median_ms(iris.model.run, iris_batch)))
    reference = litert_runner("iris_landmark")
    if reference is not None:
        rows.append(("iris_landmark (LiteRT, original)", median_ms(reference, iris_batch)))
    print(f"\nModel latency, 1 thread, median of {LATENCY_RUNS} runs (CPU ms = this thread's CPU time)")
    print(f"| {'model':<50} | {'wall ms':>7} | {'CPU ms':>6} |")
    print(f"|{'-' * 52}|{'-' * 9}|{'-' * 8}|")
    for name, (wall, cpu) in rows:
        print(f"| {name:<50} | {wall:7.2f} | {cpu:6.2f} |")


def analyze_table(tmp: Path, frames: int) -> None:
    video = video_synth().smooth_video(tmp / "smooth_640x480.mp4", frames)
    start, start_cpu = time.perf_counter(), time.process_time()
    result = analyze(video, tmp / "work_640", force=True)
    wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    stats = result.manifest["stats"]
    print(f"\nanalyze, 640 x 480, {frames} frames (smooth motion), 1 thread per model")
    print("| measure                                   |   value |")
    print("|-------------------------------------------|---------|")
    print(f"| frames with a face                        | {int(result.found.sum()):>4}/{frames:<3}|")
    print(f"| detector runs                             | {stats['detector_runs']:>7} |")
    print(f"| frame loop fps (decode..write)            | {stats['frames_per_second']:7.1f} |")
    print(f"| end to end fps (incl. model load, select) | {frames / wall:7.1f} |")
    print(f"| CPU ms per frame (all threads)            | {cpu / frames * 1e3:7.2f} |")
    print(f"| frames per CPU-second (all threads)       | {frames / cpu:7.1f} |")


def peak_rss_mb(video: Path, work: Path) -> float:
    code = MEMORY_SCRIPT.format(repo=str(REPO), video=str(video), work=str(work))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    return int(out.strip().splitlines()[-1]) / 1024.0


def memory_table(tmp: Path, lengths: list[int]) -> None:
    print("\nPeak memory of analyze on 1920 x 1080 video (fresh process, max RSS)")
    print("| frames | seconds @30 fps | peak RSS MB | workdir MB |")
    print("|--------|-----------------|-------------|------------|")
    for count in lengths:
        video = video_synth().smooth_video(tmp / f"smooth_1080p_{count}.mp4", count, size=(1920, 1080))
        work = tmp / f"work_1080_{count}"
        rss = peak_rss_mb(video, work)
        disk = sum(f.stat().st_size for f in work.iterdir()) / 2**20
        print(f"| {count:>6} | {count / 30:>15.1f} | {rss:>11.0f} | {disk:>10.1f} |")
        video.unlink()


DESCRIPTION = "The video front end: per-model latency, analyze end to end at 640 x 480, peak memory of analyze on 1080p videos of growing length (medians of one run)."


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    parser.add_argument("--frames", type=int, default=300, help="frames of the 640 x 480 video (default 300)")
    parser.add_argument(
        "--memory-frames",
        type=int,
        nargs="*",
        default=[120, 360],
        help="lengths of the 1080p videos whose peak memory is measured (default 120 360; none: skip)",
    )


def command(args: argparse.Namespace) -> int:
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory(prefix="facepersona-bench-") as tmp_name:
        tmp = Path(tmp_name)
        latency_table(tmp)
        analyze_table(tmp, args.frames)
        if args.memory_frames:
            memory_table(tmp, args.memory_frames)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"\n(bench process max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB)")
    return 0
