"""Every file the engine reads, cut short or with a flipped bit: a one-line error naming it, never a traceback.

Each format is written by the project's own writer, then damaged by :mod:`damage` (every
truncation up to 64 bytes, 40 more spread over the file, a few bit flips); the loader must raise
a :class:`~ml_backend.errors.FacePersonaError` naming the file, or load where the damage can
leave a valid file.  A few damaged files also go through the real CLI verbs.
"""

from __future__ import annotations

import io
import json
import logging
import shutil
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from damage import Damage, check_damaged, problem_with
from test_persona import make_persona
from video_synth import astronaut_rgb, jittered_video

import ml_backend.cli as cli
from ml_backend.errors import FormatError
from ml_backend.formats import livelink, peer_weights
from ml_backend.formats import motion as motion_format
from ml_backend.formats import nets_info as nets
from ml_backend.formats import persona as persona_format
from ml_backend.model.arkit import ARKIT_52
from ml_backend.retarget.presets import Preset, PresetTarget, load_preset, save_preset
from ml_backend.video import analyze, load_analysis
from ml_backend.video.frames import parse_frame_spec
from ml_backend.video.sources import open_source

NO_MODELS = "/nonexistent-facepersona-models"
FRAMES = 6
SELECT = 3
CLI_CUTS = (0, 30, 0.5, -1)
"""Truncations run through the CLI: byte offsets, a fraction of the size, or -1 (the last byte cut)."""


def _report(problems: list[str]) -> None:
    assert not problems, f"{len(problems)} damaged copies misbehaved:\n" + "\n".join(problems[:40])


def _motion(frames: int = FRAMES, names: tuple[str, ...] = ARKIT_52[:5]) -> motion_format.Motion:
    rng = np.random.default_rng(3)
    return motion_format.Motion(
        names=names,
        weights=rng.uniform(0.05, 0.95, (frames, len(names))),
        rotation=rng.uniform(-0.3, 0.3, (frames, 3)),
        translation=rng.uniform(-0.01, 0.01, (frames, 3)),
        sh=rng.uniform(-1, 1, (frames, 27)),
        fps=30.0,
        eye_rotation=rng.uniform(-0.3, 0.3, (frames, 2, 3)),
    )


@pytest.fixture(scope="module")
def analyzed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(video, work folder): the tiny synthetic clip analyzed as tests/test_engine_cli.py does."""
    root = tmp_path_factory.mktemp("damaged")
    video, _ = jittered_video(root / "astro.mp4", FRAMES, seed=1)
    analyze(video, root / "work", select=SELECT)
    return video, root / "work"


# --------------------------------------------------------------------------- engine files


def test_persona(tmp_path: Path) -> None:
    path = persona_format.save(make_persona(vertices=6, size=4, mask_size=2), tmp_path / "p.persona")
    _report(check_damaged(path, lambda: persona_format.load(path)))


def test_motion(tmp_path: Path) -> None:
    path = motion_format.save(_motion(), tmp_path / "take.npz")
    _report(check_damaged(path, lambda: motion_format.load(path)))


def test_peer_weights(tmp_path: Path) -> None:
    weights = np.random.default_rng(0).random((4, 3)).astype(np.float32)
    peer = peer_weights.PeerWeights("unit test", ("jawOpen", "eyeBlinkLeft", "x"), {"clip_a": weights})
    path = peer_weights.save(peer, tmp_path / "peer.npz")
    _report(check_damaged(path, lambda: peer_weights.load(path)))


def _read_take(path: Path) -> tuple[motion_format.Motion, list[str]]:
    warnings: list[str] = []
    return livelink.read_csv(path, warnings_out=warnings), warnings


def test_live_link_csv(tmp_path: Path) -> None:
    path = tmp_path / "take.csv"
    livelink.write_csv(_motion(names=ARKIT_52), path)

    def may_load(damage: Damage, result: tuple[motion_format.Motion, list[str]]) -> bool:
        # A cut at a row's end leaves a shorter valid take; any other cut that loads was inside
        # the last value, which the reader must report.
        _motion_read, warnings = result
        ends_a_row = damage.data.endswith(b"\n")
        return damage.kind == "flip" or ends_a_row or any("no line end" in w for w in warnings)

    _report(check_damaged(path, lambda: _read_take(path), may_load=may_load))


def test_retarget_preset(tmp_path: Path) -> None:
    preset = Preset(
        {"jawOpen": (PresetTarget("Jaw_Open", 1.0),), "eyeBlinkLeft": (PresetTarget("Blink_L", 0.8),)}
    )
    path = save_preset(preset, tmp_path / "rig.json")
    _report(check_damaged(path, lambda: load_preset(path)))


def _models_copy(folder: Path, copied: str) -> Path:
    """The shipped nets folder with links to its ONNX files, except ``copied`` (and the JSON), which are copies."""
    folder.mkdir()
    for file in nets.MODELS_DIR.iterdir():
        if file.suffix == ".onnx" and file.name != copied:
            (folder / file.name).symlink_to(file.resolve())
        else:
            shutil.copyfile(file, folder / file.name)
    return folder


@pytest.mark.skipif(not nets.has_nets(), reason="no exported ModelNet / TrackNet in ml_backend/models")
def test_nets_metadata_and_onnx_files(tmp_path: Path) -> None:
    shipped = json.loads((nets.MODELS_DIR / nets.METADATA_FILE).read_text())
    encoder = shipped["files"][nets.ENCODER_KEY]["file"]
    folder = _models_copy(tmp_path / "models", encoder)
    meta = folder / nets.METADATA_FILE
    problems = check_damaged(meta, lambda: nets.read_info(folder))
    onnx = folder / encoder
    good = onnx.read_bytes()
    for offset in (0, 100, len(good) // 2, len(good) - 1):
        onnx.write_bytes(good[:offset])
        problem = problem_with(
            lambda: nets.read_info(folder), Damage("cut", offset, b""), encoder, lambda *_: False
        )
        problems += [f"{encoder} {problem}"] if problem else []
    onnx.write_bytes(good)
    _report(problems)


def test_training_checkpoint_metadata(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from safetensors.torch import save_file

    from ml_backend.nets.config import CONFIG_VERSION, TrainingConfig
    from ml_backend.train import checkpoint

    state = {"step": 3, "stage": 1, "template_id": "t", "elapsed_s": 1.0, "losses": {}, "param_groups": []}
    metadata = {
        "format": checkpoint.CHECKPOINT_FORMAT,
        "version": str(checkpoint.CHECKPOINT_VERSION),
        "config_version": str(CONFIG_VERSION),
        "config": json.dumps(TrainingConfig().to_dict()),
        "state": json.dumps(state),
    }
    path = tmp_path / "checkpoint.safetensors"
    save_file({"modelnet.w": torch.ones(4, 4)}, str(path), metadata=metadata)
    _report(check_damaged(path, lambda: checkpoint.read_metadata(path)))


def _npy_with_bad_header(value: np.ndarray, position: int, bit: int) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, value)
    data = bytearray(buffer.getvalue())
    data[position] ^= 1 << bit
    return bytes(data)


@pytest.mark.parametrize(
    ("position", "bit"), [(10, 2), (21, 4)], ids=["numpy's header tokenizer", "header syntax"]
)
def test_a_damaged_npy_header_behind_a_good_checksum(tmp_path: Path, position: int, bit: int) -> None:
    good = motion_format.save(_motion(), tmp_path / "good.npz")
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(good) as source, zipfile.ZipFile(bad, "w") as target:
        for name in source.namelist():
            data = source.read(name)
            target.writestr(
                name, _npy_with_bad_header(np.array(1), position, bit) if name == "version.npy" else data
            )
    with pytest.raises(FormatError, match=r"bad\.npz"):
        motion_format.load(bad)


# --------------------------------------------------------------------------- analysis and inputs


def _load_and_use(workdir: Path) -> None:
    """load_analysis and every part of it the verbs read (crops decode and parsing maps draw on access)."""
    analysis = load_analysis(workdir)
    np.asarray(analysis.crops)
    np.asarray(analysis.parsing)
    analysis.fps, analysis.source_size, analysis.mirrored, analysis.selected_positions  # noqa: B018


def test_analysis_files(analyzed: tuple[Path, Path], tmp_path: Path) -> None:
    work = tmp_path / "work"
    shutil.copytree(analyzed[1], work)
    files = sorted(p for p in work.rglob("*") if p.is_file() and not p.name.startswith("."))
    assert any(p.suffix == ".npz" for p in files) and any(p.suffix == ".json" for p in files)
    problems = []
    for file in files:
        problems += check_damaged(file, lambda: _load_and_use(work))
    _report(problems)


def _decode_all(path: Path) -> list[int]:
    return [index for index, _frame in open_source(path).frames(parse_frame_spec("all"))]


def test_video_and_image_inputs(analyzed: tuple[Path, Path], tmp_path: Path) -> None:
    video = tmp_path / "clip.mp4"
    shutil.copyfile(analyzed[0], video)
    image = tmp_path / "face.png"
    cv2.imwrite(str(image), cv2.cvtColor(astronaut_rgb()[::4, ::4], cv2.COLOR_RGB2BGR))
    # A cut video may keep its decodable frames (with a warning): anything but a traceback will do.
    problems = check_damaged(video, lambda: _decode_all(video), may_load=lambda *_: True)
    problems += check_damaged(image, lambda: _decode_all(image), may_load=lambda *_: True)
    _report(problems)


# --------------------------------------------------------------------------- through the CLI


def _cut(path: Path, where: float) -> None:
    data = path.read_bytes()
    offset = int(len(data) * where) if isinstance(where, float) else where % len(data)
    path.write_bytes(data[:offset])


def _one_clean_error(code: int, err: str, name: str) -> None:
    assert code == cli.EXIT_USER_ERROR, err
    assert "Traceback" not in err, err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1 and name in errors[0], err


@pytest.mark.parametrize("where", CLI_CUTS)
@pytest.mark.parametrize("verb", ["track", "personalize", "preview"])
def test_cli_verbs_on_a_cut_analysis(analyzed, tmp_path: Path, capsys, verb: str, where: float) -> None:
    work = tmp_path / "work"
    shutil.copytree(analyzed[1], work)
    (arrays,) = work.rglob("analysis.npz")
    _cut(arrays, where)
    extra = ["--out", str(tmp_path / "preview.mp4")] if verb == "preview" else ["--models", NO_MODELS]
    code = cli.main([verb, str(work), *extra])
    _one_clean_error(code, capsys.readouterr().err, "analysis.npz")


@pytest.mark.parametrize("where", CLI_CUTS)
def test_cli_track_and_export_on_a_cut_persona(analyzed, tmp_path: Path, capsys, where: float) -> None:
    persona = persona_format.save(make_persona(vertices=6, size=4, mask_size=2), tmp_path / "me.persona")
    _cut(persona, where)
    out = tmp_path / "motion.npz"
    code = cli.main(
        ["track", str(analyzed[1]), "--persona", str(persona), "--out", str(out), "--models", NO_MODELS]
    )
    _one_clean_error(code, capsys.readouterr().err, "me.persona")
    assert not out.exists()
    code = cli.main(["export-motion", "--persona", str(persona), "--obj", str(tmp_path / "face.obj")])
    _one_clean_error(code, capsys.readouterr().err, "me.persona")


@pytest.mark.parametrize("where", CLI_CUTS)
def test_cli_export_motion_on_a_cut_motion(tmp_path: Path, capsys, where: float) -> None:
    motion = motion_format.save(_motion(names=ARKIT_52), tmp_path / "take.npz")
    _cut(motion, where)
    csv = tmp_path / "take.csv"
    code = cli.main(["export-motion", "--motion", str(motion), "--csv", str(csv)])
    _one_clean_error(code, capsys.readouterr().err, "take.npz")
    assert not csv.exists()


def test_analyze_analyzes_again_over_a_cut_cache(analyzed, tmp_path: Path, capsys, caplog) -> None:
    video, original = analyzed
    work = tmp_path / "work"
    shutil.copytree(original, work)
    (arrays,) = work.rglob("analysis.npz")
    _cut(arrays, 0.5)
    with caplog.at_level(logging.WARNING):
        code = cli.main(["analyze", str(video), "--out", str(work), "--select", str(SELECT)])
    assert code == 0, capsys.readouterr().err
    assert any("analysis.npz" in record.getMessage() for record in caplog.records)
    assert load_analysis(work).found.all()
