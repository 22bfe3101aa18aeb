"""Build the sample rigs in sample_rigs/*.blend from the template face (run with the project's .venv).

Each rig stands for a naming convention retargeting must cope with (../docs/sample_rigs.md):

* ``stylized_head.blend`` — a stylized character (big eyes, small nose and chin) on the template
  topology, ARKit camelCase shape keys, parented to a ``head`` bone of an armature.
* ``arkit_raw_head.blend`` — a different (decimated) topology with raw ARKit ``_L``/``_R`` names
  and ``browInnerUp``/``cheekPuff`` split into ``_L``/``_R`` halves.
* ``cc4_head.blend`` — Character Creator 4 style names (``Eye_Blink_L``, ``Mouth_Smile_L``,
  ``Jaw_Open``, ...), plus CC4 extras ARKit lacks (``Mouth_Smile_Sharp_L/R``).
* ``nouv_head.blend`` — a decimated topology with **no UV map** and Live Link / MetaHuman
  PascalCase names (``EyeBlinkLeft``), for xatlas UV generation and texture transfer.

Shapes on other topologies are carried over from the template with Blender's Surface Deform
modifier (bound to the template neutral, then evaluated once per template shape key).

Usage: ``.venv/bin/python sample_rigs/build_sample_rigs.py [--out sample_rigs]``
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import bpy
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from facepersona_addon.blender_io import mesh as mesh_io  # noqa: E402
from facepersona_addon.blender_io import shape_keys  # noqa: E402
from ml_backend import template as template_module  # noqa: E402
from ml_backend.model.arkit import ARKIT_52, pascal_case  # noqa: E402

EYE_SCALE = 1.35
"""Stylized rig: eyes (and the skin around them) scaled up about the eye centers."""
EYE_INFLUENCE_M = 0.028
"""Radius of the eye enlargement falloff."""
NOSE_SCALE = 0.8
NOSE_INFLUENCE_M = 0.03
CHIN_PULL = 0.85
"""Stylized rig: vertical squash of the lower face below the mouth."""
DECIMATE_RAW = 0.55
DECIMATE_NOUV = 0.4
SPLIT_BLEND_M = 0.008
"""Width of the smooth left/right blend when splitting a central shape into halves."""
SPLIT_SHAPES = ("browInnerUp", "cheekPuff")
EYE_COLOR = (0.06, 0.045, 0.04, 1.0)
MOUTH_COLOR = (0.25, 0.05, 0.06, 1.0)
SKIN_COLORS = {
    "stylized_head": (0.85, 0.62, 0.5, 1.0),
    "arkit_raw_head": (0.55, 0.7, 0.9, 1.0),
    "cc4_head": (0.75, 0.55, 0.45, 1.0),
    "nouv_head": (0.6, 0.85, 0.6, 1.0),
}

CC4_NAMES: dict[str, str] = {
    "eyeBlinkLeft": "Eye_Blink_L",
    "eyeBlinkRight": "Eye_Blink_R",
    "eyeSquintLeft": "Eye_Squint_L",
    "eyeSquintRight": "Eye_Squint_R",
    "eyeWideLeft": "Eye_Wide_L",
    "eyeWideRight": "Eye_Wide_R",
    "eyeLookDownLeft": "Eye_L_Look_Down",
    "eyeLookDownRight": "Eye_R_Look_Down",
    "eyeLookUpLeft": "Eye_L_Look_Up",
    "eyeLookUpRight": "Eye_R_Look_Up",
    "eyeLookOutLeft": "Eye_L_Look_L",
    "eyeLookInLeft": "Eye_L_Look_R",
    "eyeLookInRight": "Eye_R_Look_L",
    "eyeLookOutRight": "Eye_R_Look_R",
    "jawOpen": "Jaw_Open",
    "jawForward": "Jaw_Forward",
    "jawLeft": "Jaw_L",
    "jawRight": "Jaw_R",
    "mouthClose": "Mouth_Close",
    "mouthFunnel": "Mouth_Funnel",
    "mouthPucker": "Mouth_Pucker",
    "mouthLeft": "Mouth_L",
    "mouthRight": "Mouth_R",
    "mouthSmileLeft": "Mouth_Smile_L",
    "mouthSmileRight": "Mouth_Smile_R",
    "mouthFrownLeft": "Mouth_Frown_L",
    "mouthFrownRight": "Mouth_Frown_R",
    "mouthDimpleLeft": "Mouth_Dimple_L",
    "mouthDimpleRight": "Mouth_Dimple_R",
    "mouthStretchLeft": "Mouth_Stretch_L",
    "mouthStretchRight": "Mouth_Stretch_R",
    "mouthRollLower": "Mouth_Roll_In_Lower",
    "mouthRollUpper": "Mouth_Roll_In_Upper",
    "mouthShrugLower": "Mouth_Shrug_Lower",
    "mouthShrugUpper": "Mouth_Shrug_Upper",
    "mouthPressLeft": "Mouth_Press_L",
    "mouthPressRight": "Mouth_Press_R",
    "mouthLowerDownLeft": "Mouth_Down_Lower_L",
    "mouthLowerDownRight": "Mouth_Down_Lower_R",
    "mouthUpperUpLeft": "Mouth_Up_Upper_L",
    "mouthUpperUpRight": "Mouth_Up_Upper_R",
    "browDownLeft": "Brow_Drop_L",
    "browDownRight": "Brow_Drop_R",
    "browOuterUpLeft": "Brow_Raise_Outer_L",
    "browOuterUpRight": "Brow_Raise_Outer_R",
    "cheekSquintLeft": "Cheek_Raise_L",
    "cheekSquintRight": "Cheek_Raise_R",
    "noseSneerLeft": "Nose_Sneer_L",
    "noseSneerRight": "Nose_Sneer_R",
    "tongueOut": "Tongue_Out",
}
"""ARKit name -> Character Creator 4 name; browInnerUp and cheekPuff are split (Brow_Raise_Inner_L/R,
Cheek_Puff_L/R).  CC4's eye looks are by direction: the subject's left eye looking to the
subject's left is looking out."""
CC4_SPLIT = {"browInnerUp": "Brow_Raise_Inner", "cheekPuff": "Cheek_Puff"}
CC4_EXTRAS = {"Mouth_Smile_Sharp_L": "mouthSmileLeft", "Mouth_Smile_Sharp_R": "mouthSmileRight"}
"""CC4 shapes ARKit lacks, built here as a sharper variant of the ARKit shape."""
SHARP_GAIN = 1.3


def raw_arkit_name(name: str) -> str:
    """``eyeBlinkLeft`` -> ``eyeBlink_L`` (ARKit raw strings, ICT-FaceKit, many glTF exports)."""
    for side, suffix in (("Left", "_L"), ("Right", "_R")):
        if name.endswith(side):
            return name[: -len(side)] + suffix
    return name


def side_weight(x: np.ndarray) -> np.ndarray:
    """(V,) weight of the subject's left half (+X), a smooth step across the midline."""
    return np.clip(0.5 + x / (2 * SPLIT_BLEND_M), 0.0, 1.0)


def stylize(template: template_module.Template, points: np.ndarray) -> np.ndarray:
    """The stylizing warp (big eyes, smaller nose, shorter chin) applied to (V, 3) template-indexed points.

    A fixed spatial warp anchored on the template neutral, so applying it to every blendshape
    carries the shapes over (closed lids still cover the enlarged eyeballs).
    """
    verts = np.array(points, dtype=np.float64)
    is_eyeball = template.eye_vertex_side >= 0
    for center in template.eye_centers:
        dist = np.linalg.norm(verts - center, axis=1)
        falloff = np.clip(1 - dist / EYE_INFLUENCE_M, 0, 1) ** 2
        falloff[is_eyeball & (dist < EYE_INFLUENCE_M)] = 1.0
        scale = 1 + (EYE_SCALE - 1) * falloff
        verts = center + (verts - center) * scale[:, None]
    nose_tip = np.asarray(template.neutral[template.landmarks468[4]], dtype=np.float64)
    dist = np.linalg.norm(verts - nose_tip, axis=1)
    falloff = np.clip(1 - dist / NOSE_INFLUENCE_M, 0, 1) ** 2
    verts = nose_tip + (verts - nose_tip) * (1 + (NOSE_SCALE - 1) * falloff)[:, None]
    mouth_z = float(template.neutral[template.landmarks468[13], 2])
    below = verts[:, 2] < mouth_z
    verts[below, 2] = mouth_z + (verts[below, 2] - mouth_z) * CHIN_PULL
    return verts.astype(np.float32)


def new_scene() -> None:
    bpy.ops.wm.read_homefile(use_empty=True)


def link(obj: bpy.types.Object) -> bpy.types.Object:
    bpy.context.collection.objects.link(obj)
    return obj


def template_object(
    template: template_module.Template, neutral: np.ndarray, with_keys: bool
) -> bpy.types.Object:
    obj = link(
        bpy.data.objects.new(
            "Template", mesh_io.create_mesh("Template", neutral, template.faces, template.uv)
        )
    )
    mark_parts(obj.data, template)
    if with_keys:
        deltas = np.asarray(template.deltas)
        shape_keys.add_shape_keys(obj, list(template.names), neutral[None] + deltas)
    return obj


def decimated_copy(source: bpy.types.Object, ratio: float, name: str) -> bpy.types.Object:
    """A new object with a decimated (different-topology) copy of ``source``'s neutral mesh."""
    obj = link(bpy.data.objects.new(name, source.data.copy()))
    obj.data.name = name
    if obj.data.shape_keys is not None:
        obj.shape_key_clear()
    modifier = obj.modifiers.new("Decimate", "DECIMATE")
    modifier.ratio = ratio
    modifier.use_collapse_triangulate = True
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    new_mesh = bpy.data.meshes.new_from_object(evaluated)
    obj.modifiers.remove(modifier)
    old = obj.data
    obj.data = new_mesh
    new_mesh.name = name
    bpy.data.meshes.remove(old)
    return obj


def transfer_shapes(template_obj: bpy.types.Object, target: bpy.types.Object) -> np.ndarray:
    """(K, V_target, 3) target positions for every template shape key, via Surface Deform."""
    modifier = target.modifiers.new("FP_transfer", "SURFACE_DEFORM")
    modifier.target = template_obj
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.object.surfacedeform_bind(modifier=modifier.name)
    if not modifier.is_bound:
        raise RuntimeError(f"Surface Deform could not bind {target.name} to the template")
    blocks = template_obj.data.shape_keys.key_blocks
    template_obj.show_only_shape_key = True
    out = []
    for index in range(1, len(blocks)):
        template_obj.active_shape_key_index = index
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = target.evaluated_get(depsgraph).to_mesh()
        out.append(mesh_io.read_vertices(evaluated))
        target.evaluated_get(depsgraph).to_mesh_clear()
    template_obj.show_only_shape_key = False
    target.modifiers.remove(modifier)
    return np.stack(out)


def mark_parts(mesh: bpy.types.Mesh, template: template_module.Template) -> None:
    """Material slot per template part (skin, eyeball, mouth interior); decimated copies inherit it."""
    mesh.polygons.foreach_set("material_index", np.asarray(template.face_part, dtype=np.int32))


def add_material(obj: bpy.types.Object, rig_name: str) -> None:
    """One material per part slot of :func:`mark_parts`: the rig's skin colour, dark eyes, a dark mouth."""
    colors = {"skin": SKIN_COLORS[rig_name], "eyes": EYE_COLOR, "mouth": MOUTH_COLOR}
    for part, color in colors.items():
        material = bpy.data.materials.new(f"{rig_name}_{part}")
        material.diffuse_color = color
        bsdf = material.node_tree.nodes.get("Principled BSDF")
        bsdf.inputs["Base Color"].default_value = color
        bsdf.inputs["Roughness"].default_value = 0.6 if part == "skin" else 0.3
        obj.data.materials.append(material)


def split_halves(neutral: np.ndarray, positions: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A central shape's left (+X) and right halves; their sum is the whole shape."""
    delta = positions - neutral
    left = side_weight(x)[:, None]
    return neutral + delta * left, neutral + delta * (1 - left)


def build_rig(
    rig_name: str,
    obj: bpy.types.Object,
    template: template_module.Template,
    positions: np.ndarray,
    rename: Callable[[str], str],
    split: dict[str, str] | None,
    extras: dict[str, str] | None = None,
) -> dict[str, list[str]]:
    """Give ``obj`` its shape keys in a naming convention; returns {key name: [ARKit sources]}."""
    neutral = mesh_io.read_vertices(obj.data)
    names, keys = [], []
    sources: dict[str, list[str]] = {}
    for name, pos in zip(template.names, positions, strict=True):
        if name not in ARKIT_52:
            continue  # the template's 4 extras have no counterpart in these conventions
        if split and name in split:
            left, right = split_halves(neutral, pos, neutral[:, 0])
            for side, half in (("_L", left), ("_R", right)):
                names.append(split[name] + side)
                keys.append(half)
                sources[split[name] + side] = [name]
            continue
        names.append(rename(name))
        keys.append(pos)
        sources[rename(name)] = [name]
    for extra, base in (extras or {}).items():
        pos = positions[template.names.index(base)]
        names.append(extra)
        keys.append(neutral + (pos - neutral) * SHARP_GAIN)
        sources[extra] = []
    shape_keys.add_shape_keys(obj, names, np.stack(keys))
    obj.name = obj.data.name = rig_name
    add_material(obj, rig_name)
    return sources


def add_head_armature(obj: bpy.types.Object) -> None:
    """An armature with neck and head bones; the face follows the head bone."""
    armature = bpy.data.armatures.new("HeadRig")
    rig = link(bpy.data.objects.new("HeadRig", armature))
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    neck = armature.edit_bones.new("neck")
    neck.head, neck.tail = (0, 0.03, -0.12), (0, 0.03, -0.06)
    head = armature.edit_bones.new("head")
    head.head, head.tail = (0, 0.03, -0.06), (0, 0.03, 0.08)
    head.parent = neck
    bpy.ops.object.mode_set(mode="OBJECT")
    obj.parent = rig
    obj.parent_type = "BONE"
    obj.parent_bone = "head"
    obj.matrix_parent_inverse = (rig.matrix_world @ rig.pose.bones["head"].matrix).inverted()


def save(path: Path) -> None:
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backups next to the rigs
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "sample_rigs")
    args = parser.parse_args(argv)
    template = template_module.load()
    args.out.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, dict[str, object]] = {}

    new_scene()
    neutral = stylize(template, template.neutral)
    obj = template_object(template, neutral, with_keys=False)
    stylized_shapes = np.stack([stylize(template, shape) for shape in template.blendshapes])
    sources = build_rig("stylized_head", obj, template, stylized_shapes, str, None)
    add_head_armature(obj)
    save(args.out / "stylized_head.blend")
    manifest["stylized_head"] = {"object": "stylized_head", "head_bone": "head", "keys": sources}

    specs = (
        (
            "arkit_raw_head",
            DECIMATE_RAW,
            raw_arkit_name,
            dict(zip(SPLIT_SHAPES, SPLIT_SHAPES, strict=True)),
            None,
            True,
        ),
        ("cc4_head", None, lambda n: CC4_NAMES[n], CC4_SPLIT, CC4_EXTRAS, True),
        ("nouv_head", DECIMATE_NOUV, pascal_case, None, None, False),
    )
    for rig_name, ratio, rename, split, extras, keep_uv in specs:
        new_scene()
        source = template_object(template, np.asarray(template.neutral), with_keys=True)
        if ratio is None:
            target = link(
                bpy.data.objects.new(
                    "rig", mesh_io.create_mesh("rig", template.neutral, template.faces, template.uv)
                )
            )
            mark_parts(target.data, template)
            positions = np.asarray(template.blendshapes)
        else:
            target = decimated_copy(source, ratio, "rig")
            positions = transfer_shapes(source, target)
        if not keep_uv:
            while target.data.uv_layers:
                target.data.uv_layers.remove(target.data.uv_layers[0])
        sources = build_rig(rig_name, target, template, positions, rename, split, extras)
        bpy.data.objects.remove(source)
        save(args.out / f"{rig_name}.blend")
        manifest[rig_name] = {"object": rig_name, "head_bone": None, "keys": sources}

    (args.out / "sample_rigs.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
