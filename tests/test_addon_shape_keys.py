"""Generate Shape Keys on a head mesh that is not the template: landmarks shown, keys added,
nothing of the artist's changed; the batch verb; bad input."""

from __future__ import annotations

import subprocess
import sys

import bpy
import numpy as np
import pytest
from head_meshes import remeshed_head

from ml_backend import template as template_module
from ml_backend.cli.blender_bridge import run_in_blender
from ml_backend.transfer.closest import TriangleMeshQuery

pytestmark = pytest.mark.blender

LANDMARKS = "RemeshedHead_FP_Landmarks"
MEASURED = ("mouthSmileLeft", "browInnerUp", "cheekPuff")
"""Keys measured against the template's own on the remeshed head (its lips and lids are fused by
the voxel size, so jaw and blinks have no truth there)."""


def _vertices(obj: bpy.types.Object) -> np.ndarray:
    out = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", out)
    return out.reshape(-1, 3).astype(np.float64)


def _key(obj: bpy.types.Object, name: str) -> np.ndarray:
    block = obj.data.shape_keys.key_blocks[name]
    out = np.empty(len(block.data) * 3, np.float32)
    block.data.foreach_get("co", out)
    return out.reshape(-1, 3).astype(np.float64)


def test_keys_on_a_remeshed_head_follow_the_templates(empty_scene, installed_extension) -> None:
    head = remeshed_head()
    head.shape_key_add(name="Basis")
    own = head.shape_key_add(name="jawOpen")  # the artist's own jawOpen: kept as it is
    own.data[0].co = (9.0, 9.0, 9.0)
    driver = own.driver_add("value").driver  # ... and its driver
    driver.expression = "0.25"
    rest = _vertices(head)
    assert bpy.ops.facepersona.generate_shape_keys(target_name=head.name) == {"FINISHED"}
    names = set(head.data.shape_keys.key_blocks.keys())
    face = template_module.load()
    assert set(face.names) <= names and len(names) == len(face.names) + 1
    assert tuple(_key(head, "jawOpen")[0]) == (9.0, 9.0, 9.0)
    drivers = head.data.shape_keys.animation_data.drivers
    assert [d.data_path for d in drivers] == ['key_blocks["jawOpen"].value']
    assert drivers[0].driver.expression == "0.25"
    np.testing.assert_array_equal(_vertices(head), rest)
    shown = bpy.data.objects[LANDMARKS]
    assert len(shown.data.vertices) == 468 and shown.show_in_front
    skin = np.asarray(face.face_part) == 0
    closest = TriangleMeshQuery(face.neutral, np.asarray(face.faces)[skin]).query(rest)
    on_face = closest.distance < 0.0015
    corners = np.asarray(face.faces)[skin][closest.face]
    for name in MEASURED:
        offsets = np.asarray(face.blendshapes[face.names.index(name)] - face.neutral, np.float64)
        truth = np.einsum("vc,vcd->vd", closest.bary, offsets[corners])
        moving = on_face & (np.linalg.norm(truth, axis=1) > 0.0005)
        error = np.linalg.norm(_key(head, name) - rest - truth, axis=1)[moving]
        assert error.mean() < 0.3 * np.linalg.norm(truth[moving], axis=1).mean(), name
    # Again: every key exists now, nothing is added, the landmark object is read, not redone.
    shown.data.vertices[0].co = (1.0, 2.0, 3.0)
    assert bpy.ops.facepersona.generate_shape_keys(target_name=head.name) == {"FINISHED"}
    assert len(head.data.shape_keys.key_blocks) == len(face.names) + 1
    assert tuple(shown.data.vertices[0].co) == (1.0, 2.0, 3.0)


def test_marked_groups_win_over_detection(empty_scene, installed_extension) -> None:
    from bl_ext.user_default.facepersona.transfer import head_fit, scene_io

    head = remeshed_head()
    face = template_module.load()
    vertices = _vertices(head)
    from ml_backend.transfer.alignment import LANDMARK_NAMES

    for group, landmark in LANDMARK_NAMES.items():
        nearest = int(np.argmin(np.linalg.norm(vertices - face.neutral[landmark], axis=1)))
        head.vertex_groups.new(name=group).add([nearest], 1.0, "REPLACE")
    alignment, _, detected = head_fit.fit_alignment(
        head, scene_io.read_mesh(head), face.neutral, np.asarray(face.faces)
    )
    assert detected is None
    assert alignment.method == "marked"
    assert LANDMARKS not in bpy.data.objects


def test_a_mesh_without_a_face_is_refused_and_left_alone(empty_scene, installed_extension) -> None:
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.1)
    ball = bpy.context.active_object
    with pytest.raises(RuntimeError, match="fp_ vertex groups"):
        bpy.ops.facepersona.generate_shape_keys(target_name=ball.name)
    assert ball.data.shape_keys is None and len(bpy.data.objects) == 1


def test_the_batch_verb_writes_a_copy_with_keys(tmp_path) -> None:
    rig = tmp_path / "head.blend"
    build = (
        f"import sys; sys.path.insert(0, {str(__file__.rsplit('/', 1)[0])!r})\n"
        "import bpy\nbpy.ops.wm.read_homefile(use_empty=True)\n"
        "from head_meshes import remeshed_head\nremeshed_head()\n"
        f"bpy.ops.wm.save_as_mainfile(filepath={str(rig)!r})\n"
    )
    subprocess.run([sys.executable, "-c", build], check=True, capture_output=True, timeout=300)
    before = rig.read_bytes()
    out = tmp_path / "with_keys.blend"
    assert run_in_blender("generate-keys", ["--rig", str(rig), "--out", str(out)]) == 0
    assert rig.read_bytes() == before
    script = (
        f"import bpy\nbpy.ops.wm.open_mainfile(filepath={str(out)!r})\n"
        "k = bpy.data.objects['RemeshedHead'].data.shape_keys\nprint(len(k.key_blocks))\n"
        "print('RemeshedHead_FP_Landmarks' in bpy.data.objects)"
    )
    printed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert printed.stdout.split()[-2:] == [str(len(template_module.load().names) + 1), "True"]
    assert run_in_blender("generate-keys", ["--rig", str(rig), "--out", str(rig)]) == 2


def test_albedo_reaches_a_remeshed_head_without_marked_groups(
    empty_scene, installed_extension, tmp_path
) -> None:
    """No fp_ groups, other topology: Transfer Albedo finds the face itself and the persona's skin
    lands on the head's face, the artist's material kept."""
    from transfer_synth import synthetic_persona

    from ml_backend.formats import persona as persona_format

    path = tmp_path / "synthetic.fpersona"
    persona_format.save(synthetic_persona(), path)
    head = remeshed_head(keep=0.12)
    head.data.materials.append(bpy.data.materials.new("ArtistSkin"))
    result = bpy.ops.facepersona.transfer_albedo(
        persona_path=str(path), target_name=head.name, resolution=64, uv_mode="NEW_ATLAS"
    )
    assert result == {"FINISHED"}
    assert [m.name for m in head.data.materials] == ["ArtistSkin", "RemeshedHead_persona_skin"]
    assert LANDMARKS in bpy.data.objects


def test_keys_from_a_persona_object(empty_scene, installed_extension, tmp_path) -> None:
    """Source = an object made by Build Persona: its shape keys are what is carried over."""
    from transfer_synth import synthetic_persona

    from ml_backend.formats import persona as persona_format

    path = tmp_path / "synthetic.fpersona"
    persona_format.save(synthetic_persona(), path)
    assert bpy.ops.facepersona.build_persona(filepath=str(path), object_name="Persona") == {"FINISHED"}
    head = remeshed_head(keep=0.12)
    result = bpy.ops.facepersona.generate_shape_keys(target_name=head.name, source_name="Persona")
    assert result == {"FINISHED"}
    source_keys = [k.name for k in bpy.data.objects["Persona"].data.shape_keys.key_blocks][1:]
    assert [k.name for k in head.data.shape_keys.key_blocks][1:] == source_keys
    with pytest.raises(RuntimeError, match="same object"):
        bpy.ops.facepersona.generate_shape_keys(target_name=head.name, source_name=head.name)


def test_an_object_rotated_like_a_y_up_import_is_fitted_in_the_world_frame(
    empty_scene, installed_extension
) -> None:
    """Mesh data stored Y-up under an object rotated 90 degrees about X (a glTF/OBJ import): the
    face is found in the world frame and jawOpen lowers the chin in the world."""
    import mathutils

    head = remeshed_head(keep=0.12)
    turn = mathutils.Matrix.Rotation(np.radians(90.0), 4, "X")
    head.data.transform(turn.inverted())
    head.matrix_world = turn
    bpy.context.view_layer.update()
    assert bpy.ops.facepersona.generate_shape_keys(target_name=head.name) == {"FINISHED"}
    world = np.asarray(head.matrix_world, np.float64)
    rest = _vertices(head) @ world[:3, :3].T
    moved = _key(head, "jawOpen") @ world[:3, :3].T - rest
    front = rest[:, 1] < np.percentile(rest[:, 1], 30)  # the face side of the head (-Y)
    assert moved[front, 2].min() < -0.005  # the chin goes down by more than 5 mm, in the world
    assert np.abs(moved[:, 0]).max() < 0.02
    shown = np.array([v.co[:] for v in bpy.data.objects[LANDMARKS].data.vertices])  # world frame
    assert shown[1, 1] < rest[:, 1].mean()  # the nose tip is found on the face side
