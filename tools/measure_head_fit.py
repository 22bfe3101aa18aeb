"""Measure the landmark fit and the generated shape keys on head meshes that are not the template.

Meshes (``tests/head_meshes.py``): the template re-topologised (every triangle split in four,
shuffled, scaled x8, turned), the template's face voxel-remeshed onto a head with skull, neck and
ears, big eyes on a template-shaped mesh, and the Demosthenes scan (CC BY 4.0).  Prints, per
mesh, the landmark error where the truth is known (% of the eye distance), the fit's surface RMS,
the time, and per key the generated key's mean error against the template's own key over the
moving vertices beside the key's mean motion (mm, template scale).  Writes a figure of each
mesh at rest (with the landmarks), jawOpen, mouthSmileLeft and eyeBlinkLeft.

Usage: ``python tools/measure_head_fit.py [--figure docs/head_keys.png]`` (needs bpy).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

from head_meshes import demosthenes, remeshed_head, retopologised_template, stylized  # noqa: E402

from ml_backend import template as template_module  # noqa: E402
from ml_backend.transfer import head_views  # noqa: E402
from ml_backend.transfer.closest import TriangleMeshQuery  # noqa: E402
from ml_backend.transfer.head_alignment import align_detected  # noqa: E402
from ml_backend.transfer.head_landmarks import find_head_landmarks  # noqa: E402
from ml_backend.transfer.shape_key_transfer import generate_shape_keys  # noqa: E402

KEYS = ("jawOpen", "eyeBlinkLeft", "mouthSmileLeft", "browInnerUp", "mouthPucker", "mouthFunnel", "cheekPuff")
SHOWN = ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft")
MOVING_M = 0.0005
"""A vertex counts as moving in a key when its true motion exceeds this (template meters)."""


def _meshes(face) -> list[dict]:
    """Each mesh with its truth where known: landmark vertices and per-key true positions."""
    import bpy

    out = []
    retopo = retopologised_template()
    out.append(
        {
            "name": "template re-topologised (x8, turned)",
            "vertices": retopo.vertices,
            "faces": retopo.faces,
            "scale": retopo.scale,
            "landmarks": retopo.landmarks(face.landmarks468),
            "truth": {n: retopo.shapes[face.names.index(n)] for n in KEYS},
        }
    )
    bpy.ops.wm.read_homefile(use_empty=True)
    head = remeshed_head()
    head.data.calc_loop_triangles()
    vertices = np.array([v.co[:] for v in head.data.vertices], np.float64)
    faces = np.array([t.vertices[:] for t in head.data.loop_triangles], np.int64)
    skin = np.asarray(face.faces)[np.asarray(face.face_part) == 0]
    closest = TriangleMeshQuery(face.neutral, skin).query(vertices)
    truth = {}
    for name in KEYS:
        offsets = np.asarray(face.blendshapes[face.names.index(name)] - face.neutral, np.float64)
        moved = vertices + np.einsum("vc,vcd->vd", closest.bary, offsets[skin[closest.face]])
        truth[name] = np.where((closest.distance < 0.0015)[:, None], moved, np.nan)
    out.append(
        {
            "name": "remeshed head (skull, neck, ears; lips and lids fused)",
            "vertices": vertices,
            "faces": faces,
            "scale": 1.0,
            "landmarks": None,
            "truth": truth,
        }
    )
    centers = np.stack(
        [face.neutral[[33, 133, 159, 145]].mean(0), face.neutral[[263, 362, 386, 374]].mean(0)]
    )
    big = np.vstack([stylized(face.neutral, centers), [[0.0, 0.2, 0.0]]])
    out.append({"name": "big eyes (1.35x)", "vertices": big, "faces": np.asarray(face.faces), "scale": 1.0})
    vertices, faces = demosthenes()
    out.append({"name": "Demosthenes scan (CC BY 4.0)", "vertices": vertices, "faces": faces, "scale": None})
    return out


def _measure(face, mesh: dict) -> tuple[list[str], dict, object, object]:
    started = time.monotonic()
    found = find_head_landmarks(mesh["vertices"], mesh["faces"], name=mesh["name"])
    alignment = align_detected(
        found, mesh["vertices"], mesh["faces"], face.neutral, face.faces, face.landmarks468
    )
    fitted = time.monotonic() - started
    shapes = np.asarray(face.blendshapes, np.float64)
    keys = generate_shape_keys(
        mesh["vertices"], mesh["faces"], alignment, face.neutral, shapes, face.faces, tuple(face.names)
    )
    made = time.monotonic() - started - fitted
    cells = [mesh["name"], f"{len(mesh['vertices']):,}", f"{found.found.sum()}"]
    if mesh.get("landmarks") is not None:
        eye = np.linalg.norm(mesh["landmarks"][33] - mesh["landmarks"][263])
        error = np.linalg.norm(found.points - mesh["landmarks"], axis=1) / eye
        cells.append(f"{100 * np.nanmedian(error):.1f} / {100 * np.nanpercentile(error, 90):.1f}")
    else:
        cells.append("-")
    cells += [f"{alignment.rms_m * 1000:.2f}", f"{fitted:.1f} + {made:.1f}"]
    per_key = {}
    scale = mesh.get("scale") or 1.0
    for name, truth in mesh.get("truth", {}).items():
        motion = np.linalg.norm(truth - mesh["vertices"], axis=1)
        moving = np.isfinite(motion) & (motion > MOVING_M * scale)
        error = np.linalg.norm(keys.positions[keys.names.index(name)] - truth, axis=1)
        per_key[name] = (error[moving].mean() / scale * 1000, motion[moving].mean() / scale * 1000)
    return cells, per_key, found, keys


def _albedo_check(face) -> str:
    """Albedo transfer through the detected fit onto the re-topologised template, whose UVs are the
    template's: the transferred map should be the template's own map where the face is fully in."""
    from ml_backend.formats.persona import from_template
    from ml_backend.transfer import SourceSurface, TargetSurface, transfer_textures

    retopo = retopologised_template()
    found = find_head_landmarks(retopo.vertices, retopo.faces, name="retopologised")
    alignment = align_detected(
        found, retopo.vertices, retopo.faces, face.neutral, face.faces, face.landmarks468
    )
    persona = from_template(face, {"model": "template"})
    size = 256
    result = transfer_textures(
        SourceSurface.from_persona(persona),
        TargetSurface(retopo.vertices, retopo.faces, retopo.uv[retopo.faces]),
        alignment.point_map,
        size,
    )
    import cv2

    truth = cv2.resize(np.asarray(persona.albedo, np.float32), (size, size), interpolation=cv2.INTER_AREA)
    inside = result.covered & (result.weight > 0.999)
    error = np.abs(result.albedo - truth).max(axis=2)[inside]
    return (
        f"albedo through the detected fit onto the re-topologised template ({size} px, {inside.sum()} texels "
        f"fully on the face): |error| median {np.median(error):.4f}, 95th percentile {np.percentile(error, 95):.4f}"
    )


def _figure_row(mesh: dict, found, keys) -> np.ndarray:
    import cv2

    points = found.points[found.found]
    center, extent = points.mean(0), np.ptp(points, 0).max() * 1.35
    camera = head_views.frame_camera(
        np.stack([center - extent / 2, center + extent / 2]), head_views.look_from(20), fill=0.95
    )
    images = []
    rest = head_views.render_view(mesh["vertices"], mesh["faces"], camera).image.copy()
    for x, y in camera.project(camera.to_view(points)):
        cv2.circle(rest, (int(x), int(y)), 2, (40, 200, 255), -1, cv2.LINE_AA)
    images.append(rest)
    for name in SHOWN:
        images.append(
            head_views.render_view(keys.positions[keys.names.index(name)], mesh["faces"], camera).image
        )
    return np.concatenate(images, axis=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, default=REPO / "docs" / "head_keys.png")
    args = parser.parse_args(argv)
    import cv2

    face = template_module.load()
    rows, tables, figure = [], [], []
    for mesh in _meshes(face):
        cells, per_key, found, keys = _measure(face, mesh)
        rows.append(cells)
        if per_key:
            tables.append((mesh["name"], per_key))
        figure.append(_figure_row(mesh, found, keys))
    print(
        "| mesh | vertices | landmarks found | landmark error, median / p90 (% eye distance) | surface fit RMS (mm) | seconds: fit + 56 keys |"
    )
    print("|---|---|---|---|---|---|")
    for cells in rows:
        print("| " + " | ".join(cells) + " |")
    for name, per_key in tables:
        print(f"\n{name}: generated key vs the template's own, mean over moving vertices (mm)")
        print("| key | error | motion |\n|---|---|---|")
        for key, (error, motion) in per_key.items():
            print(f"| {key} | {error:.2f} | {motion:.2f} |")
    print("\n" + _albedo_check(face))
    image = np.concatenate(figure, axis=0)
    cv2.imwrite(
        str(args.figure), cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)[:, :, ::-1]
    )
    print(f"\nwrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
