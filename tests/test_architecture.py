"""The import rules of docs/architecture.md: no bpy in the engine, no torch in the extension or
at import time in the inference stages, and a stage imports only the stages before it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

ENGINE = REPO / "ml_backend"
STAGES = (
    ("runtime", "video"),
    ("track",),
    ("texture",),
    ("personalize",),
    ("retarget",),
    ("transfer",),
    ("cli", "bench"),
)
"""The engine's stages in import order: the data flow's, except that the tracker comes before the
persona (the persona's texture is baked from frames the tracker poses); the front end's models
(``runtime/``) and its pipeline (``video/``) are one stage.  ``formats/``, ``model/``,
``geometry/`` and ``template/`` are shared; the verbs (``cli/``) and the benchmarks
(``bench/``, which run the whole chain) come last."""
FOLDERS = [folder for stage in STAGES for folder in stage]
SHARED = ("formats", "model", "geometry")
TRAINING = ("nets", "render", "train")
"""The training folders: below every stage but the front end, whose crop convention the corpus
shares."""
INFERENCE = ("video", "runtime", "texture", "track", "retarget", "formats", "geometry", "cli", "bench")


def imports(path: Path) -> set[str]:
    """Absolute module names ``path`` imports anywhere (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(REPO).with_suffix("").parts)
    package = package.rpartition(".")[0] if path.name != "__init__.py" else package.removesuffix(".__init__")
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join([*parts, base] if base else parts)
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return found


def python_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)


def test_the_engine_never_imports_bpy() -> None:
    offenders = [p for p in python_files(ENGINE) if any(m.split(".")[0] == "bpy" for m in imports(p))]
    assert not offenders, offenders


def test_the_extension_never_imports_torch() -> None:
    offenders = [
        p
        for p in python_files(REPO / "facepersona_addon")
        if any(m.split(".")[0] == "torch" for m in imports(p))
    ]
    assert not offenders, offenders


@pytest.mark.parametrize("stage", FOLDERS)
def test_a_stage_imports_no_later_stage(stage: str) -> None:
    position = next(i for i, group in enumerate(STAGES) if stage in group)
    later = [folder for group in STAGES[position + 1 :] for folder in group]
    offenders = {}
    for path in python_files(ENGINE / stage):
        bad = sorted(m for m in imports(path) if m.split(".")[:2] in [["ml_backend", s] for s in later])
        if bad:
            offenders[str(path.relative_to(REPO))] = bad
    assert not offenders, offenders


@pytest.mark.parametrize("shared", SHARED)
def test_shared_folders_import_no_stage(shared: str) -> None:
    offenders = {}
    for path in python_files(ENGINE / shared):
        bad = sorted(m for m in imports(path) if m.split(".")[:2] in [["ml_backend", s] for s in FOLDERS])
        if bad:
            offenders[str(path.relative_to(REPO))] = bad
    assert not offenders, offenders


@pytest.mark.parametrize("training", TRAINING)
def test_training_imports_no_stage_after_the_front_end(training: str) -> None:
    later = [folder for group in STAGES[1:] for folder in group]
    offenders = {}
    for path in python_files(ENGINE / training):
        bad = sorted(m for m in imports(path) if m.split(".")[:2] in [["ml_backend", s] for s in later])
        if bad:
            offenders[str(path.relative_to(REPO))] = bad
    assert not offenders, offenders


def test_the_inference_stages_import_without_torch() -> None:
    modules = [
        ".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
        for folder in INFERENCE
        for p in python_files(ENGINE / folder)
        if p.name != "__main__.py"
    ]
    modules += ["ml_backend.personalize.feedforward"]
    code = "import sys; sys.modules['torch'] = None; sys.modules['bpy'] = None\n" + "".join(
        f"import {m}\n" for m in modules
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-1500:]
