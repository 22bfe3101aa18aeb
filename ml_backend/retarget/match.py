"""Match motion channels (sources) to a rig's shape keys (targets) by name, without bpy.

Rules, in priority order; each pairs only what earlier rules left free:

1. ``preset``: the user's explicit mapping (with gains) for the sources it lists.
2. ``exact``: identical names.
3. ``case``: identical ignoring letter case.
4. ``normalised`` / ``alias``: identical keys after :func:`~.names.normalize`
   (side conventions, case styles, prefixes; ``alias`` when the CC4/VRM alias table was used).
5. ``split``: a central source (``browInnerUp``) drives both halves of a target pair
   (``browInnerUp_L``, ``browInnerUp_R``) at gain 1, when the rig has no central shape.
6. ``merge``: a free source Left/Right pair drives a central target with the mean (gain 1/2
   each), when the rig has no halves.  Split/merge apply only to :data:`SPLIT_MERGE_BASES`.

Safety: a target is never driven by two sources unless a preset says so (and that is
warned about).  When two free targets (or two free sources) compete for one key in a
rule, nothing is paired for it and the ambiguity is reported; a preset entry resolves it.
"""

from __future__ import annotations

import os
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..errors import InputError
from ..model.arkit import ARKIT_52
from .names import NormalizedName, common_prefix, normalize
from .presets import Preset, load_preset

SPLIT_MERGE_BASES: frozenset[str] = frozenset(
    {normalize(n).key_base for n in ARKIT_52 if not n.endswith(("Left", "Right"))}
    | {"eyeblink", "eyelookup", "eyelookdown"}
)
"""Key bases that exist both as one shape and as a Left/Right pair: the symmetric ARKit
channels (browInnerUp, cheekPuff, jawOpen, mouthFunnel, ...) plus eye blink/look up/down
(VRM's ``blink``/``lookUp``/``lookDown`` are both-eye shapes).  Directional pairs such as
jawLeft/jawRight are deliberately excluded: their mean is not a shape."""

RULES = ("preset", "exact", "case", "normalised", "alias", "split", "merge")


class ChannelPair(NamedTuple):
    """``target = gain * source`` found by ``rule``; unpacks as ``(source, target, gain, rule)``."""

    source: str
    target: str
    gain: float
    rule: str


@dataclass(frozen=True)
class Ambiguity:
    """``name`` (a source or a target, per ``kind``) had several equally good partners under ``rule``."""

    kind: str
    name: str
    candidates: tuple[str, ...]
    rule: str


@dataclass(frozen=True)
class MatchResult:
    """The outcome of :func:`match_channels`."""

    source_names: tuple[str, ...]
    target_names: tuple[str, ...]
    pairs: tuple[ChannelPair, ...]
    unmatched_sources: tuple[str, ...]
    unmatched_targets: tuple[str, ...]
    ambiguities: tuple[Ambiguity, ...]
    warnings: tuple[str, ...]

    @property
    def matched_targets(self) -> tuple[str, ...]:
        """Targets driven by at least one source, in target order."""
        driven = {p.target for p in self.pairs}
        return tuple(t for t in self.target_names if t in driven)

    def mapping(self) -> dict[str, tuple[str, float, str]]:
        """``{target: (source, gain, rule)}`` for targets with exactly one source."""
        count: dict[str, int] = defaultdict(int)
        for p in self.pairs:
            count[p.target] += 1
        return {p.target: (p.source, p.gain, p.rule) for p in self.pairs if count[p.target] == 1}

    def matrix(self) -> np.ndarray:
        """``(K_target, K_source)`` float32: ``target_weights = matrix @ source_weights``."""
        rows = {n: i for i, n in enumerate(self.target_names)}
        cols = {n: i for i, n in enumerate(self.source_names)}
        out = np.zeros((len(self.target_names), len(self.source_names)), np.float32)
        for p in self.pairs:
            out[rows[p.target], cols[p.source]] += p.gain
        return out

    def apply(self, weights: np.ndarray) -> dict[str, np.ndarray]:
        """Source weights ``(T, K_source)`` (columns in ``source_names`` order) -> ``{target: (T,)}``.

        Only matched targets appear.  Values are not clipped (gains may exceed 1).
        """
        w = np.asarray(weights, dtype=np.float32)
        if w.ndim != 2 or w.shape[1] != len(self.source_names):
            raise InputError(
                f"weights have shape {w.shape}, expected (T, K_source={len(self.source_names)}) "
                "with columns in source_names order"
            )
        driven = self.matrix() @ w.T
        rows = {n: i for i, n in enumerate(self.target_names)}
        return {t: np.ascontiguousarray(driven[rows[t]]) for t in self.matched_targets}

    def report(self) -> str:
        """Readable summary: what matched by which rule, what did not, and warnings."""
        lines = [
            f"Retarget: {len(self.source_names) - len(self.unmatched_sources)}/{len(self.source_names)} "
            f"source channels drive {len(self.matched_targets)}/{len(self.target_names)} target shape keys."
        ]
        for rule in RULES:
            chosen = [p for p in self.pairs if p.rule == rule]
            if chosen:
                lines.append(f"{rule} ({len(chosen)}):")
                lines.extend(
                    f"  {p.source} -> {p.target}" + ("" if p.gain == 1.0 else f" x{p.gain:g}") for p in chosen
                )
        for title, names in (
            ("unmatched sources", self.unmatched_sources),
            ("unmatched targets", self.unmatched_targets),
        ):
            lines.append(f"{title} ({len(names)}): {', '.join(names) if names else '-'}")
        if self.warnings:
            lines.append(f"warnings ({len(self.warnings)}):")
            lines.extend(f"  {w}" for w in self.warnings)
        return "\n".join(lines)


class _Matcher:
    """Mutable state of one matching run."""

    def __init__(self, sources: tuple[str, ...], targets: tuple[str, ...]) -> None:
        self.sources = sources
        self.targets = targets
        self.free_sources: dict[str, None] = dict.fromkeys(sources)  # ordered sets
        self.free_targets: dict[str, None] = dict.fromkeys(targets)
        self.pairs: list[ChannelPair] = []
        self.owner: dict[str, str] = {}
        self.ambiguities: list[Ambiguity] = []
        self.warnings: list[str] = []
        source_prefix, target_prefix = common_prefix(sources), common_prefix(targets)
        for what, prefix in (("source", source_prefix), ("target", target_prefix)):
            if prefix:
                self.warnings.append(
                    f"note: ignoring the prefix {'_'.join(prefix)!r} shared by most {what} names"
                )
        self.source_norm: dict[str, NormalizedName] = {n: normalize(n, source_prefix) for n in sources}
        self.target_norm: dict[str, NormalizedName] = {n: normalize(n, target_prefix) for n in targets}

    def take(self, source: str, target: str, gain: float, rule: str) -> None:
        self.pairs.append(ChannelPair(source, target, gain, rule))
        self.owner.setdefault(target, source)
        self.free_targets.pop(target, None)

    def done_source(self, source: str) -> None:
        self.free_sources.pop(source, None)

    def blocked(self, source: str, target: str, rule: str) -> None:
        self.warnings.append(
            f"{source!r} would match {target!r} ({rule}) but {target!r} is already driven by "
            f"{self.owner[target]!r}; add a preset entry to choose"
        )

    def one_to_one(self, rule: str, source_key: Any, target_key: Any) -> None:
        """Pair free sources and free targets whose keys agree, reporting contention."""
        free_by_key: dict[str, list[str]] = defaultdict(list)
        for target in self.free_targets:
            key = target_key(target)
            if key:
                free_by_key[key].append(target)
        taken_by_key: dict[str, list[str]] = defaultdict(list)
        for target in self.owner:
            key = target_key(target)
            if key:
                taken_by_key[key].append(target)
        wanted: dict[str, list[str]] = defaultdict(list)
        for source in self.free_sources:
            key = source_key(source)
            if not key:
                continue
            if key in free_by_key:
                wanted[key].append(source)
            elif key in taken_by_key:
                for target in taken_by_key[key]:
                    if self.owner[target] != source:
                        self.blocked(source, target, rule)
        for key, sources in wanted.items():
            targets = free_by_key[key]
            if len(targets) > 1:
                for source in sources:
                    self.ambiguities.append(Ambiguity("source", source, tuple(targets), rule))
                    self.warnings.append(
                        f"{source!r} matches several targets ({rule}): {', '.join(targets)}; none was "
                        "driven, add a preset entry to choose"
                    )
                continue
            if len(sources) > 1:
                self.ambiguities.append(Ambiguity("target", targets[0], tuple(sources), rule))
                self.warnings.append(
                    f"target {targets[0]!r} matches several sources ({rule}): {', '.join(sources)}; none "
                    "was used, add a preset entry to choose"
                )
                continue
            source, target = sources[0], targets[0]
            chosen = rule
            if rule == "normalised" and (self.source_norm[source].alias or self.target_norm[target].alias):
                chosen = "alias"
            self.take(source, target, 1.0, chosen)
            self.done_source(source)

    def apply_preset(self, preset: Preset) -> None:
        by_lower: dict[str, list[str]] = defaultdict(list)
        for target in self.targets:
            by_lower[target.lower()].append(target)
        for source, entries in preset.channels.items():
            if source not in self.sources:
                self.warnings.append(f"preset source {source!r} is not in the motion; entry ignored")
                continue
            for entry in entries:
                target = entry.target
                if target not in self.targets:
                    candidates = by_lower.get(target.lower(), [])
                    if len(candidates) != 1:
                        self.warnings.append(
                            f"preset target {target!r} (for {source!r}) is not on the rig; ignored"
                        )
                        continue
                    target = candidates[0]
                if target in self.owner:
                    self.warnings.append(
                        f"preset drives {target!r} from both {self.owner[target]!r} and {source!r}; "
                        "their weighted values add"
                    )
                self.take(source, target, entry.gain, "preset")
            self.done_source(source)

    def split(self) -> None:
        halves: dict[str, dict[str, str]] = defaultdict(dict)
        for target in self.free_targets:
            n = self.target_norm[target]
            if n.key_base in SPLIT_MERGE_BASES and n.key.endswith(("|L", "|R")):
                halves[n.key_base].setdefault(n.key[-1], target)
        for source in list(self.free_sources):
            n = self.source_norm[source]
            if n.key == f"{n.key_base}|" and n.key_base in halves:
                for side in sorted(halves[n.key_base]):
                    self.take(source, halves[n.key_base][side], 1.0, "split")
                del halves[n.key_base]
                self.done_source(source)

    def merge(self) -> None:
        sided: dict[str, list[str]] = defaultdict(list)
        for source in self.free_sources:
            n = self.source_norm[source]
            if n.key_base in SPLIT_MERGE_BASES and n.key.endswith(("|L", "|R")):
                sided[n.key_base].append(source)
        for target in list(self.free_targets):
            n = self.target_norm[target]
            group = sided.get(n.key_base, [])
            if n.key != f"{n.key_base}|" or not group:
                continue
            sides = sorted(self.source_norm[s].key[-1] for s in group)
            if sides != ["L", "R"]:
                self.warnings.append(
                    f"target {target!r} would merge a Left/Right source pair but the free sources are "
                    f"{', '.join(group)}; not driven, add a preset entry to choose"
                )
                continue
            for source in group:
                self.take(source, target, 1.0 / len(group), "merge")
                self.done_source(source)
            del sided[n.key_base]

    def report_shadowed(self) -> None:
        """Warn about free targets that normalise like a driven one (likely duplicates)."""
        driven_by_key: dict[str, str] = {}
        for pair in self.pairs:
            key = self.target_norm[pair.target].key
            if key:
                driven_by_key.setdefault(key, pair.target)
        for target in self.free_targets:
            twin = driven_by_key.get(self.target_norm[target].key)
            if twin is not None:
                self.warnings.append(
                    f"target {target!r} normalises like {twin!r} (driven by {self.owner[twin]!r}) and was left "
                    "undriven; add a preset entry to drive it too"
                )

    def result(self) -> MatchResult:
        driven_sources = {p.source for p in self.pairs}
        return MatchResult(
            source_names=self.sources,
            target_names=self.targets,
            pairs=tuple(self.pairs),
            unmatched_sources=tuple(s for s in self.sources if s not in driven_sources),
            unmatched_targets=tuple(self.free_targets),
            ambiguities=tuple(self.ambiguities),
            warnings=tuple(self.warnings),
        )


def _names(values: Sequence[str], what: str) -> tuple[str, ...]:
    if isinstance(values, str) or not all(isinstance(v, str) and v for v in values):
        raise InputError(f"{what} must be a sequence of non-empty strings")
    names = tuple(values)
    duplicates = sorted(n for n, c in Counter(names).items() if c > 1)
    if duplicates:
        raise InputError(f"{what} contain duplicates: {', '.join(duplicates)}")
    return names


def _preset(preset: Preset | Mapping[str, Any] | str | os.PathLike[str] | None) -> Preset | None:
    if preset is None or isinstance(preset, Preset):
        return preset
    if isinstance(preset, Mapping):
        return Preset.from_dict(preset)
    return load_preset(preset)


def match_channels(
    source_names: Sequence[str],
    target_names: Sequence[str],
    preset: Preset | Mapping[str, Any] | str | os.PathLike[str] | None = None,
) -> MatchResult:
    """Match motion channels to rig shape keys (module docstring for the rules).

    ``preset``: a :class:`Preset`, its parsed JSON, or a path to a preset file.
    """
    matcher = _Matcher(_names(source_names, "source names"), _names(target_names, "target names"))
    resolved = _preset(preset)
    if resolved is not None:
        matcher.apply_preset(resolved)
    matcher.one_to_one("exact", str, str)
    matcher.one_to_one("case", str.lower, str.lower)
    matcher.one_to_one(
        "normalised", lambda name: matcher.source_norm[name].key, lambda name: matcher.target_norm[name].key
    )
    matcher.split()
    matcher.merge()
    matcher.report_shadowed()
    return matcher.result()
