"""Z-buffer rasterizer: numba vs numpy reference (identical ids), fill rule, ties, depth."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")
torch = pytest.importorskip("torch")

from ml_backend.errors import InputError  # noqa: E402
from ml_backend.render.meshes import grid, uv_sphere  # noqa: E402
from ml_backend.render.pose import pose_to_camera  # noqa: E402
from ml_backend.render.projection import intrinsics_tensor, project  # noqa: E402
from ml_backend.render.raster import BACKGROUND_ID, rasterize, rasterize_reference  # noqa: E402


def _screen(vertices: np.ndarray, euler: np.ndarray, size: int) -> np.ndarray:
    v = torch.as_tensor(vertices, dtype=torch.float64)
    e = torch.as_tensor(euler, dtype=torch.float64)
    t = torch.tensor([[0.0, 0.0, 1.2]], dtype=torch.float64).expand(len(euler), 3)
    cam = pose_to_camera(v, e, t)
    k = intrinsics_tensor(size, device=torch.device("cpu"), dtype=torch.float64)
    return torch.cat([project(cam, k), cam[..., 2:]], dim=-1).numpy()


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("mesh", [uv_sphere(12, 24, 0.1), grid(10, 0.15)], ids=["sphere", "grid"])
def test_numba_matches_reference_exactly(mesh, threads: int) -> None:
    rng = np.random.default_rng(0)
    euler = rng.normal(scale=0.4, size=(3, 3))
    screen = _screen(mesh.vertices, euler, 64)
    ids, depth = rasterize(screen, mesh.faces, 64, 64, threads=threads)
    ref_ids, ref_depth = rasterize_reference(screen, mesh.faces, 64, 64)
    assert (ids >= 0).sum() > 300
    np.testing.assert_array_equal(ids, ref_ids)
    np.testing.assert_array_equal(depth, ref_depth)


def test_pixel_aligned_quad_is_covered_exactly_once() -> None:
    # Two triangles sharing a diagonal through pixel centers, corners on pixel centers too.
    quad = np.array([[[10.5, 10.5, 1.0], [20.5, 10.5, 1.0], [20.5, 20.5, 1.0], [10.5, 20.5, 1.0]]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    counts = np.zeros((32, 32), dtype=int)
    for face in faces:
        ids, _ = rasterize(quad, face[None], 32, 32)
        counts += ids[0] >= 0
    assert counts.max() == 1
    # Top-left rule: the top and left edges (rows/cols 10) are in, bottom/right (20) out.
    assert counts.sum() == 100
    assert counts[10, 10] == 1 and counts[20, 15] == 0 and counts[15, 20] == 0
    ids, _ = rasterize(quad, faces, 32, 32)
    np.testing.assert_array_equal(ids, rasterize_reference(quad, faces, 32, 32)[0])


def test_winding_does_not_matter_and_ties_pick_smaller_id() -> None:
    tri = np.array([[[2.0, 2.0, 1.0], [14.0, 3.0, 1.0], [5.0, 13.0, 1.0]]])
    faces = np.array([[0, 2, 1], [0, 1, 2]])  # same triangle twice, both windings, same depth
    for raster in (rasterize, rasterize_reference):
        ids, _ = raster(tri, faces, 16, 16)
        covered = ids[0] >= 0
        assert covered.sum() > 40
        assert (ids[0][covered] == 0).all()


def test_nearer_triangle_wins_and_depth_is_interpolated() -> None:
    far = [[0.0, 0.0, 2.0], [16.0, 0.0, 2.0], [0.0, 16.0, 2.0]]
    near = [[0.0, 0.0, 1.0], [16.0, 0.0, 1.0], [0.0, 16.0, 3.0]]  # tilted: nearer at the top
    screen = np.array([far + near])
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    ids, depth = rasterize(screen, faces, 16, 16)
    assert ids[0, 0, 0] == 1 and depth[0, 0, 0] == pytest.approx(1.0, rel=0.05)
    # 1/z is linear in screen space: at the row where 1/z_near = 1/2 the far one takes over.
    row_equal = 16.0 * (1.0 - 0.5) / (1.0 - 1.0 / 3.0)
    assert ids[0, int(row_equal) + 1, 0] == 0
    assert np.isinf(depth[0, 15, 15]) and ids[0, 15, 15] == BACKGROUND_ID
    np.testing.assert_array_equal(ids, rasterize_reference(screen, faces, 16, 16)[0])


def test_behind_camera_is_skipped_and_bad_input_raises() -> None:
    screen = np.array([[[0.0, 0.0, -1.0], [16.0, 0.0, 1.0], [0.0, 16.0, 1.0]]])
    ids, _ = rasterize(screen, np.array([[0, 1, 2]]), 16, 16)
    assert (ids == BACKGROUND_ID).all()
    with pytest.raises(InputError, match="face indices"):
        rasterize(screen, np.array([[0, 1, 3]]), 16, 16)
    with pytest.raises(InputError, match="NaN"):
        rasterize(screen * np.nan, np.array([[0, 1, 2]]), 16, 16)
    with pytest.raises(InputError, match=r"\(B, V, 3\)"):
        rasterize(screen[0], np.array([[0, 1, 2]]), 16, 16)
