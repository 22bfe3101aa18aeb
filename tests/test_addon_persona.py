"""Template and persona objects built by the installed extension: shape keys, UVs, eq. 2 material."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from facepersona_addon.animation.motion_io import shape_key_names
from facepersona_addon.blender_io import dynamic_albedo, images, shape_keys
from ml_backend import persona as persona_format
from ml_backend import template as template_module

pytestmark = pytest.mark.blender

SMILE = "mouthSmileLeft"


def template_persona(smile_tint: float = -0.3) -> persona_format.Persona:
    """A persona on the template with one visible dynamic map (darker smile folds) and the rest zero."""
    tpl = template_module.load()
    height, width = tpl.albedo.shape[:2]
    dynamic = np.zeros((tpl.num_blendshapes, height, width, 3), np.float32)
    dynamic[tpl.index(SMILE)] = smile_tint
    return persona_format.Persona(
        template_id=tpl.template_id,
        blendshape_names=tpl.names,
        neutral=tpl.neutral,
        blendshapes=tpl.blendshapes,
        faces=tpl.faces,
        uv=tpl.uv,
        albedo=tpl.albedo,
        albedo_dynamic=dynamic,
        masks=tpl.masks,
    )


def test_add_template_face_has_the_56_named_shape_keys(empty_scene, installed_extension) -> None:
    assert bpy.ops.facepersona.add_template_face() == {"FINISHED"}
    obj = bpy.context.active_object
    tpl = template_module.load()
    assert shape_key_names(obj) == list(tpl.names) and len(tpl.names) == 56
    assert len(obj.data.vertices) == tpl.num_vertices
    assert obj.data.uv_layers.active is not None
    _names, positions = shape_keys.read_shape_keys(obj)
    np.testing.assert_allclose(positions, tpl.blendshapes, atol=1e-6)


def test_build_persona_drives_the_dynamic_albedo_and_survives_reload(
    empty_scene, installed_extension, tmp_path
) -> None:
    path = tmp_path / "p.fpersona"
    persona_format.save(template_persona(), path)
    persona = persona_format.load(path)  # dynamic maps are stored as float16
    assert bpy.ops.facepersona.build_persona(filepath=str(path)) == {"FINISHED"}
    obj = bpy.context.active_object
    key = obj.data.shape_keys
    material = obj.data.materials[0]
    assert list(dynamic_albedo.dynamic_shape_names(material)) == [SMILE]
    factor = dynamic_albedo.socket(
        material.node_tree.nodes[dynamic_albedo.mix_node_name(SMILE)].inputs, "Factor_Float"
    )
    key.key_blocks[SMILE].value = 1.0
    bpy.context.view_layer.update()
    assert factor.default_value == pytest.approx(1.0)
    texture = material.node_tree.nodes[dynamic_albedo.TEXTURE_PREFIX + SMILE].image
    mask = persona.masks_full[persona.blendshape_names.index(SMILE)]
    expected = mask[..., None] * dict(persona.albedo_dynamic.items())[persona.blendshape_names.index(SMILE)]
    np.testing.assert_allclose(images.read_image(texture)[..., :3], expected, atol=1e-6)

    name = obj.name
    saved = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(saved))
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    obj = bpy.data.objects[name]
    assert shape_key_names(obj) == list(persona.blendshape_names)
    texture = obj.data.materials[0].node_tree.nodes[dynamic_albedo.TEXTURE_PREFIX + SMILE].image
    np.testing.assert_allclose(images.read_image(texture)[..., :3], expected, atol=1e-6)


def test_build_persona_reports_a_bad_file_and_adds_nothing(
    empty_scene, installed_extension, tmp_path
) -> None:
    bad = tmp_path / "bad.fpersona"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(RuntimeError, match="persona"):
        bpy.ops.facepersona.build_persona(filepath=str(bad))
    assert not bpy.data.objects and not bpy.data.meshes and not bpy.data.images
