"""Outputs checked before the work: every verb refuses an unwritable output at once (exit 2, one line).

Root can write anywhere chmod allows, so the unwritable places are under ``/sys`` (refused even
for root), below a regular file, and in a folder that does not exist.  Each verb's computation is
replaced by a function that fails the test if called: the refusal must come before it.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from video_synth import jittered_video

import ml_backend.cli as cli
from ml_backend import outputs
from ml_backend.errors import InputError
from ml_backend.formats import motion as motion_format
from ml_backend.formats import persona as persona_format
from ml_backend.model.arkit import ARKIT_52

from conftest import REPO

NO_MODELS = "/nonexistent-facepersona-models"
SYS_FILE = Path("/sys/facepersona_test.out")
"""A file path no one can write, root included (sysfs refuses new files)."""
NEARLY_FULL_BYTES = 1_000_000
"""Free disk reported by a patched ``shutil.disk_usage``: less than any verb's estimate."""


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ml_backend.video import analyze

    root = tmp_path_factory.mktemp("outputs")
    video, _ = jittered_video(root / "astro.mp4", 6, seed=1)
    analyze(video, root / "work", select=3)
    return root / "work"


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A small persona, a 12-frame ARKit motion and a regular file to put paths under."""
    root = tmp_path_factory.mktemp("inputs")
    verts = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0, 0.1], [0.1, 0, 0.1]], np.float32)
    persona = persona_format.Persona(
        template_id="test-quad",
        blendshape_names=("jawOpen", "eyeBlinkLeft"),
        neutral=verts,
        blendshapes=verts[None] + np.array([0.01, 0.02], np.float32)[:, None, None],
        faces=np.array([[0, 1, 2], [1, 3, 2]], np.int32),
        uv=verts[:, [0, 2]] * 10,
        albedo=np.full((8, 8, 3), 0.6, np.float32),
        albedo_dynamic=np.zeros((2, 8, 8, 3), np.float32),
        masks=np.ones((2, 8, 8), np.float32),
    )
    zeros = np.zeros((12, 3), np.float32)
    weights = np.linspace(0, 1, 12 * len(ARKIT_52), dtype=np.float32).reshape(12, -1)
    motion = motion_format.Motion(ARKIT_52, weights, zeros, zeros, np.zeros((12, 27), np.float32), 24.0)
    (root / "plain_file").write_text("not a folder")
    return {
        "persona": persona_format.save(persona, root / "p.persona"),
        "motion": motion_format.save(motion, root / "m.npz"),
        "file": root / "plain_file",
    }


def unwritable(files: dict[str, Path], name: str) -> list[Path]:
    """Output paths for ``name`` that cannot be written: under /sys and below a regular file."""
    return [SYS_FILE.with_name(name), files["file"] / name]


def forbid(monkeypatch: pytest.MonkeyPatch, target: str) -> None:
    """Make ``target`` (``module.attribute``) fail the test if the verb gets as far as calling it."""
    module, _, name = target.rpartition(".")

    def computed(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"{target} ran before the output was checked")

    monkeypatch.setattr(f"{module}.{name}", computed)


def assert_refused(code: int, err: str, verb: str, path: Path) -> None:
    """Exit 2 and one stderr line, the verb's error naming ``path`` (or the folder it lies in)."""
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"facepersona {verb}: error: "), err
    assert str(path) in lines[0] or str(path.parent) in lines[0], err


# ----------------------------------------------------------------------------- outputs.py


def test_check_output_file_accepts_a_writable_place_and_writes_nothing(tmp_path: Path) -> None:
    assert outputs.check_output_file(tmp_path / "a.npz", 1000) == tmp_path / "a.npz"
    assert outputs.check_output_file(tmp_path / "new" / "deeper" / "a.npz", 1000, create_folder=True)
    assert outputs.check_output_dir(tmp_path / "made" / "later", 1000) == tmp_path / "made" / "later"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("create_folder", [False, True])
def test_check_output_file_refuses_unwritable_places(tmp_path: Path, create_folder: bool) -> None:
    plain = tmp_path / "plain"
    plain.write_text("x")
    refused = {
        SYS_FILE: "/sys is not writable",
        SYS_FILE.parent / "sub" / "x.csv": "/sys is not writable" if create_folder else "does not exist",
        plain / "x.csv": "is a file, not a folder",
        plain / "sub" / "x.csv": "is a file, not a folder" if create_folder else "does not exist",
        tmp_path: "it is a folder",
    }
    if not create_folder:
        refused[tmp_path / "missing" / "x.csv"] = "does not exist; create it first"
    for path, reason in refused.items():
        with pytest.raises(InputError, match=reason) as error:
            outputs.check_output_file(path, 1000, create_folder=create_folder)
        assert str(path) in str(error.value) and "\n" not in str(error.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]


def test_check_output_dir_refuses_unwritable_places(tmp_path: Path) -> None:
    plain = tmp_path / "plain"
    plain.write_text("x")
    for folder, reason in {
        Path("/sys/facepersona_test_dir"): "/sys is not writable",
        plain: "is a file, not a folder",
        plain / "sub": "is a file, not a folder",
    }.items():
        with pytest.raises(InputError, match=reason):
            outputs.check_output_dir(folder)
    with pytest.raises(InputError, match="does not exist; create it first"):
        outputs.check_output_dir(tmp_path / "missing", create=False)


def test_free_space_refusal_names_what_is_needed(tmp_path: Path) -> None:
    free = shutil.disk_usage(tmp_path).free
    with pytest.raises(InputError, match=r"needs about .* but only .* is free") as error:
        outputs.check_output_file(tmp_path / "big.npz", 2 * free + 1)
    assert str(tmp_path / "big.npz") in str(error.value)
    with pytest.raises(InputError, match="needs about"):
        outputs.check_output_dir(tmp_path / "new", 2 * free + 1)
    outputs.check_output_file(tmp_path / "small.npz", free // 4)
    assert list(tmp_path.iterdir()) == []


def test_describe_os_error_is_one_line_with_the_path_and_fix() -> None:
    text = outputs.describe_os_error(PermissionError(13, "Permission denied", "/sys/x.csv"), "cannot write")
    assert (
        text
        == "cannot write /sys/x.csv: Permission denied; choose a folder you can write to, or change its permissions"
    )


def test_estimates_bound_the_files_written(workdir: Path, tmp_path: Path) -> None:
    """The persona and motion estimates are upper bounds of real files, within a factor 2."""
    from ml_backend.cli.analyze import analysis_frames
    from ml_backend.personalize.feedforward import personalize
    from ml_backend.track import track

    persona = personalize(workdir, models_dir=NO_MODELS)
    size = persona_format.save(persona, tmp_path / "p.persona").stat().st_size
    assert size <= outputs.persona_estimate(512) <= 2 * size
    motion = track(workdir, persona)
    written = motion_format.save(motion, tmp_path / "m.npz").stat().st_size
    assert written <= outputs.motion_bytes(motion.num_frames, len(motion.names))
    assert analysis_frames(workdir) == motion.num_frames == 6
    assert analysis_frames(tmp_path) is None


# ----------------------------------------------------------------------------- engine verbs


def test_personalize_refuses_before_computing(workdir, files, monkeypatch, capsys) -> None:
    forbid(monkeypatch, "ml_backend.personalize.feedforward.personalize")
    for out in [*unwritable(files, "p.persona"), files["file"].parent / "missing" / "p.persona"]:
        code = cli.main(["personalize", str(workdir), "--out", str(out), "--models", NO_MODELS])
        assert_refused(code, capsys.readouterr().err, "personalize", out)


def test_track_refuses_before_computing_and_writes_no_motion(workdir, files, tmp_path, monkeypatch, capsys):
    forbid(monkeypatch, "ml_backend.track.track_with_report")
    motion = tmp_path / "ok.npz"
    for csv in unwritable(files, "take.csv"):
        code = cli.main(
            ["track", str(workdir), "--out", str(motion), "--csv", str(csv), "--models", NO_MODELS]
        )
        assert_refused(code, capsys.readouterr().err, "track", csv)
    for out in [*unwritable(files, "m.npz"), tmp_path / "missing" / "m.npz"]:
        code = cli.main(["track", str(workdir), "--out", str(out), "--models", NO_MODELS])
        assert_refused(code, capsys.readouterr().err, "track", out)
    assert list(tmp_path.iterdir()) == []


def test_track_ctrl_c_exits_130_and_keeps_the_last_motion(workdir, tmp_path, monkeypatch, capsys) -> None:
    """SIGINT during tracking: exit 130 like analyze, the motion file untouched."""
    import ml_backend.cli.track as engine

    def interrupting(args: object, label: str):
        def progress(fraction: float, message: str) -> None:
            os.kill(os.getpid(), signal.SIGINT)

        return progress

    monkeypatch.setattr(engine, "progress_for", interrupting)
    out = tmp_path / "m.npz"
    out.write_bytes(b"the last good motion")
    assert cli.main(["track", str(workdir), "--out", str(out), "--models", NO_MODELS]) == 130
    assert "cancelled" in capsys.readouterr().err
    assert out.read_bytes() == b"the last good motion"


def test_export_motion_checks_every_output_before_writing_any(files, tmp_path, capsys) -> None:
    csv = tmp_path / "ok.csv"
    for obj in unwritable(files, "face.obj"):
        code = cli.main(
            [
                *("export-motion", "--motion", str(files["motion"]), "--csv", str(csv)),
                *("--persona", str(files["persona"]), "--obj", str(obj), "--blendshapes"),
            ]
        )
        assert_refused(code, capsys.readouterr().err, "export-motion", obj)
    for bad in unwritable(files, "take.csv"):
        code = cli.main(["export-motion", "--motion", str(files["motion"]), "--csv", str(bad)])
        assert_refused(code, capsys.readouterr().err, "export-motion", bad)
    assert list(tmp_path.iterdir()) == []


def test_preview_refuses_before_rendering(workdir, files, monkeypatch, capsys) -> None:
    forbid(monkeypatch, "ml_backend.cli.preview.render_reconstruction")
    forbid(monkeypatch, "ml_backend.personalize.feedforward.personalize")
    for out in [*unwritable(files, "preview.mp4"), files["file"] / "sub" / "preview.mp4"]:
        code = cli.main(["preview", str(workdir), "--out", str(out)])
        assert_refused(code, capsys.readouterr().err, "preview", out)


def test_preview_writer_names_an_unwritable_folder_not_the_codec() -> None:
    from ml_backend.cli.preview import PANEL_PX, write_preview

    panel = np.zeros((PANEL_PX, PANEL_PX, 3), np.uint8)
    with pytest.raises(InputError, match="/sys is not writable") as error:
        write_preview(SYS_FILE.with_name("p.mp4"), [[panel], [panel]], ["a", "b"], 12.0)
    assert "OpenCV" not in str(error.value)


def test_analyze_refuses_before_analyzing(workdir, files, monkeypatch, capsys) -> None:
    forbid(monkeypatch, "ml_backend.video.pipeline.analyze")
    video = workdir.parent / "astro.mp4"
    for out in [Path("/sys/facepersona_work"), files["file"], files["file"] / "work"]:
        code = cli.main(["analyze", str(video), "--out", str(out)])
        assert_refused(code, capsys.readouterr().err, "analyze", out)


def test_analyze_refuses_a_disk_without_room_for_its_estimate(workdir, tmp_path, monkeypatch, capsys):
    """The estimate grows with the frames analyzed (cache.STREAMED's items and the crops)."""
    from ml_backend.video import cache
    from ml_backend.video.pipeline import estimate_bytes

    forbid(monkeypatch, "ml_backend.video.pipeline.analyze")
    per_frame = sum(np.prod(shape) * np.dtype(dtype).itemsize for shape, dtype in cache.STREAMED.values())
    assert estimate_bytes(600) - estimate_bytes(300) >= 300 * per_frame
    full = shutil.disk_usage(tmp_path)._replace(free=estimate_bytes(1))
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda path: full)
    code = cli.main(["analyze", str(workdir.parent / "astro.mp4"), "--out", str(tmp_path / "work")])
    assert_refused(code, capsys.readouterr().err, "analyze", tmp_path / "work")
    assert not (tmp_path / "work").exists()


def test_train_personalization_refuses_before_torch(workdir, files) -> None:
    """Refused before torch is imported or a net is built (a child Python, so nothing is preloaded)."""
    script = (
        "import sys, ml_backend.cli as cli\n"
        "code = cli.main(sys.argv[1:])\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
        "raise SystemExit(code)\n"
    )
    for out in [Path("/sys/facepersona_tuned"), files["file"], files["file"] / "tuned"]:
        argv = ["train-personalization", str(workdir), "--out", str(out), "--models", NO_MODELS]
        result = subprocess.run(
            [sys.executable, "-c", script, *argv], capture_output=True, text=True, cwd=REPO, timeout=120
        )
        assert_refused(result.returncode, result.stderr, "train-personalization", out)


def test_demo_refuses_before_analyzing(files, tmp_path, monkeypatch, capsys) -> None:
    forbid(monkeypatch, "ml_backend.video.analyze")
    argv = ["demo", "--finetune-seconds", "0", "--models", NO_MODELS, "--out"]
    for out in [Path("/sys/facepersona_demo"), files["file"] / "demo"]:
        assert_refused(cli.main([*argv, str(out)]), capsys.readouterr().err, "demo", out)
    full = shutil.disk_usage(tmp_path)._replace(free=NEARLY_FULL_BYTES)
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda path: full)
    code = cli.main([*argv, str(tmp_path / "demo")])
    assert_refused(code, capsys.readouterr().err, "demo", tmp_path / "demo")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- Blender verbs


@pytest.mark.parametrize("verb", ["blend", "retarget", "generate-keys"])
def test_blender_verbs_refuse_before_starting_blender(verb, files, monkeypatch, capsys) -> None:
    forbid(monkeypatch, "ml_backend.cli.blender_bridge.subprocess.run")
    inputs = {
        "blend": ["--persona", str(files["persona"]), "--motion", str(files["motion"])],
        "retarget": ["--motion", str(files["motion"]), "--rig", str(files["persona"])],
        "generate-keys": ["--rig", str(files["persona"])],
    }[verb]
    for out in unwritable(files, "out.blend"):
        code = cli.main([verb, *inputs, "--out", str(out)])
        assert_refused(code, capsys.readouterr().err, verb, out)


@pytest.mark.blender
@pytest.mark.parametrize("verb", ["blend", "retarget", "generate-keys"])
def test_batch_verbs_refuse_before_building(verb, files, capsys) -> None:
    """Inside Blender: the check comes before the persona or rig is read (they are not even valid)."""
    from facepersona_addon import batch

    garbage = files["file"]
    inputs = {
        "blend": ["--persona", str(garbage), "--motion", str(files["motion"])],
        "retarget": ["--motion", str(files["motion"]), "--rig", str(garbage)],
        "generate-keys": ["--rig", str(garbage)],
    }[verb]
    for out in unwritable(files, "out.blend"):
        code = batch.main([verb, *inputs, "--out", str(out)])
        assert_refused(code, capsys.readouterr().err, verb, out)


@pytest.mark.blender
def test_batch_save_failure_is_one_line(empty_scene, capsys) -> None:
    from facepersona_addon import batch

    with pytest.raises(InputError, match="cannot write /sys/") as error:
        batch._save(SYS_FILE.with_name("x.blend"))
    assert "\n" not in str(error.value)


@pytest.mark.blender
def test_batch_turns_an_os_error_into_one_line(files, monkeypatch, capsys) -> None:
    from facepersona_addon import batch

    def failing(args: object) -> list[str]:
        raise PermissionError(13, "Permission denied", "/somewhere/out.blend")

    monkeypatch.setitem(batch.VERBS, "blend", failing)
    code = batch.main(["blend", "--persona", str(files["persona"]), "--out", "/somewhere/out.blend"])
    assert_refused(code, capsys.readouterr().err, "blend", Path("/somewhere/out.blend"))
