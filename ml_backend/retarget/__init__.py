"""bpy-free retargeting by shape-key name: normalisation, matching rules and user presets.

``match_channels(motion.names, shape_key_names, preset=None)`` returns a
:class:`MatchResult` whose ``apply(motion.weights)`` gives one curve per target
shape key.  See :mod:`.match` for the rules and ``docs/formats.md`` for presets.
"""

from .match import SPLIT_MERGE_BASES, Ambiguity, ChannelPair, MatchResult, match_channels
from .names import NormalizedName, common_prefix, normalize
from .presets import Preset, PresetTarget, load_preset, save_preset

__all__ = [
    "SPLIT_MERGE_BASES",
    "Ambiguity",
    "ChannelPair",
    "MatchResult",
    "NormalizedName",
    "Preset",
    "PresetTarget",
    "common_prefix",
    "load_preset",
    "match_channels",
    "normalize",
    "save_preset",
]
