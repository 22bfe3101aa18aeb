"""train-personalization: exact ONNX -> torch loading, bounded fine-tuning, JSON progress, cancel."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
from test_personalize import export_nets
from video_synth import jittered_video

import ml_backend.cli as cli
from ml_backend.errors import CancelledError
from ml_backend.runtime.nets import FaceNets


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ml_backend.video import analyze

    root = tmp_path_factory.mktemp("ft")
    video, _ = jittered_video(root / "astro.mp4", 12, seed=4)
    analyze(video, root / "work", select=6)
    return root / "work"


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_nets(tmp_path_factory.mktemp("models"))


def test_onnx_weights_load_exactly(tmp_path: Path) -> None:
    import torch

    from ml_backend.nets.config import TrainingConfig
    from ml_backend.nets.export import export_models
    from ml_backend.personalize.finetune_weights import load_onnx_weights
    from ml_backend.template import load
    from ml_backend.train.loop import build_nets

    template = load()
    config = TrainingConfig()
    modelnet, tracknet = build_nets(config, template)
    generator = torch.Generator().manual_seed(3)
    with torch.no_grad():  # make every layer (and BatchNorm statistics) non-trivial
        for p in [*modelnet.parameters(), *tracknet.parameters()]:
            p.add_(0.02 * torch.randn(p.shape, generator=generator))
        for m in tracknet.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1, generator=generator)
                m.running_var.uniform_(0.5, 1.5, generator=generator)
    export_models(
        modelnet,
        tracknet,
        template.masks,
        config,
        tmp_path,
        template_id=template.template_id,
        blendshape_names=template.names,
        record={},
    )
    fresh_m, fresh_t = build_nets(TrainingConfig(seed=11), template)
    diffs = load_onnx_weights(fresh_m, fresh_t, FaceNets(tmp_path))
    assert max(diffs.values()) < 1e-5, diffs


@pytest.mark.slow
def test_train_personalization_cli_json_progress(
    workdir: Path, models: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ft"
    code = cli.main(
        [
            "train-personalization",
            str(workdir),
            "--out",
            str(out),
            "--models",
            str(models),
            "--max-steps",
            "2",
            "--progress-json",
        ]
    )
    assert code == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert all("progress" in line and "message" in line for line in lines)
    assert [line["progress"] for line in lines] == sorted(line["progress"] for line in lines)
    final = lines[-1]
    assert Path(final["persona_path"]).is_file() and Path(final["report_path"]).is_file()
    assert final["steps"] == 2 and set(final["before"]) == {"landmark_nme", "photometric_l21"}
    nets = FaceNets(final["models_dir"])
    assert nets.info.trained  # the fine-tuned export records its steps
    loss = {
        where: json.loads((Path(folder) / "facepersona_nets.json").read_text())["config"]["loss"]
        for where, folder in (("start", models), ("fine-tuned", final["models_dir"]))
    }
    assert loss["start"]["parsing_at_refit_pose"]  # trained with eq. 5 at the refitted pose,
    assert not loss["fine-tuned"]["parsing_at_refit_pose"]  # fine-tuned at TrackNet's (FaceMesh targets)
    from ml_backend.formats.persona import load as load_persona

    persona = load_persona(final["persona_path"])
    assert persona.metadata["finetuned"]["finetuned_steps"] == 2
    assert sorted(persona.metadata["frames_used"]) == final["train_frames"]
    assert not set(final["train_frames"]) & set(final["holdout_frames"])


def test_cancel_keeps_the_previous_result(workdir: Path, models: Path, tmp_path: Path) -> None:
    from ml_backend.personalize.finetune import FinetuneOptions, finetune

    out = tmp_path / "ft"
    out.mkdir()
    previous = out / "persona.persona"
    previous.write_bytes(b"the last good result")
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(CancelledError):
        finetune(workdir, out, options=FinetuneOptions(models_dir=models), cancel=cancel)
    assert previous.read_bytes() == b"the last good result"
    assert sorted(p.name for p in out.iterdir()) == ["persona.persona"]


@pytest.mark.slow
def test_finetuning_helps_on_held_out_frames(workdir: Path, models: Path, tmp_path: Path) -> None:
    from ml_backend.personalize.finetune import FinetuneOptions, finetune

    result = finetune(workdir, tmp_path / "ft", options=FinetuneOptions(models_dir=models, max_seconds=180))
    assert result.steps >= 5
    assert result.after["landmark_nme"] < result.before["landmark_nme"]
    assert result.after["photometric_l21"] < result.before["photometric_l21"]
    assert np.isfinite(result.seconds) and result.seconds < 200


def test_a_version2_models_folder_still_fine_tunes(models: Path, tmp_path: Path) -> None:
    """Nets exported before config version 3 read with the landmark refit off (as they trained)."""
    import shutil

    from ml_backend.personalize.finetune import FinetuneOptions, _build
    from ml_backend.template import load

    old = tmp_path / "v2"
    shutil.copytree(models, old)
    meta_path = old / "facepersona_nets.json"
    meta = json.loads(meta_path.read_text())
    meta["config_version"] = 2
    for key in ("landmark_refit", "pose_refit"):
        meta["config"]["loss"].pop(key)
    meta_path.write_text(json.dumps(meta))
    config, _, _, _ = _build(FinetuneOptions(models_dir=old), load())
    assert config.loss.landmark_refit == 0.0 and config.loss.pose_refit == 0.0
    meta["config_version"] = 1
    meta_path.write_text(json.dumps(meta))
    from ml_backend.errors import FormatError

    with pytest.raises(FormatError, match="retrain"):
        _build(FinetuneOptions(models_dir=old), load())
