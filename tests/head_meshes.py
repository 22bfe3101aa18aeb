"""Head meshes that are not the template, for the landmark fit and shape-key generation tests.

* :func:`retopologised_template`: the template's surface, every triangle split in four and the
  vertices shuffled, scaled and turned (another topology; truth known exactly);
* :func:`stylized`: big eyes and a long chin on a template-shaped mesh;
* :func:`demosthenes`: a photogrammetry scan of the Louvre's Demosthenes bust (CC BY 4.0,
  tests/data/heads/README.md);
* :func:`remeshed_head` (bpy): the template's face joined to a skull, neck and ears and
  voxel-remeshed (a full head with other topology; lips and lids fuse at the voxel size).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ml_backend import template as template_module

HEADS = Path(__file__).parent / "data" / "heads"
TURN_DEG = 15.0
SCALE = 8.0
OFFSET = np.array([0.5, -1.0, 2.0])


@dataclass(frozen=True)
class Retopologised:
    """``vertices (V, 3)``, ``faces (F, 3)``, ``shapes (K, V, 3)`` the template's blendshapes on
    it (exact: midpoints of linear shapes), ``uv (V, 2)`` the template's UVs carried the same way,
    the similarity's ``scale``, and ``template_vertex (V_template,)`` where each template vertex
    went in the shuffle."""

    vertices: np.ndarray
    faces: np.ndarray
    shapes: np.ndarray
    scale: float
    uv: np.ndarray
    template_vertex: np.ndarray

    def landmarks(self, landmarks468: np.ndarray) -> np.ndarray:
        """``(468, 3)`` the true positions of the template's landmark vertices on this mesh."""
        return self.vertices[self.template_vertex[np.asarray(landmarks468)]]


def _turn(points: np.ndarray) -> np.ndarray:
    a = np.radians(TURN_DEG)
    rotation = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return points @ rotation.T * SCALE + OFFSET


def retopologised_template(seed: int = 0) -> Retopologised:
    face = template_module.load()
    faces = np.asarray(face.faces, np.int64)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = len(face.neutral) + inverse.reshape(3, -1).T  # (F, 3): midpoints of ab, bc, ca
    a, b, c = faces.T
    ab, bc, ca = mid.T
    split = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])

    def with_midpoints(points: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [points, points[..., unique[:, 0], :] / 2 + points[..., unique[:, 1], :] / 2], -2
        )

    vertices = with_midpoints(np.asarray(face.neutral, np.float64))
    shapes = with_midpoints(np.asarray(face.blendshapes, np.float64))
    uv = with_midpoints(np.asarray(face.uv, np.float64))
    order = np.random.default_rng(seed).permutation(len(vertices))
    position = np.argsort(order)
    return Retopologised(
        _turn(vertices[order]),
        position[split],
        _turn(shapes[:, order]),
        SCALE,
        uv[order],
        position[: len(face.neutral)],
    )


def stylized(
    points: np.ndarray, eye_centers: np.ndarray, gain: float = 1.35, radius: float = 0.03
) -> np.ndarray:
    """``points (..., V, 3)`` (template frame) with the eyes' surroundings scaled by ``gain``."""
    out = np.array(points, np.float64)
    rest = np.asarray(template_module.load().neutral, np.float64)
    for center in eye_centers:
        weight = np.clip(1 - np.linalg.norm(rest - center, axis=1) / radius, 0, 1) ** 2
        out = out + (rest - center) * (gain - 1) * weight[:, None]
    return out


def load_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles (fans of the polygons) of an OBJ file, turned from Y up to Z up."""
    vertices, faces = [], []
    for line in Path(path).read_text().splitlines():
        if line.startswith("v "):
            vertices.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            corners = [int(p.split("/")[0]) - 1 for p in line.split()[1:]]
            faces += [[corners[0], corners[i], corners[i + 1]] for i in range(1, len(corners) - 1)]
    v = np.asarray(vertices)
    return np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1), np.asarray(faces, np.int64)


def demosthenes() -> tuple[np.ndarray, np.ndarray]:
    return load_obj(HEADS / "demosthenes-low-res.obj")


def remeshed_head(name: str = "RemeshedHead", voxel_m: float = 0.002, keep: float = 0.35):
    """(bpy) The template's face (solidified) joined to an ellipsoid skull, a neck and two ears,
    voxel-remeshed and decimated; returns the object."""
    import bpy

    face = template_module.load()
    skin = np.asarray(face.face_part) == 0
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(face.neutral).tolist(), [], np.asarray(face.faces)[skin].tolist())
    head = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(head)
    head.modifiers.new("solid", "SOLIDIFY").thickness = 0.004
    parts = [head]
    for make, location, scale in (
        (bpy.ops.mesh.primitive_uv_sphere_add, (0, 0.045, 0.015), (0.075, 0.095, 0.105)),
        (bpy.ops.mesh.primitive_cylinder_add, (0, 0.05, -0.1), (0.05, 0.05, 0.06)),
        (bpy.ops.mesh.primitive_uv_sphere_add, (-0.076, 0.045, 0.0), (0.008, 0.018, 0.028)),
        (bpy.ops.mesh.primitive_uv_sphere_add, (0.076, 0.045, 0.0), (0.008, 0.018, 0.028)),
    ):
        make(location=location)
        bpy.context.active_object.scale = scale
        parts.append(bpy.context.active_object)
    for obj in parts:
        bpy.context.view_layer.objects.active = obj
        for modifier in list(obj.modifiers):
            bpy.ops.object.modifier_apply(modifier=modifier.name)
    bpy.ops.object.select_all(action="DESELECT")
    for obj in parts:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = head
    bpy.ops.object.transform_apply(location=True, rotation=True, scale=True)
    bpy.ops.object.join()
    remesh = head.modifiers.new("voxel", "REMESH")
    remesh.mode = "VOXEL"
    remesh.voxel_size = voxel_m
    bpy.ops.object.modifier_apply(modifier="voxel")
    head.modifiers.new("decimate", "DECIMATE").ratio = keep
    bpy.ops.object.modifier_apply(modifier="decimate")
    return head
