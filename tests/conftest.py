"""Test harness: bpy imported once, Blender's user resources in a temporary folder.

``BLENDER_USER_RESOURCES`` must be set before ``import bpy``, so it is set at
the top of this file; the folder is removed at exit.  Fixtures:

* ``empty_scene``: factory-fresh, empty data, before and after the test.
* ``installed_extension``: the built zip (``make extension``) installed into
  the temporary user repository and enabled, once per session.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_USER_RESOURCES = Path(tempfile.mkdtemp(prefix="facepersona-blender-user-"))
os.environ["BLENDER_USER_RESOURCES"] = str(_USER_RESOURCES)
atexit.register(shutil.rmtree, _USER_RESOURCES, ignore_errors=True)

import bpy  # noqa: E402  (must come after BLENDER_USER_RESOURCES is set)

EXTENSION_ID = "facepersona"


def extension_zip() -> Path:
    """The zip ``make extension`` writes (one per version; the newest wins)."""
    zips = sorted((REPO / "dist").glob(f"{EXTENSION_ID}-*-linux_x64.zip"), key=lambda p: p.stat().st_mtime)
    if not zips:
        pytest.fail("no extension zip in dist/: run `make extension` (make test does it first)")
    return zips[-1]


@pytest.fixture
def empty_scene() -> bpy.types.Scene:
    """An empty scene with no objects, meshes, images or actions."""
    bpy.ops.wm.read_homefile(use_empty=True)
    yield bpy.context.scene
    bpy.ops.wm.read_homefile(use_empty=True)


MODULE = f"bl_ext.user_default.{EXTENSION_ID}"


@pytest.fixture(scope="session")
def _extension_installed() -> str:
    """Install the built zip once per session and enable it."""
    result = bpy.ops.extensions.package_install_files(
        filepath=str(extension_zip()), repo="user_default", enable_on_install=True
    )
    assert result == {"FINISHED"}, result
    yield MODULE
    if MODULE in bpy.context.preferences.addons:
        bpy.ops.preferences.addon_disable(module=MODULE)
    sys.modules.pop(MODULE, None)


@pytest.fixture
def installed_extension(_extension_installed: str) -> str:
    """The installed extension, enabled (again, if a test's factory reset disabled it)."""
    if MODULE not in bpy.context.preferences.addons:
        bpy.ops.preferences.addon_enable(module=MODULE)
    assert MODULE in bpy.context.preferences.addons, sorted(bpy.context.preferences.addons.keys())
    return MODULE
