"""User mapping presets for retargeting: a small versioned JSON file.

Format (see ``docs/formats.md``)::

    {"format": "facepersona.retarget_preset", "version": 1,
     "channels": {"jawOpen": [{"target": "Jaw_Open", "gain": 1.2}],
                  "browInnerUp": [{"target": "BrowsUp_L"}, {"target": "BrowsUp_R"}],
                  "tongueOut": []}}

A source listed in the preset is mapped exactly as written and never
auto-matched; an empty list leaves that source unmapped on purpose.  ``gain``
defaults to 1.0.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, BinaryIO

from ..errors import FormatError, InputError
from ..formats.npzio import atomic_write

PRESET_FORMAT = "facepersona.retarget_preset"
PRESET_VERSION = 1
MAX_PRESET_BYTES = 1 << 22
MAX_GAIN = 100.0
"""Largest |gain| accepted; beyond it a preset is almost certainly mistyped."""


@dataclass(frozen=True)
class PresetTarget:
    """One target of a preset entry: shape-key name and gain (target value = gain * source weight)."""

    target: str
    gain: float = 1.0


@dataclass(frozen=True)
class Preset:
    """Explicit source -> targets mapping; ``channels[source]`` is a tuple of :class:`PresetTarget`."""

    channels: Mapping[str, tuple[PresetTarget, ...]]

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", MappingProxyType(dict(self.channels)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], label: str = "preset") -> Preset:
        """Validate parsed JSON; raises :class:`InputError` naming the bad entry."""
        if not isinstance(data, Mapping):
            raise InputError(f"{label}: a preset must be a JSON object")
        if data.get("format") != PRESET_FORMAT:
            raise InputError(f"{label}: format must be {PRESET_FORMAT!r}, got {data.get('format')!r}")
        version = data.get("version")
        if version != PRESET_VERSION or isinstance(version, bool):
            raise InputError(
                f"{label}: preset version {version!r} is not supported (expected {PRESET_VERSION}); "
                "update FacePersona or rewrite the preset"
            )
        raw = data.get("channels")
        if not isinstance(raw, Mapping):
            raise InputError(f"{label}: 'channels' must be an object mapping source names to target lists")
        channels: dict[str, tuple[PresetTarget, ...]] = {}
        for source, entries in raw.items():
            if not isinstance(source, str) or not source:
                raise InputError(f"{label}: channel names must be non-empty strings")
            if not isinstance(entries, list):
                raise InputError(
                    f"{label}: channels[{source!r}] must be a list of {{'target', 'gain'}} objects"
                )
            targets = []
            for entry in entries:
                if (
                    not isinstance(entry, Mapping)
                    or not isinstance(entry.get("target"), str)
                    or not entry["target"]
                ):
                    raise InputError(
                        f"{label}: channels[{source!r}] entries need a non-empty 'target' string"
                    )
                gain = entry.get("gain", 1.0)
                if isinstance(gain, bool) or not isinstance(gain, int | float) or not math.isfinite(gain):
                    raise InputError(f"{label}: channels[{source!r}] gain {gain!r} must be a finite number")
                if abs(gain) > MAX_GAIN:
                    raise InputError(f"{label}: channels[{source!r}] gain {gain} exceeds +-{MAX_GAIN}")
                unknown = set(entry) - {"target", "gain"}
                if unknown:
                    raise InputError(f"{label}: channels[{source!r}] has unknown key(s) {sorted(unknown)}")
                targets.append(PresetTarget(entry["target"], float(gain)))
            names = [t.target for t in targets]
            if len(set(names)) != len(names):
                raise InputError(f"{label}: channels[{source!r}] lists a target twice")
            channels[source] = tuple(targets)
        return cls(channels)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form written by :func:`save_preset`."""
        return {
            "format": PRESET_FORMAT,
            "version": PRESET_VERSION,
            "channels": {
                s: [{"target": t.target, "gain": t.gain} for t in targets]
                for s, targets in self.channels.items()
            },
        }


def load_preset(path: str | os.PathLike[str]) -> Preset:
    """Read and validate a preset file; raises :class:`FormatError`."""
    target = Path(path)
    if not target.is_file():
        raise InputError(f"preset file {target} does not exist; check the path")
    if target.stat().st_size > MAX_PRESET_BYTES:
        raise FormatError(f"{target}: too large for a retarget preset")
    try:
        data = json.loads(target.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise FormatError(f"{target}: not valid JSON ({error}); fix the preset file") from None
    try:
        return Preset.from_dict(data, str(target))
    except InputError as error:
        raise FormatError(str(error)) from None


def save_preset(preset: Preset, path: str | os.PathLike[str]) -> Path:
    """Write ``preset`` as JSON, atomically."""
    payload = (json.dumps(preset.to_dict(), indent=2, allow_nan=False) + "\n").encode("utf-8")

    def write(handle: BinaryIO) -> None:
        handle.write(payload)

    return atomic_write(path, write)
