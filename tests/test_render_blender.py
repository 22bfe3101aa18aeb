"""An independent renderer agrees: Blender (Workbench) renders the same mesh, pose and camera.

The Blender camera reproduces ``ml_backend.model.camera.intrinsics`` exactly: horizontal sensor
fit, focal length in mm = focal_px * sensor_width / width, zero shift (principal point at the
center); it sits at the default camera position (Blender -Y, ``DEFAULT_DISTANCE_M``)
looking +Y.  The object uses rotation_mode 'XYZ' and the location whose camera-frame
translation is ``camera.blender_to_camera(location)``.

Blender runs in a child process (this file executed as a script): importing bpy into the
pytest process breaks later torch code there (``torch.optim`` segfaults after bpy is loaded).
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ml_backend.model.camera import CROP_FOCAL_PX, CROP_SIZE, DEFAULT_DISTANCE_M, blender_to_camera
from ml_backend.render.meshes import uv_sphere

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module"),
]

SENSOR_WIDTH_MM = 36.0


EULER_XYZ = (0.35, -0.25, 0.6)
LOCATION_M = (0.015, -0.05, -0.01)


def _blob() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An asymmetric bumpy closed mesh (so the silhouette depends on the pose)."""
    mesh = uv_sphere(40, 80, 0.08)
    v = mesh.vertices
    polar = np.arccos(np.clip(v[:, 2] / 0.08, -1, 1))
    azimuth = np.arctan2(v[:, 1], v[:, 0])
    radius = 1.0 + 0.25 * np.sin(3 * polar) * np.cos(2 * azimuth) + 0.1 * np.cos(5 * azimuth)
    return v * radius[:, None] * np.array([1.0, 0.8, 1.3]), mesh.faces, mesh.uv


def _blender_render(vertices: np.ndarray, faces: np.ndarray, out_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Silhouette (H, W) bool and projected vertices (V, 2) px from Blender (call in a child process)."""
    import bpy
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mesh = bpy.data.meshes.new("blob")
    mesh.from_pydata(vertices.tolist(), [], faces.tolist())
    obj = bpy.data.objects.new("blob", mesh)
    scene.collection.objects.link(obj)
    obj.rotation_mode = "XYZ"
    obj.rotation_euler = EULER_XYZ
    obj.location = LOCATION_M

    cam_data = bpy.data.cameras.new("crop")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = SENSOR_WIDTH_MM
    cam_data.lens = CROP_FOCAL_PX * SENSOR_WIDTH_MM / CROP_SIZE
    cam_data.shift_x = cam_data.shift_y = 0.0
    cam_data.clip_start = 0.01
    cam = bpy.data.objects.new("crop", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (0.0, -DEFAULT_DISTANCE_M, 0.0)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)  # looks along +Y, image up = +Z
    scene.camera = cam

    render = scene.render
    render.engine = "BLENDER_WORKBENCH"
    render.resolution_x = render.resolution_y = CROP_SIZE
    render.resolution_percentage = 100
    render.pixel_aspect_x = render.pixel_aspect_y = 1.0
    render.film_transparent = True
    scene.display.render_aa = "OFF"
    scene.display.shading.light = "FLAT"
    render.image_settings.file_format = "PNG"
    render.image_settings.color_mode = "RGBA"
    render.filepath = str(out_path)
    bpy.context.view_layer.update()
    bpy.ops.render.render(write_still=True)

    image = bpy.data.images.load(str(out_path))
    rgba = np.array(image.pixels[:], dtype=np.float32).reshape(CROP_SIZE, CROP_SIZE, 4)[::-1]
    silhouette = rgba[..., 3] > 0.5
    world = obj.matrix_world
    ndc = [world_to_camera_view(scene, cam, world @ Vector(v)) for v in vertices]
    pixels = np.array([(p.x * CROP_SIZE, (1.0 - p.y) * CROP_SIZE) for p in ndc])
    return silhouette, pixels


def _blender_in_child(
    vertices: np.ndarray, faces: np.ndarray, tmp_path: Path
) -> tuple[np.ndarray, np.ndarray]:
    np.savez(tmp_path / "mesh.npz", vertices=vertices, faces=faces)
    command = [sys.executable, __file__, str(tmp_path)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    with np.load(tmp_path / "blender.npz") as result:
        return result["silhouette"], result["pixels"]


def test_silhouette_and_projection_agree_with_blender(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("numba")
    from ml_backend.render.pose import pose_to_camera
    from ml_backend.render.renderer import FaceRenderer
    from ml_backend.render.shading import neutral_sh

    vertices, faces, uv = _blob()
    landmark_idx = np.arange(0, len(vertices), 37)
    silhouette_bl, pixels_bl = _blender_in_child(vertices, faces, tmp_path)

    renderer = FaceRenderer(faces, uv, landmarks68=landmark_idx, dtype=torch.float64)
    translation = torch.as_tensor(blender_to_camera(np.array(LOCATION_M)))[None]
    cam = pose_to_camera(
        torch.as_tensor(vertices)[None], torch.tensor([EULER_XYZ], dtype=torch.float64), translation
    )
    out = renderer(
        cam, torch.full((3, 4, 4), 0.5, dtype=torch.float64), neutral_sh(1, device="cpu", dtype=torch.float64)
    )
    silhouette = out.coverage[0, 0].numpy() > 0.5

    iou = (silhouette & silhouette_bl).sum() / (silhouette | silhouette_bl).sum()
    assert silhouette.sum() > 2000
    assert iou > 0.98, f"silhouette IoU with Blender {iou:.4f}"
    error_px = np.linalg.norm(out.landmarks68[0].numpy() - pixels_bl[landmark_idx], axis=1)
    assert error_px.max() < 0.5, f"landmark projection differs from Blender by {error_px.max():.3f} px"


if __name__ == "__main__":
    job = Path(sys.argv[1])
    with np.load(job / "mesh.npz") as mesh:
        silhouette, pixels = _blender_render(mesh["vertices"], mesh["faces"], job / "blob.png")
    np.savez(job / "blender.npz", silhouette=silhouette, pixels=pixels)
