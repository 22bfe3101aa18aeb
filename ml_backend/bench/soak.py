"""``facepersona bench soak``: a long take (a clip looped) through analyze, track and the extension's import; then the
same analysis killed (SIGKILL) at random moments and re-run until it finishes, which must give
results identical to the uninterrupted run.

Each step runs as its own ``facepersona`` process; the table gives its time, its peak memory
(max RSS) and the work folder's size.  Usage::

    facepersona bench soak [--minutes 30] [--input CLIP] [--kills 3] [--out out/soak]

The default input is the embedded sample (96 frames at 24 fps, 720 x 1280 portrait, looped).
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from ..outputs import format_bytes
from ..video import load_analysis
from ..video.clean import folder_usage

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "ml_backend" / "assets" / "sample" / "sample_expressions.mp4"
COMPARED = ("frame_indices", "found", "landmarks", "crop_landmarks", "crop_matrices", "crop_ends", "selected")
"""Analysis arrays that must be identical after an interrupted and resumed analysis."""
CLI = [sys.executable, "-m", "ml_backend.cli"]


def looped_clip(source: Path, minutes: float, out: Path) -> tuple[Path, int, float]:
    """``source`` repeated into an mp4 of ``minutes``; returns (path, frames, fps)."""
    capture = cv2.VideoCapture(str(source))
    fps = capture.get(cv2.CAP_PROP_FPS) or 25.0
    frames = []
    while True:
        ok, bgr = capture.read()
        if not ok:
            break
        frames.append(bgr)
    capture.release()
    total = round(minutes * 60 * fps)
    if out.exists() and int(cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FRAME_COUNT)) == total:
        return out, total, fps
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    for index in range(total):
        # Forward then backward, so the loop has no jump cut for the tracker.
        cycle = index % (2 * len(frames) - 2)
        writer.write(frames[cycle if cycle < len(frames) else 2 * len(frames) - 2 - cycle])
    writer.release()
    return out, total, fps


PEAK_WRAPPER = (
    "import resource, subprocess, sys\n"
    "code = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode\n"
    "print(code, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
)
"""Runs one step in a fresh process, so its children's peak RSS is that step's alone."""


def timed(args: list[str]) -> tuple[float, int, int]:
    """Run ``facepersona ARGS`` in a child; (seconds, peak RSS bytes, exit code)."""
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-c", PEAK_WRAPPER, *CLI, *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    code, peak_kib = (int(v) for v in result.stdout.split()[-2:])
    return time.perf_counter() - start, peak_kib * 1024, code


def killed_analysis(clip: Path, work: Path, kills: int, seed: int) -> tuple[int, int]:
    """Analyze ``clip`` into ``work``, SIGKILL-ing it ``kills`` times at random progress points;
    returns (kills done, runs)."""
    rng = random.Random(seed)
    points = sorted(rng.uniform(0.05, 0.95) for _ in range(kills))
    runs = done = 0
    while True:
        runs += 1
        child = subprocess.Popen(
            [*CLI, "analyze", str(clip), "--out", str(work), "--progress-json"],
            cwd=REPO,
            stdout=subprocess.PIPE,
            text=True,
        )
        target = points[done] if done < len(points) else None
        for line in child.stdout:
            try:
                fraction = float(json.loads(line).get("progress", 0.0))
            except (ValueError, AttributeError):
                continue
            if target is not None and fraction >= target:
                child.send_signal(signal.SIGKILL)
                done += 1
                break
        child.wait()
        if child.returncode == 0:
            return done, runs
        if child.returncode != -signal.SIGKILL:
            raise SystemExit(f"analyze failed with exit {child.returncode}")


def identical(first: Path, second: Path) -> bool:
    """Whether two analyses hold the same arrays and the same crops, byte for byte."""
    a, b = load_analysis(first), load_analysis(second)
    same = all(np.array_equal(getattr(a, n), getattr(b, n), equal_nan=True) for n in COMPARED)
    crops_a = (a.data_dir / "crops.jpgs").read_bytes()
    return same and crops_a == (b.data_dir / "crops.jpgs").read_bytes()


DESCRIPTION = "A long take (a clip looped) through analyze, personalize, track and blend, then the same analysis killed at random moments and resumed, which must give identical results."


def configure(parser: argparse.ArgumentParser) -> None:
    """The soak's options."""
    parser.add_argument("--minutes", type=float, default=30.0, help="length of the looped take (default 30)")
    parser.add_argument(
        "--input", type=Path, default=SAMPLE, help="clip to loop (default: the embedded sample)"
    )
    parser.add_argument("--kills", type=int, default=3, help="SIGKILLs during the interrupted analysis")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill points")
    parser.add_argument("--out", type=Path, default=REPO / "out" / "soak", help="scratch folder")


def command(args: argparse.Namespace) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    clip, frames, fps = looped_clip(args.input, args.minutes, args.out / "take.mp4")
    work, resumed = args.out / "work", args.out / "work_killed"
    for folder in (work, resumed):
        shutil.rmtree(folder, ignore_errors=True)
    rows = []
    seconds, peak, code = timed(["analyze", str(clip), "--out", str(work)])
    rows.append(("analyze", seconds, peak, code, folder_usage(work).describe()))
    seconds, peak, code = timed(["personalize", str(work)])
    rows.append(("personalize", seconds, peak, code, folder_usage(work).describe()))
    seconds, peak, code = timed(["track", str(work), "--csv", str(work / "take.csv")])
    rows.append(("track", seconds, peak, code, folder_usage(work).describe()))
    blend = ["blend", "--persona", str(work / "persona.persona"), "--motion", str(work / "motion.npz")]
    seconds, peak, code = timed([*blend, "--out", str(args.out / "take.blend")])
    blend_size = (args.out / "take.blend").stat().st_size if (args.out / "take.blend").exists() else 0
    rows.append(("blend (import into Blender)", seconds, peak, code, f".blend {format_bytes(blend_size)}"))
    start = time.perf_counter()
    kills, runs = killed_analysis(clip, resumed, args.kills, args.seed)
    same = identical(work, resumed)
    rows.append(
        (
            f"analyze, {kills} x SIGKILL, {runs} runs",
            time.perf_counter() - start,
            0,
            0,
            folder_usage(resumed).describe(),
        )
    )
    print(f"\n{args.minutes:g}-minute take: {frames} frames at {fps:g} fps from {args.input.name}\n")
    print("| step | seconds | ms/frame | peak RSS | exit | work folder |")
    print("|---|---|---|---|---|---|")
    for name, secs, rss, exit_code, size in rows:
        memory = format_bytes(rss) if rss else "-"
        print(f"| {name} | {secs:.0f} | {1000 * secs / frames:.1f} | {memory} | {exit_code} | {size} |")
    print(f"\nresumed analysis identical to the uninterrupted one: {'yes' if same else 'NO'}")
    return 0 if same else 1
