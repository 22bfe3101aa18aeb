"""Fuzzed persona loading: whatever the bytes, load() raises FormatError or returns a valid Persona.

Truncations and bit flips of every format, personas included, are in test_damaged_inputs.py;
here hypothesis mutates the persona's own structure (bytes, manifest fields, members).
"""

from __future__ import annotations

import json
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from damage import Damage, problem_with
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_persona import make_persona

from ml_backend.formats import persona as P

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
_WORK = Path(tempfile.mkdtemp(prefix="persona-fuzz-"))
_GOOD = P.save(make_persona(vertices=6, size=4, mask_size=2), _WORK / "good.persona").read_bytes()
with zipfile.ZipFile(_WORK / "good.persona") as _archive:
    _MANIFEST = json.loads(_archive.read("manifest.json"))
    _MEMBERS = {i.filename: _archive.read(i.filename) for i in _archive.infolist()}

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**40), 2**40) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=10,
)


def _load_bytes(data: bytes) -> None:
    """P.load on ``data`` returns a Persona or raises a one-line error naming the file."""
    path = _WORK / "fuzz.persona"
    path.write_bytes(data)
    damage = Damage("fuzz", 0, data)
    problem = problem_with(
        lambda: P.load(path), damage, path.name, lambda _d, result: isinstance(result, P.Persona)
    )
    assert problem is None, problem


@FUZZ
@given(st.binary(max_size=2048))
def test_random_bytes(data: bytes):
    _load_bytes(data)


@FUZZ
@given(st.lists(st.tuples(st.integers(0, len(_GOOD) - 1), st.integers(0, 255)), min_size=1, max_size=8))
def test_byte_mutations(edits):
    data = bytearray(_GOOD)
    for position, value in edits:
        data[position] = value
    _load_bytes(bytes(data))


def _manifest_paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _manifest_paths(value, (*prefix, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield from _manifest_paths(value, (*prefix, index))


_PATHS = [p for p in _manifest_paths(_MANIFEST) if p]


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(_PATHS), json_values, st.booleans()), min_size=1, max_size=4))
def test_mutated_manifests(mutations):
    manifest = json.loads(json.dumps(_MANIFEST))
    for path, value, delete in mutations:
        node = manifest
        try:
            for key in path[:-1]:
                node = node[key]
            if delete and isinstance(node, dict):
                node.pop(path[-1], None)
            else:
                node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    out = _WORK / "manifest-fuzz.persona"
    with zipfile.ZipFile(out, "w") as archive:
        for name, data in _MEMBERS.items():
            archive.writestr(name, json.dumps(manifest) if name == "manifest.json" else data)
    _load_bytes(out.read_bytes())


@FUZZ
@given(st.sampled_from(sorted(n for n in _MEMBERS if n.endswith(".npy"))), st.binary(max_size=256))
def test_replaced_members(name: str, payload: bytes):
    out = _WORK / "member-fuzz.persona"
    with zipfile.ZipFile(out, "w") as archive:
        for member, data in _MEMBERS.items():
            archive.writestr(member, payload if member == name else data)
    _load_bytes(out.read_bytes())


def test_fuzz_fixture_is_loadable():
    persona = P.load(_WORK / "good.persona")
    assert persona.num_vertices == 6
    assert np.isfinite(persona.evaluate(np.ones(persona.num_blendshapes))).all()
