"""Frame selection (farthest-point sampling) and landmark-derived parsing maps."""

from __future__ import annotations

import numpy as np

from ml_backend.model.parsing_regions import region_polygons
from ml_backend.model.regions import Region
from ml_backend.video.parsing import parsing_map
from ml_backend.video.selection import MIN_QUALITY, farthest_point_sampling, select_frames


def _clustered_landmarks(rng, clusters: int, per_cluster: int) -> tuple[np.ndarray, np.ndarray]:
    """Landmark sets (N, 468, 2) in tight clusters around distinct random shapes."""
    centers = rng.uniform(40, 180, (clusters, 468, 2))
    labels = np.repeat(np.arange(clusters), per_cluster)
    points = centers[labels] + rng.normal(0, 0.3, (len(labels), 468, 2))
    return points, labels


def test_selection_covers_every_cluster_once():
    rng = np.random.default_rng(0)
    points, labels = _clustered_landmarks(rng, 5, 12)
    order = rng.permutation(len(labels))
    points, labels = points[order], labels[order]
    chosen = select_frames(points, np.ones(len(labels)), np.ones(len(labels), bool), count=5)
    assert sorted(labels[chosen].tolist()) == [0, 1, 2, 3, 4]
    assert np.all(np.diff(chosen) > 0)


def test_selection_skips_blurred_and_missing_frames():
    rng = np.random.default_rng(1)
    points, _ = _clustered_landmarks(rng, 6, 5)
    quality = np.full(len(points), 0.8)
    quality[::3] = MIN_QUALITY / 2
    found = np.ones(len(points), bool)
    found[1] = False
    chosen = select_frames(points, quality, found, count=8)
    assert len(chosen) == 8
    assert not set(chosen.tolist()) & ({1} | set(range(0, len(points), 3)))


def test_selection_falls_back_when_few_frames_are_sharp():
    rng = np.random.default_rng(2)
    points, _ = _clustered_landmarks(rng, 3, 2)
    quality = np.array([0.1, 0.05, 0.2, 0.9, 0.15, 0.1])
    chosen = select_frames(points, quality, np.ones(6, bool), count=3)
    assert len(chosen) == 3 and 3 in chosen


def test_farthest_point_sampling_is_max_min():
    features = np.array([[0.0], [1.0], [10.0], [3.0], [6.0]])
    assert farthest_point_sampling(features, 3, first=0) == [0, 2, 4]


def test_parsing_map_fills_pixel_centers_inside_polygons():
    # Put every landmark at one far point except a skin oval laid out as a 100 x 60 rectangle.
    points = np.full((468, 2), -1000.0)
    oval = region_polygons()[Region.SKIN][0]
    corners = np.array([[50.0, 80.0], [150.0, 80.0], [150.0, 140.0], [50.0, 140.0]])
    t = np.linspace(0, 4, len(oval), endpoint=False)
    side = t.astype(int)
    frac = (t - side)[:, None]
    points[oval] = corners[side] * (1 - frac) + corners[(side + 1) % 4] * frac
    parsing = parsing_map(points)
    assert parsing.dtype == np.uint8 and parsing.shape == (224, 224)
    skin = parsing == Region.SKIN
    # Centers (c + 0.5, r + 0.5) inside [50, 150] x [80, 140]: columns 50..149, rows 80..139 (edges inclusive
    # in cv2.fillPoly add at most one row/column).
    rows, cols = np.nonzero(skin)
    assert 80 <= rows.min() <= 80 and 139 <= rows.max() <= 140
    assert 50 <= cols.min() <= 50 and 149 <= cols.max() <= 150
    assert 100 * 60 <= skin.sum() <= 101 * 61


def test_parsing_paint_order_and_missing_face():
    points = np.full((468, 2), np.nan)
    assert (parsing_map(points) == Region.BACKGROUND).all()
    rng = np.random.default_rng(3)
    points = rng.uniform(60, 160, (468, 2))
    for region, polygons in region_polygons().items():
        if region is Region.SKIN:
            continue
        for ring in polygons:
            points[ring] = rng.uniform(100, 120, (len(ring), 2))
    # The mouth interior is painted last, so it shows wherever its polygon lies.
    interior = region_polygons()[Region.MOUTH_INTERIOR][0]
    square = np.array([[20.0, 20.0], [40.0, 20.0], [40.0, 40.0], [20.0, 40.0]])
    points[interior] = square[np.arange(len(interior)) % 4]
    parsing = parsing_map(points)
    assert parsing[30, 30] == Region.MOUTH_INTERIOR
