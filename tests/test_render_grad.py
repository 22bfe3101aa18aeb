"""Differentiable part of the renderer: gradcheck (float64, ids fixed) and analytic checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("numba")

from ml_backend.errors import InputError  # noqa: E402
from ml_backend.model.regions import NUM_REGIONS, Region  # noqa: E402
from ml_backend.model.sh import A_0, C_0  # noqa: E402
from ml_backend.render.meshes import grid, uv_sphere  # noqa: E402
from ml_backend.render.pose import pose_to_camera, translation_from_blender_location  # noqa: E402
from ml_backend.render.renderer import FaceRenderer  # noqa: E402
from ml_backend.render.shading import neutral_sh, sh_irradiance, vertex_normals  # noqa: E402

F64 = torch.float64


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Small tensors: one intra-op thread avoids OpenMP spin-waiting on a busy 2-core CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


SIZE = 16


def _tiny():
    mesh = uv_sphere(5, 7, 0.12)
    renderer = FaceRenderer(mesh.faces, mesh.uv, landmarks68=np.array([3, 10, 20]), size_px=SIZE, dtype=F64)
    vertices = torch.as_tensor(mesh.vertices, dtype=F64)[None]
    euler = torch.tensor([[0.2, -0.3, 0.1]], dtype=F64)
    translation = torch.tensor([[0.01, -0.02, 1.2]], dtype=F64)
    gen = torch.Generator().manual_seed(0)
    albedo = torch.rand(1, 3, 6, 6, generator=gen, dtype=F64)
    sh = neutral_sh(1, device="cpu", dtype=F64) + 0.1 * torch.randn(1, 27, generator=gen, dtype=F64)
    ids = renderer.rasterize(pose_to_camera(vertices, euler, translation))
    return renderer, vertices, euler, translation, albedo, sh, ids


def _outputs(renderer, ids, vertices, euler, translation, albedo, sh):
    out = renderer(pose_to_camera(vertices, euler, translation), albedo, sh, tri_ids=ids)
    return out.image, out.parsing, out.depth, out.landmarks68


def test_tiny_scene_covers_pixels() -> None:
    ids = _tiny()[-1]
    assert 40 < (ids >= 0).sum() < SIZE * SIZE


@pytest.mark.parametrize("wrt", ["vertices", "pose", "albedo", "sh"])
def test_gradcheck(wrt: str) -> None:
    renderer, vertices, euler, translation, albedo, sh, ids = _tiny()
    inputs = {"vertices": vertices, "euler": euler, "translation": translation, "albedo": albedo, "sh": sh}
    names = ["euler", "translation"] if wrt == "pose" else [wrt]
    variables = tuple(inputs[n].clone().requires_grad_() for n in names)

    def fn(*args):
        given = dict(inputs, **dict(zip(names, args, strict=True)))
        return _outputs(renderer, ids, **given)

    assert torch.autograd.gradcheck(fn, variables, eps=1e-6, atol=1e-5, rtol=1e-3, fast_mode=True)


def _front_grid(size: int = 32, n: int = 4):
    mesh = grid(n, 0.2)
    renderer = FaceRenderer(mesh.faces, mesh.uv, size_px=size, dtype=F64)
    return mesh, renderer


def test_flat_grid_shading_is_albedo_times_ambient() -> None:
    mesh, renderer = _front_grid()
    cam = pose_to_camera(
        torch.as_tensor(mesh.vertices, dtype=F64)[None],
        torch.zeros(1, 3, dtype=F64),
        translation_from_blender_location(torch.zeros(1, 3, dtype=F64)),
    )
    albedo = torch.tensor([0.2, 0.5, 0.9], dtype=F64).view(3, 1, 1).expand(3, 4, 4)
    out = renderer(cam, albedo, neutral_sh(1, device="cpu", dtype=F64))
    inside = out.coverage[0, 0] > 0
    assert inside.sum() > 100
    expected = albedo[:, 0, 0] * A_0 * C_0 * 0.8
    torch.testing.assert_close(out.image[0][:, inside].T, expected.expand(int(inside.sum()), 3))
    torch.testing.assert_close(out.depth[0, 0][inside], torch.full_like(out.depth[0, 0][inside], 1.2))
    parsing = out.parsing[0]
    torch.testing.assert_close(parsing.sum(0), torch.ones(32, 32, dtype=F64))
    assert (parsing[Region.BACKGROUND][~inside] == 1).all() and (parsing[Region.SKIN][inside] == 1).all()


def test_uv_convention_top_left_texel_lands_top_left() -> None:
    # u along +X (image right), v along +Z (image up): texel row 0 = top of the map = top of the image.
    mesh, renderer = _front_grid(64, 2)
    cam = pose_to_camera(
        torch.as_tensor(mesh.vertices, dtype=F64)[None],
        torch.zeros(1, 3, dtype=F64),
        torch.tensor([[0.0, 0.0, 1.2]], dtype=F64),
    )
    texture = torch.arange(12, dtype=F64).view(3, 2, 2) / 12.0
    out = renderer(cam, texture, neutral_sh(1, device="cpu", dtype=F64))
    # The grid spans pixels ~10.3..53.7; u < 1/4 (border-clamped texel col 0) is x < ~21.1.
    top_left = out.albedo[0][:, 12:20, 12:20].reshape(3, -1)
    bottom_right = out.albedo[0][:, 44:52, 44:52].reshape(3, -1)
    assert (out.coverage[0, 0, 12:20, 12:20] == 1).all()
    torch.testing.assert_close(top_left, texture[:, 0, 0, None].expand(3, 64))
    torch.testing.assert_close(bottom_right, texture[:, 1, 1, None].expand(3, 64))


def test_perspective_correct_depth_on_tilted_plane() -> None:
    mesh, renderer = _front_grid(48, 1)
    euler = torch.tensor([[0.0, 0.0, 0.9]], dtype=F64)  # turned about Z: depth varies across x
    cam = pose_to_camera(
        torch.as_tensor(mesh.vertices, dtype=F64)[None], euler, torch.tensor([[0.0, 0.0, 1.2]], dtype=F64)
    )
    out = renderer(cam, torch.ones(3, 2, 2, dtype=F64), neutral_sh(1, device="cpu", dtype=F64))
    # The plane through three camera-frame corners; intersect each pixel ray with it.
    p0, p1, p2 = cam[0, 0], cam[0, 1], cam[0, 2]
    normal = torch.linalg.cross(p1 - p0, p2 - p0)
    rows, cols = torch.nonzero(out.coverage[0, 0] > 0, as_tuple=True)
    k = renderer.k
    rays = torch.stack(
        [
            (cols + 0.5 - k[0, 2]) / k[0, 0],
            (rows + 0.5 - k[1, 2]) / k[1, 1],
            torch.ones_like(k[0, 0]).expand(len(rows)),
        ],
        1,
    )
    depth = (normal @ p0) / (rays @ normal)
    torch.testing.assert_close(out.depth[0, 0, rows, cols], depth, atol=0, rtol=1e-7)


def test_mask_excludes_non_skin_faces_and_background_composites() -> None:
    mesh, _ = _front_grid()
    mask_faces = np.ones(len(mesh.faces), dtype=bool)
    mask_faces[:4] = False
    renderer = FaceRenderer(mesh.faces, mesh.uv, mask_faces=mask_faces, size_px=32, dtype=F64)
    cam = pose_to_camera(
        torch.as_tensor(mesh.vertices, dtype=F64)[None],
        torch.zeros(1, 3, dtype=F64),
        torch.tensor([[0.0, 0.0, 1.2]], dtype=F64),
    )
    background = torch.rand(1, 3, 32, 32, dtype=F64)
    out = renderer(
        cam, torch.ones(3, 2, 2, dtype=F64), neutral_sh(1, device="cpu", dtype=F64), background=background
    )
    covered = out.coverage[0, 0] > 0
    in_removed = (out.tri_ids[0] >= 0) & (out.tri_ids[0] < 4)
    assert in_removed.sum() > 0
    assert (out.mask[0, 0][in_removed] == 0).all() and (out.mask[0, 0][covered & ~in_removed] == 1).all()
    torch.testing.assert_close(out.image[0][:, ~covered], background[0][:, ~covered])


def test_vertex_normals_of_sphere_are_radial_and_sh_is_uniform_for_ambient() -> None:
    mesh = uv_sphere(24, 48, 0.1)
    v = torch.as_tensor(mesh.vertices, dtype=F64)[None]
    n = vertex_normals(v, torch.as_tensor(mesh.faces))
    radial = v / v.norm(dim=-1, keepdim=True)
    # Pole and seam vertices are duplicated (one UV each), so they see only part of their fan.
    interior = (radial[0, :, 2].abs() < 0.95) & torch.as_tensor((mesh.uv[:, 0] > 0) & (mesh.uv[:, 0] < 1))
    assert ((n * radial).sum(-1)[0, interior] > 0.999).all()
    shading = sh_irradiance(n, neutral_sh(1, device="cpu", dtype=F64))
    torch.testing.assert_close(shading, torch.full_like(shading, A_0 * C_0 * 0.8))
    assert math.isclose(A_0 * C_0 * 0.8, 0.8 * math.sqrt(math.pi) / 2)


def test_facing_is_one_toward_the_camera_and_falls_to_zero_at_the_silhouette() -> None:
    """``RenderOutput.facing`` of a sphere straight ahead: ~1 at the center of its disc, near 0 at
    its outline (the occlusion contour), 0 on the background; the parsing map's contour pixels
    are what ``LossWeights.parsing_min_facing`` leaves out of eq. 5."""
    from ml_backend.nets.config import LossWeights
    from ml_backend.train.loss_terms import parsing_pixels

    mesh = uv_sphere(24, 48, 0.1)
    renderer = FaceRenderer(mesh.faces, mesh.uv, size_px=64, dtype=F64)
    cam = torch.as_tensor(mesh.vertices, dtype=F64)[None] + torch.tensor([0.0, 0.0, 0.6], dtype=F64)
    out = renderer(
        cam, torch.ones(3, 2, 2, dtype=F64), neutral_sh(1, device="cpu", dtype=F64), with_facing=True
    )
    facing, covered = out.facing[0, 0], out.coverage[0, 0] > 0
    assert facing[32, 32] > 0.98 and (facing[~covered] == 0).all()
    assert facing[covered].min() < 0.35 and (facing[covered] > -1e-6).all()
    rows = covered.nonzero()[:, 0]
    assert facing[rows.min(), 32] < facing[rows.min() + 4, 32] < facing[32, 32]  # falling toward the rim
    assert parsing_pixels(out, LossWeights()) is None  # default: every pixel
    keep = parsing_pixels(out, LossWeights(parsing_min_facing=0.3))[0, 0]
    assert (keep[~covered] == 1).all() and (keep[covered & (facing < 0.3)] == 0).all()
    assert (keep[covered & (facing >= 0.3)] == 1).all() and 0 < (
        keep[covered] == 0
    ).sum() < covered.sum() // 4


def test_bad_inputs_raise() -> None:
    mesh, renderer = _front_grid()
    cam = torch.zeros(1, len(mesh.vertices) + 1, 3, dtype=F64)
    with pytest.raises(InputError, match="pose_to_camera"):
        renderer(cam, torch.ones(3, 2, 2, dtype=F64), neutral_sh(1, device="cpu", dtype=F64))
    with pytest.raises(InputError, match="Region ids"):
        FaceRenderer(mesh.faces, mesh.uv, parsing_uv=np.full((4, 4), NUM_REGIONS, np.uint8))


def test_template_outputs_shapes_and_mask_excludes_eyeballs_and_mouth() -> None:
    from ml_backend import template
    from ml_backend.template.labels import EYEBALL, MOUTH_INTERIOR, SKIN

    face = template.load()
    renderer = FaceRenderer.from_template(face, size_px=128)
    jaw_open = np.array(face.blendshapes[face.index("jawOpen")])
    vertices = torch.as_tensor(np.stack([np.array(face.neutral), jaw_open]))
    cam = pose_to_camera(vertices, torch.zeros(2, 3), torch.tensor([[0.0, 0.0, 1.2]]).repeat(2, 1))
    background = torch.rand(3, 128, 128)
    out = renderer(
        cam,
        torch.as_tensor(np.array(face.albedo)).permute(2, 0, 1),
        neutral_sh(2, device="cpu", dtype=torch.float32),
        background=background,
    )
    assert out.image.shape == (2, 3, 128, 128) and out.parsing.shape == (2, NUM_REGIONS, 128, 128)
    assert out.landmarks68.shape == (2, 68, 2) and out.landmarks468.shape == (2, 468, 2)
    assert out.depth.shape == (2, 1, 128, 128) and out.tri_ids.dtype == torch.int64
    part = torch.as_tensor(face.face_part.astype(np.int64))[out.tri_ids.clamp_min(0)]
    covered = out.tri_ids >= 0
    eyes = covered & (part == EYEBALL)
    mouth = covered[1] & (part[1] == MOUTH_INTERIOR)
    assert eyes[0].sum() > 10 and mouth.sum() > 10  # the open jaw shows the mouth interior
    assert (out.mask[:, 0][eyes] == 0).all() and (out.mask[1, 0][mouth] == 0).all()
    assert (out.mask[:, 0][covered & (part == SKIN)] == 1).all()
    # The rendered parsing map labels those pixels as eyes / mouth interior.
    assert (
        out.parsing[:, Region.EYES][eyes].mean() > 0.5
        and out.parsing[1, Region.MOUTH_INTERIOR][mouth].mean() > 0.5
    )
    torch.testing.assert_close(out.parsing.sum(1), torch.ones(2, 128, 128))
    # Landmarks are the projected template vertices; the 468 set is MediaPipe's vertices 0..467.
    torch.testing.assert_close(
        out.landmarks468[:, :5], renderer.k[0, 0] * cam[:, :5, :2] / cam[:, :5, 2:] + 64.0
    )


def test_batch_item_with_nothing_visible_renders_background() -> None:
    mesh, renderer = _front_grid()
    vertices = torch.as_tensor(mesh.vertices, dtype=F64).expand(2, -1, -1)
    translation = torch.tensor([[0.0, 0.0, 1.2], [0.0, 0.0, -1.2]], dtype=F64)  # second one behind the camera
    sh = neutral_sh(2, device="cpu", dtype=F64).requires_grad_()
    out = renderer(
        pose_to_camera(vertices, torch.zeros(2, 3, dtype=F64), translation),
        torch.ones(3, 2, 2, dtype=F64),
        sh,
    )
    assert out.coverage[0].sum() > 100 and out.coverage[1].sum() == 0
    assert (out.image[1] == 0).all() and (out.parsing[1, Region.BACKGROUND] == 1).all()
    out.image.sum().backward()
    assert sh.grad[1].abs().max() == 0 and sh.grad[0].abs().max() > 0


def test_parsing_vertices_carry_the_parsing_gradient_and_change_no_output() -> None:
    """``parsing_vertices_cam_m``: same renders; the parsing map's gradient goes to them alone."""
    mesh = uv_sphere(5, 7, 0.12)
    labels = np.random.default_rng(0).integers(0, NUM_REGIONS, (6, 6)).astype(np.uint8)
    renderer = FaceRenderer(mesh.faces, mesh.uv, parsing_uv=labels, size_px=SIZE, dtype=F64)
    euler = torch.tensor([[0.2, -0.3, 0.1]], dtype=F64)
    translation = torch.tensor([[0.01, -0.02, 1.2]], dtype=F64)
    albedo = torch.rand(1, 3, 6, 6, generator=torch.Generator().manual_seed(0), dtype=F64)
    sh = neutral_sh(1, device="cpu", dtype=F64)
    probe = torch.rand(1, NUM_REGIONS, SIZE, SIZE, generator=torch.Generator().manual_seed(1), dtype=F64)

    def run(split: bool):
        main = torch.as_tensor(mesh.vertices, dtype=F64)[None].requires_grad_(True)
        other = main.detach().clone().requires_grad_(True)
        cam = pose_to_camera(main, euler, translation)
        parsing_cam = pose_to_camera(other, euler, translation) if split else None
        out = renderer(cam, albedo, sh, parsing_vertices_cam_m=parsing_cam)
        (out.parsing * probe).sum().backward()
        return out, main.grad, other.grad

    shared, shared_grad, _ = run(False)
    split, main_grad, other_grad = run(True)
    for name in ("image", "parsing", "depth", "mask", "albedo"):
        torch.testing.assert_close(getattr(split, name), getattr(shared, name))
    assert shared_grad.abs().max() > 0
    assert main_grad is None or main_grad.abs().max() == 0
    torch.testing.assert_close(other_grad, shared_grad)
    with pytest.raises(InputError, match="parsing_vertices_cam_m"):
        renderer(
            pose_to_camera(torch.as_tensor(mesh.vertices, dtype=F64)[None], euler, translation),
            albedo,
            sh,
            parsing_vertices_cam_m=torch.zeros(1, 3, 3, dtype=F64),
        )


def test_parsing_map_is_the_forward_passs_parsing_with_its_own_visibility() -> None:
    """``parsing_map``: the same map and gradient as ``forward``'s, at any pose it is given."""
    mesh = uv_sphere(5, 7, 0.12)
    labels = np.random.default_rng(0).integers(0, NUM_REGIONS, (6, 6)).astype(np.uint8)
    renderer = FaceRenderer(mesh.faces, mesh.uv, parsing_uv=labels, size_px=SIZE, dtype=F64)
    euler = torch.tensor([[0.2, -0.3, 0.1], [-0.4, 0.5, 0.0]], dtype=F64)
    translation = torch.tensor([[0.01, -0.02, 1.2], [0.0, 0.08, 1.0]], dtype=F64)  # a second pose
    albedo = torch.rand(3, 6, 6, generator=torch.Generator().manual_seed(0), dtype=F64)
    probe = torch.rand(2, NUM_REGIONS, SIZE, SIZE, generator=torch.Generator().manual_seed(1), dtype=F64)

    def run(alone: bool):
        vertices = torch.as_tensor(mesh.vertices, dtype=F64).expand(2, -1, -1).clone().requires_grad_(True)
        cam = pose_to_camera(vertices, euler, translation)
        parsing = (
            renderer.parsing_map(cam)
            if alone
            else renderer(cam, albedo, neutral_sh(2, device="cpu", dtype=F64)).parsing
        )
        (parsing * probe).sum().backward()
        return parsing, vertices.grad

    alone, alone_grad = run(True)
    full, full_grad = run(False)
    torch.testing.assert_close(alone, full)
    torch.testing.assert_close(alone_grad, full_grad)
    assert 0 < (alone[1, Region.BACKGROUND] == 1).float().mean() < 1 and alone_grad.abs().max() > 0
    with pytest.raises(InputError, match="camera-frame meters"):
        renderer.parsing_map(torch.zeros(1, 3, 3, dtype=F64))


def test_a_render_without_parsing_keeps_every_other_output() -> None:
    """``with_parsing=False`` (eq. 5 rendered elsewhere) leaves the image, depth and mask as they are."""
    mesh = uv_sphere(5, 7, 0.12)
    labels = np.random.default_rng(0).integers(0, NUM_REGIONS, (6, 6)).astype(np.uint8)
    renderer = FaceRenderer(mesh.faces, mesh.uv, parsing_uv=labels, size_px=SIZE, dtype=F64)
    cam = pose_to_camera(
        torch.as_tensor(mesh.vertices, dtype=F64).expand(2, -1, -1),
        torch.tensor([[0.2, -0.3, 0.1], [-0.4, 0.5, 0.0]], dtype=F64),
        torch.tensor([[0.01, -0.02, 1.2], [0.0, 0.08, 1.0]], dtype=F64),
    )
    albedo = torch.rand(3, 6, 6, generator=torch.Generator().manual_seed(0), dtype=F64)
    sh = neutral_sh(2, device="cpu", dtype=F64)
    full = renderer(cam, albedo, sh, with_facing=True)
    bare = renderer(cam, albedo, sh, with_facing=True, with_parsing=False)
    assert bare.parsing is None and full.parsing is not None
    for name in ("image", "mask", "coverage", "depth", "albedo", "shading", "facing"):
        torch.testing.assert_close(getattr(bare, name), getattr(full, name))


def test_albedo_detail_sends_the_geometry_only_the_configured_uv_gradient() -> None:
    """``albedo_detail_uv``: the render is that of the summed albedo; only the detail's pull on the UV is scaled."""
    mesh = uv_sphere(5, 7, 0.12)
    renderer = FaceRenderer(mesh.faces, mesh.uv, size_px=SIZE, dtype=F64)
    euler = torch.tensor([[0.2, -0.3, 0.1]], dtype=F64)
    translation = torch.tensor([[0.01, -0.02, 1.2]], dtype=F64)
    gen = torch.Generator().manual_seed(0)
    prior = torch.rand(1, 3, 6, 6, generator=gen, dtype=F64)
    probe = torch.rand(1, 3, SIZE, SIZE, generator=gen, dtype=F64)
    sh = neutral_sh(1, device="cpu", dtype=F64)

    def run(detail: torch.Tensor | None, scale: float = 1.0):
        vertices = torch.as_tensor(mesh.vertices, dtype=F64)[None].requires_grad_(True)
        texture = (prior if detail is None else detail).clone().requires_grad_(True)
        cam = pose_to_camera(vertices, euler, translation)
        if detail is None:
            out = renderer(cam, texture, sh)
        else:
            out = renderer(cam, prior, sh, albedo_detail_uv=texture, detail_uv_gradient=scale)
        (out.image * probe).sum().backward()
        return out.image, vertices.grad, texture.grad

    detail = 0.2 * torch.rand(1, 3, 6, 6, generator=gen, dtype=F64)
    summed = prior + detail
    reference = renderer(
        pose_to_camera(torch.as_tensor(mesh.vertices, dtype=F64)[None], euler, translation), summed, sh
    )
    for scale in (0.0, 1.0):
        image, _, _ = run(detail, scale)
        torch.testing.assert_close(image, reference.image)
    _, routed_v, routed_t = run(detail, 0.0)
    _, full_v, full_t = run(detail, 1.0)
    torch.testing.assert_close(routed_t, full_t)  # the detail itself trains in full
    assert not torch.allclose(routed_v, full_v)
    flat = torch.full_like(detail, 0.1)  # no spatial gradient: nothing to route
    torch.testing.assert_close(run(flat, 0.0)[1], run(flat, 1.0)[1])
    with pytest.raises(InputError, match="albedo_detail_uv"):
        renderer(
            pose_to_camera(torch.as_tensor(mesh.vertices, dtype=F64)[None], euler, translation),
            prior,
            sh,
            albedo_detail_uv=torch.zeros(1, 3, 5, 5, dtype=F64),
        )
