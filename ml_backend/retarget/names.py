"""Convention-aware normalisation of shape-key names into comparable keys (no bpy).

A name goes through: namespace removal (``Head:`` / ``Mesh|``), glTF-style group
prefixes (``blendShape1.``, ``Face_Blendshape.``), word prefixes (``BS_``,
``ShapeKey_``...), tokenisation (camelCase, PascalCase, snake_case, kebab-case,
dots, spaces), side extraction (``Left``/``Right``/``L``/``R`` as prefix, suffix
or infix, e.g. ``_L``, ``.R``, ``L_``, ``EyeBlinkLeft``, ``Eye_L_Look_Down``) and
the alias table below.  The result is a key ``"<words>|<side>"`` (words
concatenated, lowercase) such as ``"eyeblink|L"``: ``eyeBlinkLeft``, ``eyeBlink_L``, ``EyeBlinkLeft``,
``Eye_Blink_L``, ``eye-blink.L`` and ``blendShape1.eyeBlinkLeft`` all share it.

Sides are the *subject's* (ARKit ``...Left`` = subject's left = CC4 ``_L``).
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

SIDE_TOKENS: dict[str, str] = {"l": "L", "left": "L", "r": "R", "right": "R"}
"""Tokens that name a side, and the side they name."""

_NAMESPACE = re.compile(r"^.*[:|]")
_WORD_PREFIX = re.compile(
    r"^(?:blend[_\- ]?shapes?\d*|bs|shape[_\- ]?keys?|shapes?|sk|morph[_\- ]?targets?|morphs?|arkit|facs|"
    r"face[_\- ]?blend[_\- ]?shapes?|[a-z]\d{2,3})[_\-. ]+",
    re.IGNORECASE,
)
"""Word prefixes dropped from the front (repeatedly): ``BS_``, ``ShapeKey_``, ``Morph_``, ``ARKit_``,
``facs_`` (Daz FACS sets), and numbered codes such as CC3's ``A01_`` / ``T01_`` ARKit-profile names."""
_SEPARATORS = re.compile(r"[\s_\-.]+")
_WORDS = re.compile(r"[A-Z]+(?=[A-Z][a-z]|\d|\b)|[A-Z]?[a-z]+|[A-Z]+|\d+")

# Alias tables.  Keys are lowercase words joined by "_".
#
# Character Creator 4 (Reallusion) standard facial profile, ARKit equivalents as in
# Reallusion's ARKit/LIVE FACE mapping for CC3+/CC4 characters: most CC4 names already
# normalise to the ARKit key (Eye_Blink_L, Eye_Squint_L, Eye_Wide_L, Eye_L_Look_Down,
# Eye_L_Look_Up, Jaw_Open, Jaw_Forward, Jaw_L, Mouth_L, Mouth_Smile_L, Mouth_Frown_L,
# Mouth_Dimple_L, Mouth_Stretch_L, Mouth_Press_L, Mouth_Shrug_Upper, Mouth_Close,
# Mouth_Pucker, Mouth_Funnel, Nose_Sneer_L, Tongue_Out, Cheek_Puff_L/R = split cheekPuff);
# only the ones spelled differently are listed.  Mouth_Smile_Sharp_L has no ARKit
# equivalent and is deliberately absent.
#
# VRM: VRM 1.0 expression presets blink/blinkLeft/blinkRight/lookUp/lookDown, VRM 0.x
# Blink/Blink_L/Blink_R/LookUp/LookDown and VRoid's Fcl_EYE_Close(_L/_R).  VRM's
# blinkLeft is the subject's left eye like ARKit's.  Visemes (aa, Fcl_MTH_A) and
# emotions (happy, Joy) have no single ARKit equivalent and are not aliased.

FULL_ALIASES: dict[str, str] = {
    # CC4 eye looks name the eye, then the direction (both as L/R): in = toward the nose.
    "eye_l_look_l": "eye_look_out|L",
    "eye_l_look_r": "eye_look_in|L",
    "eye_r_look_r": "eye_look_out|R",
    "eye_r_look_l": "eye_look_in|R",
}
"""Whole-name aliases (side tokens included) -> canonical key."""

BASE_ALIASES: dict[str, str] = {
    # CC4
    "brow_raise_inner": "brow_inner_up",
    "brow_raise_outer": "brow_outer_up",
    "brow_drop": "brow_down",
    "cheek_raise": "cheek_squint",
    "mouth_down_lower": "mouth_lower_down",
    "mouth_up_upper": "mouth_upper_up",
    "mouth_roll_in_upper": "mouth_roll_upper",
    "mouth_roll_in_lower": "mouth_roll_lower",
    # VRM 1.0 / VRM 0.x / VRoid
    "blink": "eye_blink",
    "eye_close": "eye_blink",
    "fcl_eye_close": "eye_blink",
    "look_up": "eye_look_up",
    "look_down": "eye_look_down",
}
"""Aliases of the side-free words; the side found in the name is kept."""


@dataclass(frozen=True)
class NormalizedName:
    """One name after normalisation.

    Attributes:
        raw: the name as given.
        stripped: after namespace and prefix removal.
        tokens: lowercase words, side words included.
        base: side-free words joined by "_" (before aliasing).
        side: "L", "R" or "" (central / no side).
        key: canonical ``"<words>|<side>"`` (words concatenated) after aliasing; "" when empty.
        alias: True when the alias table produced the key.
    """

    raw: str
    stripped: str
    tokens: tuple[str, ...]
    base: str
    side: str
    key: str
    alias: bool

    @property
    def key_base(self) -> str:
        """The words part of :attr:`key`."""
        return self.key.partition("|")[0]


def strip_decorations(name: str) -> str:
    """Remove namespaces (``a:b``, ``a|b``), dotted group prefixes and word prefixes such as ``BS_``.

    A dotted prefix is dropped only when what follows is a real name, so ``eyeBlink.L`` and
    Blender duplicates such as ``jawOpen.001`` keep their suffix.
    """
    text = _NAMESPACE.sub("", name.strip())
    parts = text.split(".")
    body = len(parts) - 1
    while body > 0 and (parts[body].lower() in SIDE_TOKENS or parts[body].isdigit() or not parts[body]):
        body -= 1
    text = ".".join(parts[body:])
    while True:
        shorter = _WORD_PREFIX.sub("", text, count=1)
        if shorter == text or not shorter:
            break
        text = shorter
    return text


def tokenize(name: str) -> tuple[str, ...]:
    """Lowercase words of ``name``: splits separators and camel/Pascal case (``eyeBlinkL`` -> eye, blink, l)."""
    words: list[str] = []
    for chunk in _SEPARATORS.split(name):
        words.extend(w.lower() for w in _WORDS.findall(chunk))
    return tuple(words)


def _split_side(tokens: tuple[str, ...]) -> tuple[tuple[str, ...], str]:
    sides = {SIDE_TOKENS[t] for t in tokens if t in SIDE_TOKENS}
    if not sides and tokens:
        # An all-lowercase run such as "eyeblinkleft" carries its side glued to the last word.
        last = tokens[-1]
        for word in ("left", "right"):
            if last.endswith(word) and len(last) > len(word) + 1:
                return (*tokens[:-1], last[: -len(word)]), SIDE_TOKENS[word]
    if len(sides) != 1:
        return tokens, ""
    return tuple(t for t in tokens if t not in SIDE_TOKENS), sides.pop()


def _compact(words: str) -> str:
    """Drop word separators so "eye_blink", "eyeblink" and "eye_Blink" compare equal."""
    return words.replace("_", "")


_FULL = {
    _compact(k): v.replace(v.partition("|")[0], _compact(v.partition("|")[0]), 1)
    for k, v in FULL_ALIASES.items()
}
_BASE = {_compact(k): _compact(v) for k, v in BASE_ALIASES.items()}


SUFFIX_TOKENS = frozenset({"bs", "blendshape", "shape", "morph", "sk"})
"""Trailing words dropped (``eyeBlinkLeft_BS``, ``jawOpen_shape``), also before a final side word."""

FACE_WORDS = frozenset(
    {"eye", "eyes", "eyelid", "eyelids", "eyebrow", "brow", "brows", "jaw", "mouth", "lip", "lips", "cheek",
     "cheeks", "nose", "nostril", "tongue", "teeth", "chin", "ear", "ears", "forehead", "neck", "blink"}
)  # fmt: skip
"""Words that start real shape names, so a rig-wide shared first word from this set is never a prefix."""

COMMON_PREFIX_SHARE = 0.5
COMMON_PREFIX_MIN_NAMES = 3
MAX_PREFIX_WORDS = 3
PREFIX_GROWTH_SHARE = 0.9


def _drop_suffixes(tokens: tuple[str, ...]) -> tuple[str, ...]:
    out = list(tokens)
    tail = [out.pop()] if len(out) > 1 and out[-1] in SIDE_TOKENS else []
    while len(out) > 1 and out[-1] in SUFFIX_TOKENS:
        out.pop()
    return (*out, *tail)


def common_prefix(names: Iterable[str]) -> tuple[str, ...]:
    """Leading words shared by most of a rig's names (``Head_``, ``GEO_face_``, ``Genesis8Female__``), or ().

    The first word qualifies when at least half of the multi-word names (and at least
    :data:`COMMON_PREFIX_MIN_NAMES`) start with it and it is not a face word (``mouth``,
    ``eye``...) or a side; the prefix then grows word by word (up to 3) while at least
    :data:`PREFIX_GROWTH_SHARE` of those names keep sharing it and the next word is not a face word.
    """
    token_lists = [tokenize(strip_decorations(n)) for n in names]
    longer = [t for t in token_lists if len(t) > 1]
    if len(longer) < COMMON_PREFIX_MIN_NAMES:
        return ()
    (first,), count = Counter(t[:1] for t in longer).most_common(1)[0]
    if first in FACE_WORDS or first in SIDE_TOKENS:
        return ()
    if count < COMMON_PREFIX_MIN_NAMES or count < COMMON_PREFIX_SHARE * len(longer):
        return ()
    prefix: tuple[str, ...] = (first,)
    while len(prefix) < MAX_PREFIX_WORDS:
        extended = Counter(
            t[: len(prefix) + 1] for t in longer if t[: len(prefix)] == prefix and len(t) > len(prefix) + 1
        )
        if not extended:
            break
        candidate, kept = extended.most_common(1)[0]
        if candidate[-1] in FACE_WORDS or candidate[-1] in SIDE_TOKENS or kept < PREFIX_GROWTH_SHARE * count:
            break
        prefix = candidate
    return prefix


def normalize(name: str, prefix: tuple[str, ...] = ()) -> NormalizedName:
    """Normalise one shape-key or channel name (see the module docstring).

    ``prefix``: leading words to drop when present (a rig's :func:`common_prefix`).
    """
    stripped = strip_decorations(name)
    tokens = tokenize(stripped)
    if prefix and tokens[: len(prefix)] == prefix and len(tokens) > len(prefix):
        tokens = tokens[len(prefix) :]
    tokens = _drop_suffixes(tokens)
    words, side = _split_side(tokens)
    base = "_".join(words)
    full = _FULL.get("".join(tokens))
    if full is not None:
        return NormalizedName(name, stripped, tokens, base, full.partition("|")[2], full, True)
    aliased = _BASE.get(_compact(base))
    key_base = aliased if aliased is not None else _compact(base)
    key = f"{key_base}|{side}" if key_base else ""
    return NormalizedName(name, stripped, tokens, base, side, key, aliased is not None)
