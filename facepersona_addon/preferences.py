# SPDX-License-Identifier: GPL-3.0-or-later
"""Add-on preferences: the backend Python used for training, threads, cache folder."""

from __future__ import annotations

import os
from pathlib import Path

import bpy

BACKEND_ENV = "FACEPERSONA_BACKEND_PYTHON"
"""Environment variable that overrides the backend Python (batch jobs, tests)."""


def package_name() -> str:
    """The add-on's module name as Blender knows it (``bl_ext.<repo>.facepersona`` when installed)."""
    return __package__ or "facepersona_addon"


def find_backend_python() -> str:
    """Best guess for a Python with ``ml_backend`` and torch: $FACEPERSONA_BACKEND_PYTHON, then a project .venv."""
    if os.environ.get(BACKEND_ENV):
        return os.environ[BACKEND_ENV]
    for start in (Path.cwd(), Path(__file__).resolve()):
        for folder in (start, *start.parents):
            candidate = folder / ".venv" / "bin" / "python"
            if candidate.exists() and (folder / "ml_backend").is_dir():
                return str(candidate)
    return ""


def get(context: bpy.types.Context | None = None) -> FacePersonaPreferences | None:
    """This add-on's preferences, or None where preferences are not loaded (a bare ``import bpy``)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(package_name())
    return addon.preferences if addon is not None else None


class FacePersonaPreferences(bpy.types.AddonPreferences):
    bl_idname = package_name()

    backend_python: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Backend Python",
        description="A Python 3.13 with ml_backend and torch, used to train the personalization "
        "(found automatically in the project's .venv)",
        subtype="FILE_PATH",
        default="",
    )
    threads: bpy.props.IntProperty(  # type: ignore[valid-type]
        name="Threads",
        description="CPU threads for inference and training (0: all cores)",
        default=0,
        min=0,
        max=256,
    )
    cache_folder: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Cache Folder",
        description="Where analyses and trained personas are kept (empty: next to the .blend, or a temp folder)",
        subtype="DIR_PATH",
        default="",
    )

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.prop(self, "backend_python")
        if not self.backend_python:
            guess = find_backend_python()
            layout.label(
                text=f"Detected: {guess}" if guess else "No backend found: run `make setup`", icon="INFO"
            )
        layout.prop(self, "threads")
        layout.prop(self, "cache_folder")
