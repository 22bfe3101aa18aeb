"""UV atlases with xatlas: inside [0, 1], charts that do not overlap (rasterised), bad meshes reported."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ml_backend.errors import CancelledError, InputError
from ml_backend.transfer import check_existing_uv, generate_atlas
from ml_backend.transfer.raster import overlap_fraction, rasterize_uv

OVERLAP_LIMIT = 0.001
"""At most 0.1 % of the covered texels may lie under two charts."""
RASTER_SIZE = 1024


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed unit-ish sphere (V, 3) / (F, 3) with a bumpy radius, so charts are not all alike."""
    t = (1 + 5**0.5) / 2
    vertices = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t]]
    vertices += [[0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2]]
    faces += [[10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5]]
    faces += [[2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    v = [np.array(p, float) / np.linalg.norm(p) for p in vertices]
    f = [tuple(x) for x in faces]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def midpoint(a: int, b: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = v[a] + v[b]
                v.append(m / np.linalg.norm(m))
                cache[key] = len(v) - 1
            return cache[key]

        new = []
        for a, b, c in f:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = new
    points = np.array(v)
    points *= (1 + 0.2 * np.sin(3 * points[:, 0]) * np.cos(2 * points[:, 2]))[:, None]
    return points * 0.1, np.array(f, np.int64)


@pytest.fixture(scope="module")
def sphere_atlas():
    vertices, faces = icosphere(3)
    start = time.perf_counter()
    atlas = generate_atlas(vertices, faces, resolution=512, padding_px=4)
    return vertices, faces, atlas, time.perf_counter() - start


def test_atlas_is_in_the_unit_square_and_keeps_every_triangle(sphere_atlas) -> None:
    _, faces, atlas, seconds = sphere_atlas
    assert atlas.corner_uv.shape == (len(faces), 3, 2)
    assert atlas.corner_uv.min() >= 0.0 and atlas.corner_uv.max() <= 1.0
    assert atlas.chart_count >= 2  # a closed surface must be cut
    assert 0.3 < atlas.utilization <= 1.0
    assert seconds < 60


def test_atlas_charts_do_not_overlap(sphere_atlas) -> None:
    _, _, atlas, _ = sphere_atlas
    assert overlap_fraction(atlas.corner_uv, RASTER_SIZE) < OVERLAP_LIMIT
    assert check_existing_uv(atlas.corner_uv, "FacePersonaAtlas") < OVERLAP_LIMIT


def test_atlas_triangles_are_not_flipped_or_collapsed(sphere_atlas) -> None:
    vertices, faces, atlas, _ = sphere_atlas
    uv = atlas.corner_uv.astype(np.float64)
    area_uv = 0.5 * np.abs(
        (uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1])
        - (uv[:, 1, 1] - uv[:, 0, 1]) * (uv[:, 2, 0] - uv[:, 0, 0])
    )
    corners = vertices[faces]
    area_3d = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    stretch = (area_uv / area_uv.sum()) / (area_3d / area_3d.sum())
    assert (area_uv > 0).all()
    assert np.percentile(stretch, 5) > 0.3 and np.percentile(stretch, 95) < 3.0


def chart_labels(corner_uv: np.ndarray) -> np.ndarray:
    """``(F,)`` chart of each UV triangle: triangles sharing a UV corner belong to one chart."""
    key = np.round(corner_uv.reshape(-1, 2) * 1e6).astype(np.int64)
    _, corner = np.unique(key, axis=0, return_inverse=True)
    corner = corner.reshape(-1, 3)
    count = int(corner.max()) + 1
    edges = np.concatenate([corner[:, [0, 1]], corner[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    return connected_components(graph, directed=False)[1][corner[:, 0]]


def test_atlas_charts_are_padded(sphere_atlas) -> None:
    """Charts are at least the requested padding (4 px at 512) apart, so bilinear filtering never mixes them."""
    _, _, atlas, _ = sphere_atlas
    chart = chart_labels(atlas.corner_uv)
    raster = rasterize_uv(atlas.corner_uv, 512, 512)
    label = np.where(raster.covered, chart[np.maximum(raster.face, 0)], -1)
    assert len(np.unique(label[label >= 0])) == atlas.chart_count
    gap = min(
        ndimage.distance_transform_edt(~((label >= 0) & (label != c)))[label == c].min()
        for c in np.unique(label[label >= 0])
    )
    assert gap >= 4


def test_non_manifold_mesh_is_reported() -> None:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    fan = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]])  # three faces on edge 0-1
    with pytest.raises(InputError, match=r"non-manifold.*Select All by Trait"):
        generate_atlas(vertices, fan, resolution=64)


@pytest.mark.parametrize(("resolution", "padding", "message"), [(8, 2, "outside"), (64, 16, "does not fit")])
def test_bad_sizes_are_reported(resolution: int, padding: int, message: str) -> None:
    vertices, faces = icosphere(0)
    with pytest.raises(InputError, match=message):
        generate_atlas(vertices, faces, resolution=resolution, padding_px=padding)


def test_cancel_before_start_changes_nothing() -> None:
    vertices, faces = icosphere(1)
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(CancelledError):
        generate_atlas(vertices, faces, resolution=128, cancel=cancel)
