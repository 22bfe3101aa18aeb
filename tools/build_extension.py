"""Build the Blender extension zip: ``dist/facepersona-<version>-linux_x64.zip``.

Stages ``build/extension/`` from ``facepersona_addon/`` and the top-level
``blender_manifest.toml``, bundles as wheels what inference inside Blender
needs (onnxruntime and its pure dependencies, OpenCV, xatlas for UV atlases, and the engine
``ml_backend`` with its ONNX models) and never torch, then runs the builder
that ships inside the bpy wheel (``bl_pkg/cli/blender_ext.py build``).

Wheel versions come from ``requirements.lock``; downloads are cached in
``build/wheel_cache`` so a rebuild needs no network.  A stamp keyed on the
inputs skips the whole build when nothing changed.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements.lock"
MANIFEST = REPO / "blender_manifest.toml"
ADDON = REPO / "facepersona_addon"
STAGE = REPO / "build" / "extension"
CACHE = REPO / "build" / "wheel_cache"

BUNDLED = (
    "onnxruntime",
    "flatbuffers",
    "packaging",
    "protobuf",
    "opencv-contrib-python-headless",
    "xatlas",
    "scipy",
)
"""Third-party distributions bundled as wheels (numpy ships with Blender and is left out; scipy
gives the rig transfer its KD-tree and sparse solver)."""

NEVER_BUNDLED = ("torch", "bpy", "numpy")
PLATFORM_TAGS = (
    "manylinux_2_28_x86_64",
    "manylinux_2_27_x86_64",
    "manylinux_2_17_x86_64",
    "manylinux2014_x86_64",
)
PYTHON_VERSION = "3.13"
BLENDER_PLATFORM_SUFFIX = "linux_x64"


def blender_ext_script() -> Path:
    """Locate ``blender_ext.py`` inside the installed bpy wheel."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        sys.exit("build_extension: bpy is not installed in this Python; run `make setup` first")
    found = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        sys.exit("build_extension: blender_ext.py not found inside the bpy wheel")
    return found[-1]


def locked_versions() -> dict[str, str]:
    """Distribution name (normalised) -> exact version from requirements.lock."""
    versions = {}
    for line in LOCK.read_text().splitlines():
        match = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s;#]+)", line.strip())
        if match:
            versions[normalise(match.group(1))] = match.group(2)
    return versions


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def wheel_distribution(path: Path) -> str:
    return normalise(path.name.split("-")[0])


def download_wheels(versions: dict[str, str]) -> list[Path]:
    """Fetch (or reuse from the cache) one cp313 linux-x64 wheel per bundled distribution."""
    CACHE.mkdir(parents=True, exist_ok=True)
    wheels = []
    for name in BUNDLED:
        version = versions.get(normalise(name))
        if version is None:
            sys.exit(f"build_extension: {name} is not pinned in {LOCK.name}")
        prefix = name.replace("-", "_")
        cached = [p for p in CACHE.glob(f"{prefix}-{version}-*.whl")]
        if not cached:
            command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps"]
            command += ["--only-binary=:all:", "--python-version", PYTHON_VERSION, "--implementation", "cp"]
            for tag in PLATFORM_TAGS:
                command += ["--platform", tag]
            command += ["-d", str(CACHE), f"{name}=={version}"]
            subprocess.run(command, check=True)
            cached = [p for p in CACHE.glob(f"{prefix}-{version}-*.whl")]
        if not cached:
            sys.exit(f"build_extension: no wheel for {name}=={version} after download")
        wheels.append(sorted(cached)[-1])
    return wheels


def build_engine_wheel() -> Path:
    """Build the ``ml_backend`` wheel (engine + models) from this checkout."""
    out = REPO / "build" / "engine_wheel"
    shutil.rmtree(out, ignore_errors=True)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(out),
            str(REPO),
        ],
        check=True,
    )
    shutil.rmtree(REPO / "build" / "lib", ignore_errors=True)
    (wheel,) = out.glob("facepersona-*.whl")
    return wheel


def inputs_key(wheels: list[Path]) -> str:
    digest = hashlib.sha256()
    paths = [MANIFEST, LOCK, REPO / "pyproject.toml", Path(__file__)]
    paths += sorted(p for p in ADDON.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    paths += sorted(
        p for p in (REPO / "ml_backend").rglob("*") if p.is_file() and "__pycache__" not in p.parts
    )
    for path in paths:
        digest.update(str(path.relative_to(REPO)).encode())
        digest.update(path.read_bytes())
    for wheel in wheels:
        digest.update(wheel.name.encode())
    return digest.hexdigest()


def write_manifest(stage: Path, wheel_names: list[str]) -> None:
    """Copy the manifest, replacing its ``wheels = []`` line by the bundled list."""
    text = MANIFEST.read_text()
    tomllib.loads(text)  # fail early on a broken manifest
    listing = "wheels = [\n" + "".join(f'  "./wheels/{name}",\n' for name in wheel_names) + "]"
    text, count = re.subn(r"^wheels = \[\]$", listing, text, flags=re.M)
    if count != 1:
        sys.exit("build_extension: blender_manifest.toml must contain one line `wheels = []`")
    (stage / "blender_manifest.toml").write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "dist")
    parser.add_argument("--force", action="store_true", help="rebuild even when nothing changed")
    args = parser.parse_args(argv)
    args.out = args.out.resolve()

    manifest = tomllib.loads(MANIFEST.read_text())
    target = args.out / f"{manifest['id']}-{manifest['version']}-{BLENDER_PLATFORM_SUFFIX}.zip"
    third_party = download_wheels(locked_versions())
    stamp = args.out / ".build-stamp"
    key = inputs_key(third_party)
    if not args.force and target.exists() and stamp.exists() and stamp.read_text() == key:
        print(f"build_extension: {target.relative_to(REPO)} is up to date")
        return 0

    engine = build_engine_wheel()
    wheels = [*third_party, engine]
    for wheel in wheels:
        if wheel_distribution(wheel) in NEVER_BUNDLED:
            sys.exit(f"build_extension: refusing to bundle {wheel.name}")

    shutil.rmtree(STAGE, ignore_errors=True)
    shutil.copytree(ADDON, STAGE, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (STAGE / "wheels").mkdir()
    for wheel in wheels:
        shutil.copy2(wheel, STAGE / "wheels" / wheel.name)
    write_manifest(STAGE, [w.name for w in wheels])
    shutil.copy2(REPO / "LICENSE", STAGE / "LICENSE")
    shutil.copy2(REPO / "NOTICE", STAGE / "NOTICE")

    script = blender_ext_script()
    subprocess.run([sys.executable, str(script), "validate", str(STAGE)], check=True)
    args.out.mkdir(parents=True, exist_ok=True)
    for old in args.out.glob(f"{manifest['id']}-*.zip"):
        old.unlink()
    subprocess.run(
        [
            sys.executable,
            str(script),
            "build",
            "--source-dir",
            str(STAGE),
            "--output-dir",
            str(args.out),
            "--split-platforms",
        ],
        check=True,
    )
    if not target.exists():
        sys.exit(f"build_extension: the builder did not write {target}")
    stamp.write_text(key)
    print(f"build_extension: wrote {target.relative_to(REPO)} ({target.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
