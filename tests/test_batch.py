"""Batch verbs through a child Python with bpy: `facepersona blend` and `facepersona retarget`."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from ml_backend.cli.blender_bridge import run_in_blender
from ml_backend.formats import motion as motion_format
from ml_backend.formats import persona as persona_format
from ml_backend.model.arkit import ARKIT_52

from conftest import REPO

pytestmark = pytest.mark.blender

NAMES = ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft")


def small_persona() -> persona_format.Persona:
    verts = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0, 0.1], [0.1, 0, 0.1]], np.float32)
    shapes = verts[None] + np.array([0.01, 0.02, 0.03], np.float32)[:, None, None]
    dynamic = np.zeros((3, 8, 8, 3), np.float32)
    dynamic[1] = 0.1
    return persona_format.Persona(
        template_id="test-quad",
        blendshape_names=NAMES,
        neutral=verts,
        blendshapes=shapes,
        faces=np.array([[0, 1, 2], [1, 3, 2]], np.int32),
        uv=verts[:, [0, 2]] * 10,
        albedo=np.full((8, 8, 3), 0.6, np.float32),
        albedo_dynamic=dynamic,
        masks=np.ones((3, 8, 8), np.float32),
    )


def take(frames: int = 12) -> motion_format.Motion:
    weights = np.linspace(0, 1, frames * len(ARKIT_52), dtype=np.float32).reshape(frames, -1)
    zeros = np.zeros((frames, 3), np.float32)
    return motion_format.Motion(ARKIT_52, weights, zeros, zeros, np.zeros((frames, 27), np.float32), 24.0)


def inspect(blend: str, code: str) -> str:
    script = f"import bpy\nbpy.ops.wm.open_mainfile(filepath={blend!r})\n{code}"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_blend_writes_persona_with_material_and_animation(tmp_path) -> None:
    persona_format.save(small_persona(), tmp_path / "p.fpersona")
    motion_format.save(take(), tmp_path / "m.npz")
    out = tmp_path / "out.blend"
    code = run_in_blender(
        "blend",
        ["--persona", str(tmp_path / "p.fpersona"), "--motion", str(tmp_path / "m.npz"), "--out", str(out)],
    )
    assert code == 0 and out.is_file()
    printed = inspect(
        str(out),
        "o = bpy.data.objects['Persona']; k = o.data.shape_keys\n"
        "print([b.name for b in k.key_blocks][1:])\n"
        "print(k.animation_data.action.name, len(o.data.materials))\n"
        "bpy.context.scene.frame_set(12); print(round(k.key_blocks['jawOpen'].value, 4))",
    )
    lines = printed.strip().splitlines()[-3:]
    assert lines[0] == str(list(NAMES))
    assert lines[1] == "PersonaMotion 1"
    col = ARKIT_52.index("jawOpen")
    assert float(lines[2]) == pytest.approx(take().weights[11, col], abs=1e-4)


@pytest.mark.parametrize(("fit", "scene", "last_key"), [(None, "25 1 24", 24), ("RESAMPLE", "24 1 250", 23)])
def test_blend_fits_a_25_fps_take_to_the_timeline(tmp_path, fit, scene, last_key) -> None:
    """24 frames at 25 fps in a new 24 fps scene (frames 1-250): by default the scene takes the
    clip's rate and length; resampled, 0.92 s at 24 fps ends on frame 1 + 22.08 -> 23."""
    persona_format.save(small_persona(), tmp_path / "p.fpersona")
    motion_format.save(dataclasses.replace(take(24), fps=25.0), tmp_path / "m.npz")
    out = tmp_path / "out.blend"
    arguments = [
        "--persona",
        str(tmp_path / "p.fpersona"),
        "--motion",
        str(tmp_path / "m.npz"),
        "--out",
        str(out),
    ]
    assert run_in_blender("blend", arguments + (["--timeline", fit] if fit else [])) == 0
    printed = inspect(
        str(out),
        "s = bpy.context.scene; k = bpy.data.objects['Persona'].data.shape_keys; a = k.animation_data.action\n"
        "f = a.layers[0].strips[0].channelbag(k.animation_data.action_slot).fcurves[0]\n"
        "xs = [p.co[0] for p in f.keyframe_points]\n"
        "print(s.render.fps, s.frame_start, s.frame_end, all(x == int(x) for x in xs), int(xs[-1]))",
    )
    assert printed.strip().splitlines()[-1] == f"{scene} True {last_key}"


def test_blend_refuses_to_overwrite_and_reports_bad_persona(tmp_path) -> None:
    out = tmp_path / "exists.blend"
    out.write_bytes(b"artist data")
    persona_format.save(small_persona(), tmp_path / "p.fpersona")
    assert run_in_blender("blend", ["--persona", str(tmp_path / "p.fpersona"), "--out", str(out)]) == 2
    assert out.read_bytes() == b"artist data"
    (tmp_path / "bad.fpersona").write_bytes(b"not a zip")
    assert (
        run_in_blender(
            "blend", ["--persona", str(tmp_path / "bad.fpersona"), "--out", str(tmp_path / "x.blend")]
        )
        == 2
    )
    assert not (tmp_path / "x.blend").exists()


def test_retarget_batch_writes_a_copy_of_the_rig(tmp_path) -> None:
    rig = tmp_path / "rig.blend"
    build = (
        "import bpy\nbpy.ops.wm.read_homefile(use_empty=True)\n"
        "bpy.ops.mesh.primitive_plane_add()\no = bpy.context.object; o.name = 'Rig'\n"
        "o.shape_key_add(name='Basis')\n"
        "for n in ('Jaw_Open', 'Eye_Blink_L', 'Ears'): o.shape_key_add(name=n)\n"
        f"bpy.ops.wm.save_as_mainfile(filepath={str(rig)!r})\n"
    )
    subprocess.run([sys.executable, "-c", build], check=True, capture_output=True, timeout=300)
    before = rig.read_bytes()
    motion_format.save(take(), tmp_path / "m.npz")
    out = tmp_path / "retargeted.blend"
    assert (
        run_in_blender(
            "retarget", ["--motion", str(tmp_path / "m.npz"), "--rig", str(rig), "--out", str(out)]
        )
        == 0
    )
    assert rig.read_bytes() == before
    printed = inspect(
        str(out),
        "k = bpy.data.objects['Rig'].data.shape_keys\n"
        "cb = k.animation_data.action.layers[0].strips[0].channelbag(k.animation_data.action_slot)\n"
        "print(sorted(f.data_path for f in cb.fcurves))",
    )
    assert printed.strip().splitlines()[-1] == str(
        sorted(['key_blocks["Eye_Blink_L"].value', 'key_blocks["Jaw_Open"].value'])
    )
    assert (
        run_in_blender(
            "retarget", ["--motion", str(tmp_path / "m.npz"), "--rig", str(rig), "--out", str(rig)]
        )
        == 2
    )


def test_batch_help_lists_verbs() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "facepersona_addon.batch", "--help"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert result.returncode == 0 and "blend" in result.stdout and "retarget" in result.stdout


def test_cli_passes_options_first_to_the_blender_verbs(tmp_path, capfd) -> None:
    """`facepersona blend --persona P --out O` and `retarget ... --help` as docs/extension.md writes them."""
    import ml_backend.cli as cli

    for verb in ("blend", "retarget"):
        assert cli.main([verb, "--help"]) == 0
        assert f"usage: facepersona {verb}" in capfd.readouterr().out
    persona_format.save(small_persona(), tmp_path / "p.fpersona")
    out = tmp_path / "cli.blend"
    assert cli.main(["blend", "--persona", str(tmp_path / "p.fpersona"), "--out", str(out)]) == 0
    assert out.is_file()


def test_batch_child_refuses_an_unwritable_out_in_one_line(tmp_path) -> None:
    """`python -m facepersona_addon.batch` (what `blender -c` runs): exit 2, one line, nothing built."""
    motion_format.save(take(), tmp_path / "m.npz")
    (tmp_path / "rig.blend").write_bytes(b"not read: the output is checked first")
    out = "/sys/facepersona_test.blend"
    result = subprocess.run(
        [
            *(sys.executable, "-m", "facepersona_addon.batch", "retarget"),
            *("--motion", str(tmp_path / "m.npz"), "--rig", str(tmp_path / "rig.blend"), "--out", out),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("facepersona retarget: error: cannot write " + out)


def test_a_rig_that_is_not_a_blend_file_is_one_line_error(tmp_path) -> None:
    """A text file given as --rig: exit 2 with the verb's error naming it, no traceback."""
    rig = tmp_path / "notes.blend"
    rig.write_text("not a blend file\n")
    motion_format.save(take(), tmp_path / "m.npz")
    for verb, extra in (("retarget", ["--motion", str(tmp_path / "m.npz")]), ("generate-keys", [])):
        command = [
            sys.executable,
            "-m",
            "ml_backend.cli",
            verb,
            "--rig",
            str(rig),
            "--out",
            str(tmp_path / "o.blend"),
        ]
        result = subprocess.run([*command, *extra], capture_output=True, text=True, timeout=300, cwd=REPO)
        assert result.returncode == 2, result.stderr
        assert "Traceback" not in result.stderr + result.stdout
        assert f"facepersona {verb}: error: {rig}: Blender cannot open it" in result.stderr
        assert not (tmp_path / "o.blend").exists()
