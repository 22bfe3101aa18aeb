"""The parsing-region polygons over MediaPipe landmark indices."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ml_backend.errors import FormatError
from ml_backend.model.parsing_regions import (
    NOSE_OUTLINE,
    NUM_LANDMARKS,
    PAINT_ORDER,
    _topology,
    order_edges,
    polygon_from_two_chains,
    region_polygons,
    split_loop,
)
from ml_backend.model.regions import Region


def _edge_set(edges) -> set[frozenset[int]]:
    return {frozenset(map(int, e)) for e in edges}


def _ring_edges(ring: np.ndarray) -> set[frozenset[int]]:
    return {frozenset((int(a), int(b))) for a, b in zip(ring, np.roll(ring, -1), strict=True)}


def test_every_region_but_background_in_paint_order():
    polygons = region_polygons()
    assert tuple(polygons) == PAINT_ORDER
    assert set(polygons) == set(Region) - {Region.BACKGROUND}
    assert next(iter(polygons)) is Region.SKIN and list(polygons)[-1] is Region.MOUTH_INTERIOR


def test_polygons_are_valid_index_rings():
    for region, polys in region_polygons().items():
        for ring in polys:
            assert ring.dtype == np.int64 and ring.ndim == 1 and len(ring) >= 3, region
            assert ring.min() >= 0 and ring.max() < NUM_LANDMARKS
            assert len(set(ring.tolist())) == len(ring), f"{region.name} repeats a vertex"
            assert not ring.flags.writeable


def test_feature_loops_trace_mediapipe_edges_exactly():
    topo = _topology()
    polygons = region_polygons()
    assert _ring_edges(polygons[Region.SKIN][0]) == _edge_set(topo["FACEMESH_FACE_OVAL"])
    left_eye, right_eye = polygons[Region.EYES]
    assert _ring_edges(left_eye) == _edge_set(topo["FACEMESH_LEFT_EYE"])
    assert _ring_edges(right_eye) == _edge_set(topo["FACEMESH_RIGHT_EYE"])
    for ring, name in zip(polygons[Region.BROWS], ("LEFT", "RIGHT"), strict=True):
        brow_edges = _edge_set(topo[f"FACEMESH_{name}_EYEBROW"])
        # The ring holds both edge chains plus two closing edges (inner and outer brow end).
        assert brow_edges <= _ring_edges(ring) and len(_ring_edges(ring) - brow_edges) == 2


def test_brow_closing_edges_join_matching_ends():
    # MediaPipe lists both brow edges outer -> inner: 276/300 outer, 285/336 inner (left brow).
    left = region_polygons()[Region.BROWS][0]
    extra = _ring_edges(left) - _edge_set(_topology()["FACEMESH_LEFT_EYEBROW"])
    assert extra == {frozenset((285, 336)), frozenset((276, 300))}


def test_lips_split_into_upper_lower_and_interior():
    polygons = region_polygons()
    upper, lower, inner = (
        polygons[r][0] for r in (Region.UPPER_LIP, Region.LOWER_LIP, Region.MOUTH_INTERIOR)
    )
    lip_edges = _edge_set(_topology()["FACEMESH_LIPS"])
    assert _ring_edges(inner) <= lip_edges and len(inner) == 20
    assert 0 in upper and 13 in upper and 17 in lower and 14 in lower
    assert 0 not in lower and 17 not in upper
    # Both halves together cover every lip edge; they share only the four corner landmarks.
    assert lip_edges <= _ring_edges(upper) | _ring_edges(lower)
    assert set(upper.tolist()) & set(lower.tolist()) == {61, 291, 78, 308}


def test_nose_outline_symmetric_and_disjoint_from_other_features():
    nose = region_polygons()[Region.NOSE][0]
    assert tuple(nose.tolist()) == NOSE_OUTLINE
    others = set()
    for region in (Region.BROWS, Region.EYES, Region.UPPER_LIP, Region.LOWER_LIP):
        for ring in region_polygons()[region]:
            others |= set(ring.tolist())
    assert not (set(NOSE_OUTLINE) & others)


@given(st.integers(min_value=3, max_value=40), st.integers(min_value=0, max_value=10_000))
def test_order_edges_recovers_shuffled_loop(n, seed):
    rng = np.random.default_rng(seed)
    vertices = rng.permutation(500)[:n]
    edges = np.stack([vertices, np.roll(vertices, -1)], axis=1)
    edges = edges[rng.permutation(n)]
    flip = rng.random(n) < 0.5
    edges[flip] = edges[flip][:, ::-1]
    chains = order_edges(edges)
    assert len(chains) == 1 and chains[0].closed
    assert _ring_edges(chains[0].indices) == _edge_set(edges)


def test_order_edges_open_chains_and_branching():
    chains = order_edges([[5, 6], [1, 2], [2, 3], [6, 7]])
    assert [c.indices.tolist() for c in chains] == [[1, 2, 3], [5, 6, 7]]
    assert not any(c.closed for c in chains)
    with pytest.raises(FormatError, match="branches"):
        order_edges([[0, 1], [0, 2], [0, 3]])


def test_split_and_join_roundtrip():
    loop = np.array([10, 11, 12, 13, 14, 15])
    first, second = split_loop(loop, 11, 14)
    assert first.tolist() == [11, 12, 13, 14] and second.tolist() == [11, 10, 15, 14]
    ring = polygon_from_two_chains(first, second)
    assert _ring_edges(ring) == _ring_edges(loop)
