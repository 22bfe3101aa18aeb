"""Bulk Blender I/O: meshes, shape keys, float images, driven dynamic albedo, slotted actions."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from facepersona_addon.blender_io import actions, drivers, dynamic_albedo, images, mesh, shape_keys

pytestmark = pytest.mark.blender


def grid_object(name: str = "Grid", n: int = 4) -> bpy.types.Object:
    xs, ys = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    verts = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1)
    quads = [
        (r * n + c, r * n + c + 1, (r + 1) * n + c + 1, (r + 1) * n + c)
        for r in range(n - 1)
        for c in range(n - 1)
    ]
    faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    uv = verts[:, :2]
    obj = bpy.data.objects.new(name, mesh.create_mesh(name, verts, faces, uv))
    bpy.context.collection.objects.link(obj)
    return obj


def test_mesh_and_shape_keys_round_trip(empty_scene: bpy.types.Scene) -> None:
    obj = grid_object()
    base = mesh.read_vertices(obj.data)
    rng = np.random.default_rng(0)
    keys = base[None] + rng.normal(0, 0.01, (3, len(base), 3)).astype(np.float32)
    shape_keys.add_shape_keys(obj, ["a", "b", 'quo"te'], keys)
    names, back = shape_keys.read_shape_keys(obj)
    assert names == ["a", "b", 'quo"te']
    np.testing.assert_allclose(back, keys, atol=1e-7)
    with pytest.raises(ValueError, match="already exist"):
        shape_keys.add_shape_keys(obj, ["a"], keys[:1])


def test_float_image_keeps_signed_values_through_save_and_reload(
    empty_scene: bpy.types.Scene, tmp_path
) -> None:
    pixels = np.random.default_rng(1).normal(0, 2, (8, 12, 3)).astype(np.float32)
    images.create_float_image("signed", pixels)
    path = tmp_path / "img.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    back = images.read_image(bpy.data.images["signed"])[..., :3]
    np.testing.assert_allclose(back, pixels, atol=1e-6)


def test_dynamic_albedo_mix_factor_follows_the_shape_key(empty_scene: bpy.types.Scene) -> None:
    obj = grid_object()
    base = mesh.read_vertices(obj.data)
    shape_keys.add_shape_keys(obj, ["mouthSmileLeft", "jawOpen"], np.stack([base, base]))
    albedo = np.full((16, 16, 3), 0.5, np.float32)
    dynamic = {"mouthSmileLeft": np.full((8, 8, 3), -0.2, np.float32)}
    key = obj.data.shape_keys
    material = dynamic_albedo.build_material("M", key, albedo, dynamic, mesh.UV_LAYER_NAME, "T")
    obj.data.materials.append(material)
    assert list(dynamic_albedo.dynamic_shape_names(material)) == ["mouthSmileLeft"]
    factor = dynamic_albedo.socket(
        material.node_tree.nodes[dynamic_albedo.mix_node_name("mouthSmileLeft")].inputs, "Factor_Float"
    )
    for weight in (1.0, 0.25, 0.0):
        key.key_blocks["mouthSmileLeft"].value = weight
        bpy.context.view_layer.update()
        assert factor.default_value == pytest.approx(weight)


def test_shape_key_action_keys_equal_the_values_and_never_overwrite(empty_scene: bpy.types.Scene) -> None:
    obj = grid_object()
    base = mesh.read_vertices(obj.data)
    shape_keys.add_shape_keys(obj, ["a", "b"], np.stack([base, base]))
    key = obj.data.shape_keys
    frames = np.arange(1, 101, dtype=np.float32)
    values = np.random.default_rng(2).random((100, 2)).astype(np.float32)
    first = actions.write_shape_key_action(key, {"a": values[:, 0], "b": values[:, 1]}, frames, "Take")
    second = actions.write_shape_key_action(key, {"a": values[:, 1]}, frames, "Take")
    assert first.name == "Take" and second.name == "Take.001"
    assert first.use_fake_user and key.animation_data.action == second
    sampled = actions.sample_fcurves(
        first, first.slots[0], [drivers.shape_key_path(n) for n in "ab"], frames[::7]
    )
    np.testing.assert_allclose(sampled, values[::7], atol=1e-6)
    bpy.context.scene.frame_set(43)
    assert key.key_blocks["a"].value == pytest.approx(values[42, 1], abs=1e-6)
