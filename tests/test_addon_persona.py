"""Template and persona objects built by the installed extension: shape keys, UVs, eq. 2 material."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from facepersona_addon.animation.motion_io import shape_key_names
from facepersona_addon.blender_io import dynamic_albedo, images, shape_keys
from ml_backend import template as template_module
from ml_backend.formats import persona as persona_format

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


def render_cycles(path, size: int = 96) -> np.ndarray:
    """A small, deterministic Cycles CPU render of the scene as (H, W, 3) float."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.cycles.use_denoising = False
    scene.cycles.seed = 0
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = images.read_image(image)[..., :3]
    bpy.data.images.remove(image)
    return pixels


def test_render_shows_the_smile_albedo_only_where_its_mask_is(
    empty_scene, installed_extension, tmp_path
) -> None:
    """Cycles render at smile 0 and 1 of a persona whose smile moves no vertex: only the albedo changes."""
    tpl = template_module.load()
    flat = template_persona(smile_tint=-0.35)
    blendshapes = np.array(flat.blendshapes)
    blendshapes[tpl.index(SMILE)] = tpl.neutral
    still = persona_format.Persona(
        **{
            **{
                f: getattr(flat, f)
                for f in (
                    "template_id",
                    "blendshape_names",
                    "neutral",
                    "faces",
                    "uv",
                    "albedo",
                    "albedo_dynamic",
                    "masks",
                )
            },
            "blendshapes": blendshapes,
        }
    )
    path = tmp_path / "p.fpersona"
    persona_format.save(still, path)
    bpy.ops.facepersona.build_persona(filepath=str(path))
    obj = bpy.context.active_object
    scene = bpy.context.scene
    world = bpy.data.worlds.new("white")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    scene.world = world
    camera = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(camera)
    camera.location = (0.0, -0.6, 0.0)
    camera.rotation_euler = (np.pi / 2, 0.0, 0.0)
    camera.data.lens = 85
    scene.camera = camera
    neutral = render_cycles(tmp_path / "neutral.exr")
    obj.data.shape_keys.key_blocks[SMILE].value = 1.0
    smiling = render_cycles(tmp_path / "smile.exr")
    darker = (neutral - smiling).mean(axis=2)
    face = neutral.mean(axis=2) > 0
    assert darker.max() > 0.05, "the smile map does not show in the render"
    changed = darker > 0.01
    assert changed.sum() > 10
    # the change stays low on the subject's left (the image's right), where the smile mask is
    rows, cols = np.nonzero(changed)
    assert rows.mean() > neutral.shape[0] / 2 and cols.mean() > neutral.shape[1] / 2
    assert np.abs(darker[~changed & face]).mean() < 0.005
