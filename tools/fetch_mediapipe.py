"""Fetch MediaPipe's face-mesh assets from the npm registry (build time only).

The npm package ``@mediapipe/face_mesh`` (Apache-2.0) carries, in one packed
file, the canonical face geometry (``geometry_pipeline_metadata_landmarks.binarypb``)
and the face-landmark / face-detection TFLite models; its loader script lists
each asset's byte range.  ``face_mesh.js`` carries the landmark connection
lists (lips, eyes, brows, face oval).

This tool unpacks the assets into ``build/mediapipe/`` (not committed) and
writes the connection lists to ``ml_backend/assets/mediapipe_topology.json``
(committed), so neither users nor CI ever need npm.

Usage: ``python tools/fetch_mediapipe.py [--out build/mediapipe]``
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

NPM_PACKAGE = "@mediapipe/face_mesh"
NPM_VERSION = "0.4.1657299874"
REPO_ROOT = Path(__file__).resolve().parents[1]
TOPOLOGY_JSON = REPO_ROOT / "ml_backend" / "assets" / "mediapipe_topology.json"
CONNECTION_NAMES = (
    "FACEMESH_LIPS",
    "FACEMESH_LEFT_EYE",
    "FACEMESH_RIGHT_EYE",
    "FACEMESH_LEFT_EYEBROW",
    "FACEMESH_RIGHT_EYEBROW",
    "FACEMESH_FACE_OVAL",
)


def npm_unpack(out: Path) -> Path:
    """Download the pinned npm tarball with ``npm pack`` and unpack it; return the package dir."""
    package_dir = out / "package"
    if (package_dir / "face_mesh.js").exists():
        return package_dir
    if shutil.which("npm") is None:
        sys.exit("fetch_mediapipe: npm is not on PATH; install Node.js/npm (apt-get install npm)")
    out.mkdir(parents=True, exist_ok=True)
    subprocess.run(
        ["npm", "pack", f"{NPM_PACKAGE}@{NPM_VERSION}", "--pack-destination", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    tarball = next(out.glob("mediapipe-face_mesh-*.tgz"))
    with tarfile.open(tarball) as tar:
        tar.extractall(out, filter="data")
    return package_dir


def unpack_assets(package_dir: Path, out: Path) -> dict[str, Path]:
    """Split the packed assets file by the byte ranges its loader script lists."""
    loader = (package_dir / "face_mesh_solution_packed_assets_loader.js").read_text()
    entries = re.findall(r'"filename":\s*"([^"]+)",\s*"start":\s*(\d+),\s*"end":\s*(\d+)', loader)
    if not entries:
        sys.exit("fetch_mediapipe: no asset table found in the loader script")
    packed = (package_dir / "face_mesh_solution_packed_assets.data").read_bytes()
    written: dict[str, Path] = {}
    asset_dir = out / "assets"
    asset_dir.mkdir(parents=True, exist_ok=True)
    for name, start, end in entries:
        target = asset_dir / Path(name).name
        target.write_bytes(packed[int(start) : int(end)])
        written[Path(name).name] = target
    return written


def parse_connections(face_mesh_js: str) -> dict[str, list[list[int]]]:
    """Read the FACEMESH_* edge lists out of the minified ``face_mesh.js``."""
    result: dict[str, list[list[int]]] = {}
    for name in CONNECTION_NAMES:
        match = re.search(rf'"{name}",\s*([A-Za-z_$][\w$]*)\)', face_mesh_js)
        if match is None:
            sys.exit(f"fetch_mediapipe: export {name} not found in face_mesh.js")
        var = re.escape(match.group(1))
        body = re.search(rf"(?<![\w$]){var}=(\[\[[\d,\[\]\s]*\]\])", face_mesh_js)
        if body is None:
            sys.exit(f"fetch_mediapipe: the edge list of {name} is not a literal array")
        result[name] = json.loads(body.group(1))
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "build" / "mediapipe")
    args = parser.parse_args(argv)
    package_dir = npm_unpack(args.out)
    assets = unpack_assets(package_dir, args.out)
    connections = parse_connections((package_dir / "face_mesh.js").read_text())
    payload = {
        "format": "facepersona.mediapipe_topology",
        "version": 1,
        "source": f"npm {NPM_PACKAGE}@{NPM_VERSION} face_mesh.js (Apache-2.0)",
        "connections": connections,
    }
    TOPOLOGY_JSON.parent.mkdir(parents=True, exist_ok=True)
    TOPOLOGY_JSON.write_text(json.dumps(payload, indent=None, separators=(",", ":")) + "\n")
    for name, path in sorted(assets.items()):
        print(f"{name}: {path.stat().st_size} bytes -> {path}")
    print(f"topology -> {TOPOLOGY_JSON}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
