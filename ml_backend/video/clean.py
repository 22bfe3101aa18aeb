"""What a work folder holds, and removing what a finished take no longer needs.

:func:`folder_usage` sizes a work folder by part (the analysis, its crops, an interrupted
analysis, leftovers, the rest: personas, motion, previews).  :func:`clean_workdir` removes, under
the folder's lock:

* always: an interrupted analysis (``.analysis-building``), analysis generations the manifest
  does not name, temporary files of interrupted writes (``*.partial``, ``.*.tmp``) and the
  loose files of a version-2 analysis;
* with ``crops=True``: the analysis's face crops too (the largest part: 10-30 KB a frame).
  Landmarks, the frame choice, personas and motion stay; ``personalize`` and ``track`` then ask
  for the analysis to be run again, and ``analyze`` on the same input redoes it.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..outputs import format_bytes
from . import cache
from .building import LEGACY_FILES, remove_unreferenced
from .crop_store import CROPS_NAME
from .workdir_lock import workdir_lock

TEMPORARY_PATTERNS = ("*.partial", "*.partial.npz", ".*.tmp")
"""Names of the temporary files an interrupted atomic write leaves."""


@dataclass
class FolderUsage:
    """Bytes per part of a work folder."""

    analysis: int = 0
    crops: int = 0
    interrupted: int = 0
    leftovers: int = 0
    other: int = 0

    @property
    def total(self) -> int:
        return self.analysis + self.crops + self.interrupted + self.leftovers + self.other

    def describe(self) -> str:
        """One line: the total and its non-empty parts, e.g. ``1.9 MB (analysis 0.9 MB, crops 1.0 MB)``."""
        parts = ("analysis", "crops", "interrupted", "leftovers", "other")
        shown = ", ".join(f"{n} {format_bytes(getattr(self, n))}" for n in parts if getattr(self, n))
        return f"{format_bytes(self.total)} ({shown or 'empty'})"


@dataclass
class CleanReport:
    """What :func:`clean_workdir` removed, and the folder's usage before and after."""

    removed: list[Path] = field(default_factory=list)
    before: FolderUsage = field(default_factory=FolderUsage)
    after: FolderUsage = field(default_factory=FolderUsage)


def _size(path: Path) -> int:
    if path.is_symlink() or not path.exists():
        return 0
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def _temporary(workdir: Path) -> list[Path]:
    found = [p for pattern in TEMPORARY_PATTERNS for p in workdir.glob(pattern)]
    found += [p for pattern in LEGACY_FILES for p in workdir.glob(pattern)]
    return sorted(set(found))


def folder_usage(workdir: str | Path) -> FolderUsage:
    """Bytes of ``workdir`` by part (see :class:`FolderUsage`)."""
    workdir = Path(workdir)
    manifest = cache.read_manifest(workdir)
    current = manifest.get("data") if manifest else None
    usage = FolderUsage()
    leftovers = set(_temporary(workdir))
    for path in workdir.iterdir() if workdir.is_dir() else []:
        size = _size(path)
        if path.name == current:
            crops = _size(path / CROPS_NAME)
            usage.crops += crops
            usage.analysis += size - crops
        elif path.name == cache.BUILDING_NAME:
            usage.interrupted += size
        elif path in leftovers or path.name.startswith(cache.DATA_PREFIX):
            usage.leftovers += size
        else:
            usage.other += size
    return usage


def clean_workdir(workdir: str | Path, crops: bool = False) -> CleanReport:
    """Remove what a finished take does not need (see the module docstring); returns the report."""
    workdir = Path(workdir)
    if not workdir.is_dir():
        raise InputError(f"{workdir}: no such work folder; give the folder `facepersona analyze --out` wrote")
    report = CleanReport(before=folder_usage(workdir))
    with workdir_lock(workdir, "clean"):
        building = workdir / cache.BUILDING_NAME
        if building.exists():
            shutil.rmtree(building)
            report.removed.append(building)
        report.removed += remove_unreferenced(workdir)
        for path in _temporary(workdir):
            path.unlink(missing_ok=True)
            report.removed.append(path)
        if crops:
            report.removed += _remove_crops(workdir)
    report.after = folder_usage(workdir)
    return report


def _remove_crops(workdir: Path) -> list[Path]:
    """Delete the current analysis's crops and mark the manifest so loaders say so."""
    manifest = cache.read_manifest(workdir)
    if manifest is None:
        return []
    crops = workdir / cache.data_dir_name(manifest, workdir / cache.MANIFEST_NAME) / CROPS_NAME
    if not crops.exists():
        return []
    cache.write_json_atomic(workdir / cache.MANIFEST_NAME, {**manifest, "crops_removed": True})
    crops.unlink()
    return [crops]
