"""Face-parsing regions as polygons over MediaPipe's 468 FaceMesh landmark indices.

Both parsing maps of the paper's eq. 5 come from these polygons: the video front end
rasterizes them over each frame's detected landmarks (image parsing map), and the template
rasterizes the *same* polygons over the template's UV coordinates (UV parsing map T).  The
API is therefore pure: indices only, no coordinates, no rasterization.

Polygons are built from MediaPipe's own connection lists (``ml_backend/assets/
mediapipe_topology.json``: ``FACEMESH_FACE_OVAL``, ``..._LEFT/RIGHT_EYE``,
``..._LEFT/RIGHT_EYEBROW``, ``FACEMESH_LIPS``) plus one hand-picked nose outline
(:data:`NOSE_OUTLINE`).  "Left" is the subject's left, as in MediaPipe.

Paint order
-----------
:func:`region_polygons` returns a dict whose iteration order is the paint order
(:data:`PAINT_ORDER`); later regions overwrite earlier ones::

    SKIN (face oval) -> NOSE -> BROWS -> EYES -> UPPER_LIP -> LOWER_LIP -> MOUTH_INTERIOR

``MOUTH_INTERIOR`` is the inner-lip loop; it is painted last, so an open mouth shows as
interior and a closed one (zero-area loop) leaves the lips.  Everything outside the face
oval is ``BACKGROUND``.
"""

from __future__ import annotations

import json
from collections import defaultdict
from functools import cache
from importlib import resources
from typing import NamedTuple

import numpy as np

from ..errors import FormatError
from .regions import Region

TOPOLOGY_ASSET = "mediapipe_topology.json"
TOPOLOGY_FORMAT = "facepersona.mediapipe_topology"
TOPOLOGY_VERSION = 1
NUM_LANDMARKS = 468
"""FaceMesh landmarks without the 10 iris points."""

# Landmarks that pick halves of the lip loops (MediaPipe's canonical face model).
MOUTH_CORNER_OUTER = (61, 291)
"""Outer lip-loop corners: the subject's right, left mouth corner."""
MOUTH_CORNER_INNER = (78, 308)
"""Inner lip-loop corners: the subject's right, left."""
UPPER_LIP_OUTER_MID = 0
"""Top of the upper lip on the midline (on the outer loop's upper half)."""
UPPER_LIP_INNER_MID = 13
"""Bottom of the upper lip on the midline (on the inner loop's upper half)."""

NOSE_OUTLINE = (
    168,  # nasion, between the eyes
    351, 399, 437, 355, 279, 358,  # subject's left: bridge side, down to the ala
    327, 326, 2, 97, 98,  # under the alae through subnasale (2)
    129, 49, 126, 217, 174, 122,  # subject's right: ala back up to the bridge
)  # fmt: skip
"""Nose outline, clockwise on screen in a non-mirrored frontal image; bridge sides and alae.

Mirror pairs (left, right): 351/122, 399/174, 437/217, 355/126, 279/49, 358/129, 327/98,
326/97.
"""

PAINT_ORDER: tuple[Region, ...] = (
    Region.SKIN,
    Region.NOSE,
    Region.BROWS,
    Region.EYES,
    Region.UPPER_LIP,
    Region.LOWER_LIP,
    Region.MOUTH_INTERIOR,
)
"""Order in which polygons are painted; later ones overwrite earlier ones."""


class Chain(NamedTuple):
    """An ordered run of landmark indices; ``closed`` when the last index connects to the first."""

    indices: np.ndarray
    closed: bool


def order_edges(edges: list[list[int]] | np.ndarray) -> list[Chain]:
    """Order an undirected edge list (E, 2) into chains (open) and loops (closed).

    Every vertex must have degree 1 or 2 (a set of disjoint paths and cycles, as MediaPipe's
    connection lists are).  Open chains start at their smaller endpoint index; loops start at
    their smallest index and go toward its smaller neighbour, so the result is deterministic.
    Raises :class:`FormatError` on branching vertices.
    """
    neighbours: dict[int, list[int]] = defaultdict(list)
    for a, b in np.asarray(edges, dtype=np.int64).reshape(-1, 2).tolist():
        neighbours[a].append(b)
        neighbours[b].append(a)
    branching = sorted(v for v, n in neighbours.items() if len(n) > 2)
    if branching:
        raise FormatError(
            f"edge list branches at landmarks {branching}; expected disjoint paths and loops. "
            "Regenerate the topology with tools/fetch_mediapipe.py."
        )
    seen: set[int] = set()
    chains: list[Chain] = []
    endpoints = sorted(v for v, n in neighbours.items() if len(n) == 1)
    for start in endpoints + sorted(neighbours):
        if start in seen:
            continue
        closed = len(neighbours[start]) == 2
        path = [start]
        seen.add(start)
        previous, current = -1, start
        while True:
            candidates = sorted(n for n in neighbours[current] if n != previous and n not in seen)
            if not candidates:
                break
            previous, current = current, candidates[0]
            path.append(current)
            seen.add(current)
        chains.append(Chain(np.array(path, dtype=np.int64), closed))
    return chains


def split_loop(loop: np.ndarray, corner_a: int, corner_b: int) -> tuple[np.ndarray, np.ndarray]:
    """Split a closed loop at two of its vertices into two paths, both running a -> b."""
    loop = np.asarray(loop)
    ia = int(np.flatnonzero(loop == corner_a)[0])
    rolled = np.roll(loop, -ia)
    ib = int(np.flatnonzero(rolled == corner_b)[0])
    first = rolled[: ib + 1]
    second = np.concatenate([rolled[:1], rolled[ib:][::-1]])
    return first, second


def polygon_from_two_chains(chain_a: np.ndarray, chain_b: np.ndarray) -> np.ndarray:
    """One polygon from two chains that run side by side in the same direction.

    Traces ``chain_a`` forward and ``chain_b`` backward; a vertex shared at the junction is
    kept once.  Used for eyelids (shared corners), brows (upper and lower edge, both listed
    outer -> inner by MediaPipe) and lips (outer and inner half between the corners).
    """
    back = np.asarray(chain_b)[::-1]
    if back[0] == chain_a[-1]:
        back = back[1:]
    if len(back) and back[-1] == chain_a[0]:
        back = back[:-1]
    return np.concatenate([np.asarray(chain_a), back])


@cache
def _topology() -> dict[str, list[list[int]]]:
    """The MediaPipe connection lists, validated."""
    text = resources.files("ml_backend").joinpath("assets", TOPOLOGY_ASSET).read_text()
    data = json.loads(text)
    if data.get("format") != TOPOLOGY_FORMAT or data.get("version") != TOPOLOGY_VERSION:
        raise FormatError(
            f"{TOPOLOGY_ASSET}: expected format {TOPOLOGY_FORMAT} v{TOPOLOGY_VERSION}; "
            "regenerate it with tools/fetch_mediapipe.py."
        )
    return data["connections"]


def _single_loop(name: str) -> np.ndarray:
    chains = order_edges(_topology()[name])
    if len(chains) != 1 or not chains[0].closed:
        raise FormatError(f"{TOPOLOGY_ASSET}: {name} should form one closed loop")
    return chains[0].indices


def face_oval() -> np.ndarray:
    """The 468-landmark indices of MediaPipe's face oval, in loop order (the face's silhouette)."""
    return _single_loop("FACEMESH_FACE_OVAL")


def _two_chain_polygon(name: str) -> np.ndarray:
    """Polygon of a feature listed as two chains (eye: two lids; brow: upper and lower edge)."""
    chains = order_edges(_topology()[name])
    if len(chains) == 1 and chains[0].closed:
        return chains[0].indices
    if len(chains) != 2 or any(c.closed for c in chains):
        raise FormatError(f"{TOPOLOGY_ASSET}: {name} should form two chains")
    edges = _topology()[name]
    # Keep MediaPipe's listed direction of each chain (edges are listed head-to-tail).
    directed = [_listed_direction(c.indices, edges) for c in chains]
    return polygon_from_two_chains(directed[0], directed[1])


def _listed_direction(chain: np.ndarray, edges: list[list[int]]) -> np.ndarray:
    """The chain oriented as the edge list traverses it (first edge's first vertex first)."""
    first_edge = next(e for e in edges if e[0] in chain and e[1] in chain)
    i0 = int(np.flatnonzero(chain == first_edge[0])[0])
    i1 = int(np.flatnonzero(chain == first_edge[1])[0])
    return chain if i1 > i0 else chain[::-1]


def _lip_polygons() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(upper lip, lower lip, inner loop) from FACEMESH_LIPS."""
    loops = [c.indices for c in order_edges(_topology()["FACEMESH_LIPS"]) if c.closed]
    outer = next((lp for lp in loops if MOUTH_CORNER_OUTER[0] in lp), None)
    inner = next((lp for lp in loops if MOUTH_CORNER_INNER[0] in lp), None)
    if len(loops) != 2 or outer is None or inner is None:
        raise FormatError(f"{TOPOLOGY_ASSET}: FACEMESH_LIPS should form an outer and an inner loop")
    outer_a, outer_b = split_loop(outer, *MOUTH_CORNER_OUTER)
    inner_a, inner_b = split_loop(inner, *MOUTH_CORNER_INNER)
    outer_upper, outer_lower = (outer_a, outer_b) if UPPER_LIP_OUTER_MID in outer_a else (outer_b, outer_a)
    inner_upper, inner_lower = (inner_a, inner_b) if UPPER_LIP_INNER_MID in inner_a else (inner_b, inner_a)
    upper = polygon_from_two_chains(outer_upper, inner_upper)
    lower = polygon_from_two_chains(outer_lower, inner_lower)
    return upper, lower, inner


def _frozen(indices: np.ndarray) -> np.ndarray:
    out = np.array(indices, dtype=np.int64)
    out.setflags(write=False)
    return out


@cache
def _polygons() -> dict[Region, tuple[np.ndarray, ...]]:
    upper, lower, inner = _lip_polygons()
    polygons = {
        Region.SKIN: (_single_loop("FACEMESH_FACE_OVAL"),),
        Region.NOSE: (np.array(NOSE_OUTLINE),),
        Region.BROWS: (
            _two_chain_polygon("FACEMESH_LEFT_EYEBROW"),
            _two_chain_polygon("FACEMESH_RIGHT_EYEBROW"),
        ),
        Region.EYES: (
            _two_chain_polygon("FACEMESH_LEFT_EYE"),
            _two_chain_polygon("FACEMESH_RIGHT_EYE"),
        ),
        Region.UPPER_LIP: (upper,),
        Region.LOWER_LIP: (lower,),
        Region.MOUTH_INTERIOR: (inner,),
    }
    return {region: tuple(_frozen(p) for p in polygons[region]) for region in PAINT_ORDER}


def region_polygons() -> dict[Region, list[np.ndarray]]:
    """Parsing-region polygons as MediaPipe landmark indices, in paint order.

    Returns ``{Region: [indices (K,) int64, ...]}`` for every region except BACKGROUND; the
    dict iterates in :data:`PAINT_ORDER` (paint later entries over earlier ones).  Each
    polygon is an implicitly closed ring of indices into the 468 landmarks (no repeated first
    vertex).  BROWS and EYES hold two polygons (subject's left first); the others one.
    The arrays are read-only and shared between calls.
    """
    return {region: list(polys) for region, polys in _polygons().items()}
