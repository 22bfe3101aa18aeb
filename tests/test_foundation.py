"""The foundation: the extension zip installs and registers, the architecture rules hold."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import zipfile

import bpy
import pytest

from conftest import REPO, extension_zip

BLOCK_IMPORT = textwrap.dedent(
    """
    import importlib.abc, sys
    class Block(importlib.abc.MetaPathFinder):
        def __init__(self, names): self.names = names
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in self.names:
                raise ImportError(f'{name} is blocked by the architecture test')
    sys.meta_path.insert(0, Block(BLOCKED))
    """
)


def blocking(*names: str) -> str:
    """Python source that makes the named top-level packages unimportable."""
    return BLOCK_IMPORT.replace("BLOCKED", repr(set(names)))


def run_python(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300)


def test_ml_backend_imports_without_bpy() -> None:
    """Every ml_backend module imports with bpy made unimportable (torch allowed for training modules)."""
    code = blocking("bpy", "bmesh", "mathutils") + textwrap.dedent(
        """
        import importlib, pkgutil, ml_backend
        names = [m.name for m in pkgutil.walk_packages(ml_backend.__path__, 'ml_backend.') if not m.name.endswith('.__main__')]
        for name in names:
            importlib.import_module(name)
        print(len(names))
        """
    )
    result = run_python(code)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.strip()) >= 5


def test_inference_modules_do_not_import_torch() -> None:
    """The CLI and everything Blender needs import with torch made unimportable."""
    code = blocking("torch", "bpy") + textwrap.dedent(
        """
        import importlib
        import ml_backend.cli
        ml_backend.cli.build_parser()
        for name in ('ml_backend.errors', 'ml_backend.progress', 'ml_backend.model.camera', 'ml_backend.model.arkit'):
            importlib.import_module(name)
        """
    )
    result = run_python(code)
    assert result.returncode == 0, result.stderr


def test_addon_imports_without_torch() -> None:
    """facepersona_addon and all its modules import (and register) with torch made unimportable."""
    code = blocking("torch") + textwrap.dedent(
        """
        import importlib, pkgutil, bpy, facepersona_addon
        for m in pkgutil.walk_packages(facepersona_addon.__path__, 'facepersona_addon.'):
            importlib.import_module(m.name)
        facepersona_addon.register()
        assert hasattr(bpy.types, 'FACEPERSONA_PT_main')
        facepersona_addon.unregister()
        """
    )
    result = run_python(code)
    assert result.returncode == 0, result.stderr


def test_zip_bundles_inference_wheels_and_never_torch() -> None:
    with zipfile.ZipFile(extension_zip()) as archive:
        names = archive.namelist()
    wheels = [n for n in names if n.startswith("wheels/")]
    dists = {n.split("/")[1].split("-")[0].lower() for n in wheels}
    assert {"onnxruntime", "opencv_contrib_python_headless", "facepersona"} <= dists
    assert not dists & {"torch", "bpy", "numpy"}
    assert "blender_manifest.toml" in names and "__init__.py" in names


def test_validator_accepts_the_built_manifest() -> None:
    script = next(
        (REPO / ".venv").glob(
            "lib/python3.13/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py"
        )
    )
    result = subprocess.run(
        [sys.executable, str(script), "validate", str(extension_zip())],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.blender
def test_installed_extension_registers_panel_and_operators(installed_extension: str) -> None:
    assert installed_extension in bpy.context.preferences.addons
    assert hasattr(bpy.types, "FACEPERSONA_PT_main")
    assert bpy.types.FACEPERSONA_PT_main.bl_category == "FacePersona"
    assert bpy.types.FACEPERSONA_PT_main.bl_space_type == "VIEW_3D"
    assert "add_template_face" in dir(bpy.ops.facepersona)
    assert bpy.ops.facepersona.add_template_face.get_rna_type().name == "Add Template Face"


def test_console_script_help_lists_commands() -> None:
    result = subprocess.run(
        [str(REPO / ".venv" / "bin" / "facepersona"), "--help"], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert "VERB" in result.stdout
