"""Transfer Albedo / New UV Atlas operators on the installed extension: results, a bake check, bad input."""

from __future__ import annotations

import importlib
import sys
import threading
import time

import bpy
import numpy as np
import pytest
from transfer_synth import synthetic_persona, warped_uv

from facepersona_addon.blender_io import dynamic_albedo, images, mesh, shape_keys
from ml_backend import template as template_module
from ml_backend.formats import persona as persona_format
from ml_backend.model.uvmap import sample_uv_map
from ml_backend.transfer.alignment import LANDMARK_NAMES, landmark_vertices
from ml_backend.transfer.raster import overlap_fraction
from ml_backend.transfer.sampling import outer_boundary_vertices

pytestmark = pytest.mark.blender

TEXTURE = 256
BAKE = 256
CC4_KEYS = {"mouthSmileLeft": "Mouth_Smile_L", "mouthSmileRight": "Mouth_Smile_R", "jawOpen": "Jaw_Open"}
INTERIOR_M = 0.03
"""Vertices this far inside the persona's contour have full region weight (falloff border 12 mm)."""


@pytest.fixture(scope="module")
def persona_file(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("persona") / "synthetic.fpersona"
    persona_format.save(synthetic_persona(), path)
    return str(path)


@pytest.fixture
def scene(empty_scene: bpy.types.Scene, installed_extension: str, persona_file: str) -> bpy.types.Scene:
    assert bpy.ops.facepersona.build_persona(filepath=persona_file, object_name="Persona") == {"FINISHED"}
    return empty_scene


def link(obj: bpy.types.Object) -> bpy.types.Object:
    bpy.context.collection.objects.link(obj)
    return obj


def skin_rig(name: str = "Rig") -> tuple[bpy.types.Object, np.ndarray]:
    """The template's skin (first 468 vertices = MediaPipe landmarks), CC4 key names, a warped UV layout."""
    face = template_module.load()
    skin_faces = np.asarray(face.faces)[np.asarray(face.face_part) == 0]
    count = int(skin_faces.max()) + 1
    vertices = np.asarray(face.neutral)[:count] * 1.4 + np.array([0.3, 0.0, 1.6], np.float32)
    uv = warped_uv(np.asarray(face.uv, np.float64)[:count])
    obj = link(bpy.data.objects.new(name, mesh.create_mesh(name, vertices, skin_faces, uv, "UVMap")))
    keys = [face.names.index(k) for k in CC4_KEYS]
    shape_keys.add_shape_keys(obj, list(CC4_KEYS.values()), np.asarray(face.blendshapes)[keys, :count] * 1.4)
    return obj, uv


def snapshot() -> tuple:
    objs = {
        o.name: (len(o.data.materials), len(o.data.uv_layers)) for o in bpy.data.objects if o.type == "MESH"
    }
    return objs, len(bpy.data.materials), len(bpy.data.images)


def bake_base_color(obj: bpy.types.Object, material: bpy.types.Material) -> np.ndarray:
    """(BAKE, BAKE, 3) Cycles CPU bake (1 sample) of eq. 2's sum (what the sRGB decode feeds the Base Color), through an emission
    shader wired in for the bake only (the Principled diffuse pass scales by its specular layer)."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    image = bpy.data.images.new("bake", BAKE, BAKE, float_buffer=True)
    image.colorspace_settings.name = images.COLOR_LINEAR
    tree = material.node_tree
    base = tree.nodes[dynamic_albedo.DECODE_NODE].inputs["Color"].links[0].from_socket  # eq. 2's sum
    output = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    shader_link = output.inputs["Surface"].links[0]
    shader = shader_link.from_socket
    emission = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(base, emission.inputs["Color"])
    tree.links.new(emission.outputs["Emission"], output.inputs["Surface"])
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    tree.nodes.active = node
    for other in bpy.context.view_layer.objects:
        other.select_set(other == obj)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.object.bake(type="EMIT", margin=2) == {"FINISHED"}
    pixels = images.read_image(image)[..., :3]
    tree.links.new(shader, output.inputs["Surface"])
    for extra in (node, emission):
        tree.nodes.remove(extra)
    bpy.data.images.remove(image)
    return pixels


def test_transfer_onto_a_cc4_rig_matches_the_persona_when_baked(scene, persona_file) -> None:
    """Bake check: the rig's driven material at smile weight 1 equals eq. 2 of the persona at the same
    points.  Bound over interior vertices: median |error| < 0.003, 90th percentile < 0.02 (measured 0.0005 / 0.008)."""
    rig, uv = skin_rig()
    start = time.perf_counter()
    result = bpy.ops.facepersona.transfer_albedo(
        source_name="Persona", target_name=rig.name, resolution=TEXTURE
    )
    seconds = time.perf_counter() - start
    assert result == {"FINISHED"} and seconds < 60
    assert [m.name for m in rig.data.materials] == ["Rig_persona_skin"]
    material = rig.data.materials[0]
    drivers = {
        fc.data_path: fc.driver.variables[0].targets[0].data_path
        for fc in material.node_tree.animation_data.drivers
    }
    assert sorted(drivers.values()) == sorted(f'key_blocks["{k}"].value' for k in CC4_KEYS.values())

    persona = synthetic_persona()
    face = template_module.load()
    count = len(uv)
    border = outer_boundary_vertices(np.asarray(face.neutral, np.float64), face.faces)
    depth = np.min(np.linalg.norm(face.neutral[:count, None] - face.neutral[border][None], axis=2), axis=1)
    interior = depth > INTERIOR_M
    weights = np.zeros(len(persona.blendshape_names), np.float32)
    for name in ("mouthSmileLeft", "mouthSmileRight"):
        weights[persona.blendshape_names.index(name)] = 1.0
        rig.data.shape_keys.key_blocks[CC4_KEYS[name]].value = 1.0
    bpy.context.view_layer.update()
    smiling = bake_base_color(rig, material)
    expected = sample_uv_map(persona.albedo_at(weights), np.asarray(face.uv)[:count][interior])
    error = np.abs(sample_uv_map(smiling, uv[interior]) - expected).max(axis=1)
    assert np.median(error) < 0.003 and np.percentile(error, 90) < 0.02, (
        np.median(error),
        np.percentile(error, 90),
    )
    for key in CC4_KEYS.values():
        rig.data.shape_keys.key_blocks[key].value = 0.0
    bpy.context.view_layer.update()
    neutral = bake_base_color(rig, material)
    change = np.abs(sample_uv_map(smiling - neutral, uv[interior])).max(axis=1)
    assert change.max() > 0.2  # the wrinkles are there at weight 1 and gone at 0
    expected_neutral = sample_uv_map(persona.albedo, np.asarray(face.uv)[:count][interior])
    assert np.median(np.abs(sample_uv_map(neutral, uv[interior]) - expected_neutral).max(axis=1)) < 0.01


def marker_rig(name: str, with_material: bool) -> bpy.types.Object:
    """A decimated copy of the skin rig without UVs, turned and rescaled, with fp_ landmark groups."""
    rig, _ = skin_rig(name + "_src")
    modifier = rig.modifiers.new("Decimate", "DECIMATE")
    modifier.ratio = 0.25
    evaluated = rig.evaluated_get(bpy.context.evaluated_depsgraph_get())
    new_mesh = bpy.data.meshes.new_from_object(evaluated)
    while len(new_mesh.uv_layers):
        new_mesh.uv_layers.remove(new_mesh.uv_layers[0])
    angle = 0.4
    turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    points = mesh.read_vertices(new_mesh).astype(np.float64) @ turn.T * 0.5
    new_mesh.vertices.foreach_set("co", points.astype(np.float32).ravel())
    bpy.data.objects.remove(rig)
    obj = link(bpy.data.objects.new(name, new_mesh))
    face = template_module.load()
    template_points = (np.asarray(face.neutral, np.float64) * 1.4 + [0.3, 0.0, 1.6]) @ turn.T * 0.5
    for group_name, vertex in landmark_vertices(face.landmarks468).items():
        nearest = int(np.argmin(np.linalg.norm(points - template_points[vertex], axis=1)))
        obj.vertex_groups.new(name=group_name).add([nearest], 1.0, "REPLACE")
    if with_material:
        material = bpy.data.materials.new("ArtistSkin")
        bsdf = material.node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Base Color"].default_value = (0.2, 0.5, 0.8, 1.0)
        new_mesh.materials.append(material)
    return obj


def test_rig_without_uvs_gets_an_atlas_and_keeps_its_material(scene) -> None:
    rig = marker_rig("NoUV", with_material=True)
    eyes = bpy.data.materials.new("ArtistEyes")
    rig.data.materials.append(eyes)
    eye_polygons = np.zeros(len(rig.data.polygons), np.int32)
    eye_polygons[:40] = 1  # a few polygons use another of the artist's materials
    rig.data.polygons.foreach_set("material_index", eye_polygons)
    assert len(rig.data.uv_layers) == 0
    result = bpy.ops.facepersona.transfer_albedo(
        source_name="Persona", target_name=rig.name, resolution=TEXTURE
    )
    assert result == {"FINISHED"}
    assert [layer.name for layer in rig.data.uv_layers] == ["FacePersonaAtlas"]
    assert [m.name for m in rig.data.materials] == ["ArtistSkin", "ArtistEyes", "NoUV_persona_skin"]
    index = np.empty(len(rig.data.polygons), np.int32)
    rig.data.polygons.foreach_get("material_index", index)
    np.testing.assert_array_equal(index, eye_polygons)  # not assigned without Replace Material
    uv = np.empty(len(rig.data.loops) * 2, np.float32)
    rig.data.uv_layers[0].data.foreach_get("uv", uv)
    rig.data.calc_loop_triangles()
    loops = np.empty(len(rig.data.loop_triangles) * 3, np.int32)
    rig.data.loop_triangles.foreach_get("loops", loops)
    corner_uv = uv.reshape(-1, 2)[loops].reshape(-1, 3, 2)
    assert corner_uv.min() >= 0 and corner_uv.max() <= 1
    assert overlap_fraction(corner_uv, 512) < 1e-3
    albedo = rig.data.materials[2].node_tree.nodes["fp_albedo_static"].image
    pixels = images.read_image(albedo)[..., :3]
    # the artist's base colour shows where the persona's face region ends
    assert np.isclose(pixels, [0.2, 0.5, 0.8], atol=0.02).all(axis=2).any()

    result = bpy.ops.facepersona.transfer_albedo(
        source_name="Persona", target_name=rig.name, resolution=128, replace_material=True
    )
    assert result == {"FINISHED"}
    assert [layer.name for layer in rig.data.uv_layers] == ["FacePersonaAtlas"]  # reused, not replaced
    rig.data.polygons.foreach_get("material_index", index)
    assert (index == 3).mean() > 0.5  # the face's skin polygons now use the new material
    assert (index[:40] == 1).all()  # the other material's polygons keep it


def test_several_uv_layers_use_the_active_render_one(scene) -> None:
    rig, _ = skin_rig()
    extra = rig.data.uv_layers.new(name="Lightmap")
    extra.active_render = True
    source = rig.data.uv_layers["UVMap"]
    flat = np.empty(len(rig.data.loops) * 2, np.float32)
    source.data.foreach_get("uv", flat)
    extra.data.foreach_set("uv", flat * 0.5)
    assert bpy.ops.facepersona.transfer_albedo(
        source_name="Persona", target_name=rig.name, resolution=64
    ) == {"FINISHED"}
    assert rig.data.materials[0].node_tree.nodes["fp_uv"].uv_map == "Lightmap"


def mirrored_rig() -> bpy.types.Object:
    rig, uv = skin_rig("Mirrored")
    face = template_module.load()
    x = np.asarray(face.neutral)[: len(uv), 0]
    folded = np.stack([0.5 + np.abs(x) * 5, uv[:, 1]], axis=1)  # both halves of the face on one spot
    loops = np.empty(len(rig.data.loops), np.int32)
    rig.data.loops.foreach_get("vertex_index", loops)
    rig.data.uv_layers["UVMap"].data.foreach_set("uv", folded[loops].astype(np.float32).ravel())
    return rig


def line_rig() -> bpy.types.Object:
    grid = np.array([[x, 0.0, z] for z in (0.0, 0.1) for x in np.linspace(0, 0.5, 6)], np.float32)
    faces = [[i, i + 1, i + 7] for i in range(5)] + [[i, i + 7, i + 6] for i in range(5)]
    obj = link(bpy.data.objects.new("Line", mesh.create_mesh("Line", grid, np.array(faces), grid[:, [0, 2]])))
    for index, group_name in enumerate(list(LANDMARK_NAMES)[:6]):
        obj.vertex_groups.new(name=group_name).add([index], 1.0, "REPLACE")  # all on the row z = 0
    return obj


def few_marks_rig() -> bpy.types.Object:
    rig = marker_rig("FewMarks", with_material=False)
    for group in list(rig.vertex_groups)[3:]:
        rig.vertex_groups.remove(group)
    return rig


def non_manifold_rig() -> bpy.types.Object:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], np.float32)
    obj = link(
        bpy.data.objects.new(
            "Fan", mesh.create_mesh("Fan", vertices, np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]]))
        )
    )
    return obj


@pytest.mark.parametrize(
    ("build", "options", "message"),
    [
        (mirrored_rig, {"uv_mode": "ACTIVE"}, "overlapping charts"),
        (few_marks_rig, {}, "only 3 landmark group"),
        (line_rig, {}, "collinear"),
        (non_manifold_rig, {"uv_mode": "NEW_ATLAS"}, "non-manifold"),
        (lambda: skin_rig()[0], {"persona_path": "/nonexistent/x.fpersona"}, "x.fpersona"),
    ],
)
def test_bad_input_is_reported_and_changes_nothing(scene, build, options: dict, message: str) -> None:
    rig = build()
    before = snapshot()
    arguments = {"source_name": "Persona", "target_name": rig.name, "resolution": 64, **options}
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.facepersona.transfer_albedo(**arguments)
    assert snapshot() == before


def test_uv_atlas_operator_adds_a_layer_and_never_replaces_one(scene) -> None:
    rig, _ = skin_rig("Atlas")
    decimate = rig.modifiers.new("Decimate", "DECIMATE")
    decimate.ratio = 0.15
    small = bpy.data.meshes.new_from_object(rig.evaluated_get(bpy.context.evaluated_depsgraph_get()))
    obj = link(bpy.data.objects.new("Small", small))
    assert bpy.ops.facepersona.generate_uv_atlas(target_name=obj.name, resolution=256) == {"FINISHED"}
    assert [layer.name for layer in small.uv_layers] == ["UVMap", "FacePersonaAtlas"]
    assert small.uv_layers["UVMap"].active_render  # the artist's render layer is kept
    assert bpy.ops.facepersona.generate_uv_atlas(target_name=obj.name, resolution=256) == {"FINISHED"}
    assert [layer.name for layer in small.uv_layers] == ["UVMap", "FacePersonaAtlas", "FacePersonaAtlas.001"]


def test_persona_file_source_invoked_like_the_panel_button(scene, persona_file) -> None:
    """INVOKE_DEFAULT (the panel's call) runs blocking in background mode, like bl_pkg's _is_modal."""
    assert hasattr(scene, "facepersona_transfer") and scene.facepersona_transfer.carry_albedo is False
    rig, _ = skin_rig("FromFile")
    result = bpy.ops.facepersona.transfer_albedo(
        "INVOKE_DEFAULT", persona_path=persona_file, target_name=rig.name, resolution=64
    )
    assert result == {"FINISHED"}
    nodes = rig.data.materials[0].node_tree.nodes
    assert sorted(n.name for n in nodes if n.name.startswith("fp_dyn_mix:")) == sorted(
        f"fp_dyn_mix:{k}" for k in CC4_KEYS.values()
    )


def test_background_job_reports_progress_result_errors_and_cancel(installed_extension: str) -> None:
    jobs = importlib.import_module(f"{installed_extension}.jobs")
    seen = threading.Event()

    def work(progress, cancel):
        progress(0.5, "half")
        seen.set()
        cancel.wait(5)
        return "cancelled" if cancel.is_set() else "done"

    job = jobs.ThreadJob("test", work)
    job.start()
    assert seen.wait(5)
    assert not job.done
    job.cancel()
    for _ in range(50):
        if job.done:
            break
        time.sleep(0.1)
    assert job.done and job.result == "cancelled" and job.error is None
    assert job.drain() == [(0.5, "half")] and job.fraction == 0.5

    def failing(progress, cancel):
        raise ValueError("boom")

    broken = jobs.ThreadJob("broken", failing)
    broken.run_blocking()
    assert isinstance(broken.error, ValueError)


def test_process_job_reads_json_progress_and_result(installed_extension: str) -> None:
    jobs = importlib.import_module(f"{installed_extension}.jobs")
    script = (
        "import json\n"
        "print(json.dumps({'progress': 0.25, 'message': 'quarter'}))\n"
        "print('not json')\n"
        "print(json.dumps({'progress': 1.0, 'message': 'done', 'persona_path': 'p.fpersona'}))\n"
    )
    job = jobs.ProcessJob("child", [sys.executable, "-c", script])
    job.run_blocking()
    assert job.error is None and job.result["persona_path"] == "p.fpersona"
    assert job.fraction == 1.0 and job.message == "done"
    failing = jobs.ProcessJob("child", [sys.executable, "-c", "import sys; sys.exit('no torch here')"])
    failing.run_blocking()
    assert "no torch here" in str(failing.error)
