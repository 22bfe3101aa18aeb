"""CLI verbs personalize / track / export-motion / train-personalization / demo / bench: help, outputs, bad input."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from video_synth import jittered_video

import ml_backend.cli as cli
from ml_backend.formats import motion as motion_format

NO_MODELS = "/nonexistent-facepersona-models"
VERBS = ("personalize", "track", "export-motion", "train-personalization", "demo", "bench", "preview")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ml_backend.video import analyze

    root = tmp_path_factory.mktemp("cli")
    video, _ = jittered_video(root / "astro.mp4", 6, seed=1)
    analyze(video, root / "work", select=3)
    return root / "work"


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_has_help(verb: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main([verb, "--help"])
    assert exit_info.value.code == 0
    assert "usage: facepersona" in capsys.readouterr().out


def test_personalize_track_export(workdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    persona = tmp_path / "p.persona"
    assert cli.main(["personalize", str(workdir), "--out", str(persona), "--models", NO_MODELS]) == 0
    motion_path = tmp_path / "m.npz"
    csv = tmp_path / "m.csv"
    code = cli.main(
        [
            "track",
            str(workdir),
            "--persona",
            str(persona),
            "--out",
            str(motion_path),
            "--csv",
            str(csv),
            "--models",
            NO_MODELS,
            "--neutral",
            "auto",
            "--progress-json",
        ]
    )
    assert code == 0
    final = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert final["motion"] == str(motion_path) and final["frames"] == 6 and final["nme"] < 0.1
    motion = motion_format.load(motion_path)
    assert motion.num_frames == 6 and "jawOpen" in motion.names
    assert csv.read_text().startswith("Timecode,BlendShapeCount,EyeBlinkLeft")
    obj = tmp_path / "face.obj"
    csv2 = tmp_path / "again.csv"
    assert (
        cli.main(
            [
                "export-motion",
                "--motion",
                str(motion_path),
                "--csv",
                str(csv2),
                "--persona",
                str(persona),
                "--obj",
                str(obj),
                "--blendshapes",
            ]
        )
        == 0
    )
    assert csv2.read_text() == csv.read_text()
    assert obj.read_text().count("\nf ") > 1000 and obj.with_suffix(".albedo.png").is_file()
    assert (tmp_path / "face_blendshapes" / "jawOpen.obj").is_file()


def test_bad_inputs_fail_cleanly(workdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    persona = tmp_path / "p.persona"
    assert cli.main(["personalize", str(workdir), "--out", str(persona), "--models", NO_MODELS]) == 0
    truncated = tmp_path / "truncated.persona"
    truncated.write_bytes(persona.read_bytes()[: persona.stat().st_size // 2])
    out = tmp_path / "m.npz"
    assert (
        cli.main(
            ["track", str(workdir), "--persona", str(truncated), "--out", str(out), "--models", NO_MODELS]
        )
        == 2
    )
    assert not out.exists()
    assert "error" in capsys.readouterr().err
    assert (
        cli.main(["track", str(workdir), "--neutral", "999", "--out", str(out), "--models", NO_MODELS]) == 2
    )
    assert "neutral frame 999" in capsys.readouterr().err and not out.exists()
    assert cli.main(["personalize", str(workdir), "--frames", "3,x", "--models", NO_MODELS]) == 2
    odd = motion_format.Motion(
        names=("Jaw_Open_custom", "Smile"),
        weights=np.zeros((3, 2)),
        rotation=np.zeros((3, 3)),
        translation=np.zeros((3, 3)),
        sh=np.zeros((3, 27)),
        fps=30.0,
    )
    odd_path = motion_format.save(odd, tmp_path / "odd.npz")
    csv = tmp_path / "odd.csv"
    assert cli.main(["export-motion", "--motion", str(odd_path), "--csv", str(csv)]) == 2
    assert "none of its 2 channels" in capsys.readouterr().err and not csv.exists()
    other = tmp_path / "other_version.npz"
    with zipfile.ZipFile(odd_path) as src, zipfile.ZipFile(other, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "version.npy":
                import io

                buffer = io.BytesIO()
                np.save(buffer, np.int64(99))
                data = buffer.getvalue()
            dst.writestr(item, data)
    assert cli.main(["export-motion", "--motion", str(other), "--csv", str(csv)]) == 2
    assert not csv.exists()
    assert cli.main(["export-motion", "--motion", str(odd_path)]) == 2


@pytest.mark.slow
def test_bench_prints_one_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["bench", "--finetune-seconds", "0", "--models", NO_MODELS]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    table = [line for line in lines if line.startswith(("|", "+"))]
    assert table[0].startswith("+") and table[-1].startswith("+")
    text = "\n".join(table)
    for key in ("machine", "analyze", "personalize", "track (", "ms/frame", "NME", "CPUs"):
        assert key in text
    import re

    # Without nets the persona is the template: its error against the sample's true face is the template's.
    found = re.search(r"true face\s*\|\s*([0-9.]+) mm \(template ([0-9.]+) mm", text)
    assert found and found.group(1) == found.group(2) and float(found.group(1)) > 0.5, text


def test_preview_writes_input_beside_persona(workdir: Path, tmp_path: Path, capsys) -> None:
    import cv2

    out = tmp_path / "preview.mp4"
    assert cli.main(["preview", str(workdir), "--out", str(out), "--progress-json"]) == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert record["preview_path"] == str(out)
    capture = cv2.VideoCapture(str(out))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    ok, frame = capture.read()
    assert ok and frame.shape[1] == 2 * frame.shape[0]
    # The tracked landmarks are drawn on the input panel (green dots over the face).
    left = frame[:, : frame.shape[0]].astype(int)
    green = (left[:, :, 1] > 200) & (left[:, :, 2] < 150) & (left[:, :, 0] < 170)
    assert green.sum() > 100
    assert cli.main(["preview", str(workdir), "--out", str(out), "--step", "0"]) == 2


def test_preview_takes_a_live_link_take(workdir: Path, tmp_path: Path) -> None:
    """``preview --motion take.csv``: the take's channels are matched to the persona's by name."""
    import cv2

    from ml_backend.formats import livelink
    from ml_backend.track import track

    livelink.write_csv(track(workdir), tmp_path / "take.csv")
    out = tmp_path / "preview.mp4"
    assert cli.main(["preview", str(workdir), "--out", str(out), "--motion", str(tmp_path / "take.csv")]) == 0
    assert int(cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    assert cli.main(["preview", str(workdir), "--out", str(out), "--motion", str(tmp_path / "none.npz")]) == 2


def test_inference_modules_do_not_import_torch() -> None:
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['torch'] = None; sys.modules['bpy'] = None\n"
        "import ml_backend.personalize.feedforward, ml_backend.track, ml_backend.runtime.nets, ml_backend.cli.track\n"
        "import ml_backend.cli.finetune, ml_backend.cli.demo, ml_backend.cli.bench, ml_backend.cli.preview, ml_backend.bench.engine\n"
        "import ml_backend.texture.persona_texture, ml_backend.texture.photometric, ml_backend.track.response\n"
        "import ml_backend.cli; ml_backend.cli.build_parser()\n"
        "assert 'onnx' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_export_motion_prints_each_csv_warning_once(tmp_path) -> None:
    """In a process of its own, so the log's handler on stderr is the command's, not pytest's."""
    import subprocess
    import sys

    names = ("jawOpen", *(f"Custom{i}" for i in range(30)))
    motion = motion_format.Motion(
        names=names,
        weights=np.zeros((3, len(names))),
        rotation=np.zeros((3, 3)),
        translation=np.zeros((3, 3)),
        sh=np.zeros((3, 27)),
        fps=30.0,
    )
    path = motion_format.save(motion, tmp_path / "m.npz")
    command = [sys.executable, "-m", "ml_backend.cli", "export-motion", "--motion", str(path)]
    result = subprocess.run([*command, "--csv", str(tmp_path / "m.csv")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    printed = result.stdout + result.stderr
    assert printed.count("not ARKit blendshapes") == 1, printed
    assert "Custom29" not in printed and "30 channel(s)" in printed
