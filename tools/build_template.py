"""Build the committed template asset ``ml_backend/assets/template_v1.npz``.

Input: MediaPipe's canonical face geometry (``build/mediapipe/assets/
geometry_pipeline_metadata_landmarks.binarypb``) and connection lists
(``ml_backend/assets/mediapipe_topology.json``), both written by ``tools/fetch_mediapipe.py``.
``make template`` runs both tools.  Users and CI never need npm: the asset is committed.

Usage: ``python tools/build_template.py [--binarypb PATH] [--out PATH]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from ml_backend.errors import FacePersonaError  # noqa: E402
from ml_backend.template.asset import write_asset  # noqa: E402
from ml_backend.template.build import MASK_THRESHOLD_M, TEMPLATE_ID, build_template_arrays  # noqa: E402
from ml_backend.template.mediapipe_geometry import read_canonical_mesh  # noqa: E402

DEFAULT_BINARYPB = (
    REPO_ROOT / "build" / "mediapipe" / "assets" / "geometry_pipeline_metadata_landmarks.binarypb"
)
TOPOLOGY_JSON = REPO_ROOT / "ml_backend" / "assets" / "mediapipe_topology.json"
DEFAULT_OUT = REPO_ROOT / "ml_backend" / "assets" / "template_v1.npz"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--binarypb", type=Path, default=DEFAULT_BINARYPB)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        canonical = read_canonical_mesh(args.binarypb)
        connections = json.loads(TOPOLOGY_JSON.read_text())["connections"]
        arrays = build_template_arrays(canonical, connections, progress=lambda f, m: print(f"[{f:4.0%}] {m}"))
        write_asset(args.out, arrays, TEMPLATE_ID, MASK_THRESHOLD_M)
    except FacePersonaError as error:
        print(f"build_template: {error}", file=sys.stderr)
        return 2
    v, k = len(arrays["neutral"]), len(arrays["names"])
    size_mb = args.out.stat().st_size / 1e6
    print(f"{args.out}: {v} vertices, {len(arrays['faces'])} faces, {k} blendshapes, {size_mb:.1f} MB")
    print(f"built in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
