"""The training loop: two stages, exact resume, CSV / PNG / record, configuration checks."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from test_train import tiny_config

from ml_backend.errors import FormatError, InputError
from ml_backend.nets.config import ABLATION_ROWS
from ml_backend.template import load
from ml_backend.train import loop, losses
from ml_backend.train.checkpoint import read_metadata
from ml_backend.train.logs import read_log


@pytest.fixture(scope="module")
def template():
    return load()


def _params(out: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return {k: v for k, v in load_file(str(out / loop.CHECKPOINT_NAME)).items() if not k.startswith("optim.")}


def test_training_runs_resumes_exactly_and_logs(template, tmp_path: Path) -> None:
    config = tiny_config(stage1=2, stage2=1)
    device = torch.device("cpu")
    straight = tmp_path / "straight"
    seen: list[tuple[float, str]] = []
    state = loop.train(config, template, straight, device=device, progress=lambda f, m: seen.append((f, m)))
    assert state.step == 3 and state.stage == 2 and seen[-1][0] == 1.0
    assert "stage 2 step 3/3" in seen[-1][1] and "ETA 0m00s" in seen[-1][1]
    assert loop.format_eta(3725) == "1h02m" and loop.format_eta(187) == "3m07s"
    rows = read_log(straight / loop.CSV_NAME)
    assert [int(r["step"]) for r in rows] == [1, 2, 3] and rows[-1]["stage"] == "2"
    weights = config.loss
    for row in rows:  # the logged total is eq. 3, without L_reg in stage 2
        reg = {"weights_l1", "lighting"} if row["stage"] == "2" else set()
        terms = [n for n in losses.LOSS_TERMS if row[n] and n not in reg]
        expected = sum(getattr(weights, n) * float(row[n]) for n in terms)
        assert float(row["total"]) == pytest.approx(expected, rel=1e-4)
    assert (straight / loop.PNG_NAME).stat().st_size > 1000
    record = json.loads((straight / loop.RECORD_NAME).read_text())
    assert record["finished"] and record["seed"] == 5 and "photometric" in record["final_losses"]
    assert record["bf16_autocast"] is False  # tiny_config asks for float32

    interrupted = tmp_path / "interrupted"
    first = loop.train(config, template, interrupted, device=device, time_budget_s=0.0)
    assert first.step == 1
    resumed = loop.train(config, template, interrupted, device=device)
    assert resumed.step == 3
    a, b = _params(straight), _params(interrupted)
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], msg=key)
    assert len(read_log(interrupted / loop.CSV_NAME)) == 3
    stored, state_json = read_metadata(interrupted / loop.CHECKPOINT_NAME)
    assert stored == config and state_json["stage"] == 2

    with pytest.raises(FormatError):  # another configuration must not resume this run
        loop.train(dataclasses.replace(config, seed=6), template, interrupted, device=device)
    broken = tmp_path / "broken" / loop.CHECKPOINT_NAME
    broken.parent.mkdir()
    broken.write_bytes(b"not a checkpoint")
    with pytest.raises(FormatError):
        read_metadata(broken)


def test_warm_start_continues_another_rows_steps(template, tmp_path: Path) -> None:
    """Table 1 rows start from one shared TrackNet warm-up: nets copied, step count continued."""
    device = torch.device("cpu")
    prior = dataclasses.replace(tiny_config(stage1=2, stage2=0), ablation=ABLATION_ROWS["A_prior"])
    warm = tmp_path / "warm"
    loop.train(prior, template, warm, device=device)
    warm_track = {k: v for k, v in _params(warm).items() if k.startswith("tracknet.")}
    final = tiny_config(stage1=3, stage2=1)
    row = tmp_path / "final"
    state = loop.train(final, template, row, device=device, init_from=warm / loop.CHECKPOINT_NAME)
    assert state.step == 4 and state.stage == 2
    assert [int(r["step"]) for r in read_log(row / loop.CSV_NAME)] == [3, 4]  # steps 1-2 were the warm-up
    record = json.loads((row / loop.RECORD_NAME).read_text())
    assert record["warm_start"]["step"] == 2 and not record["warm_start"]["ablation"]["shape_corrections"]
    trained = _params(row)
    assert any(not torch.equal(trained[k], v) for k, v in warm_track.items())  # it went on training
    late = tiny_config(stage1=2, stage2=1)  # a warm-up that used up this run's stage 1 is refused
    with pytest.raises(InputError, match="past this run's stage 1"):
        loop.train(late, template, tmp_path / "late", device=device, init_from=warm / loop.CHECKPOINT_NAME)
    # Nets trained without the landmark lift warm-start a run with it (it adds no weights).
    lifted = dataclasses.replace(
        final, dims=dataclasses.replace(final.dims, landmark_lift=not prior.dims.landmark_lift)
    )
    loop.train(lifted, template, tmp_path / "lifted", device=device, init_from=warm / loop.CHECKPOINT_NAME)
    # So do runs drawing eq. 5's targets another way (the sample stream is the same) ...
    drawn = dataclasses.replace(final, corpus=dataclasses.replace(final.corpus, parsing_target="crop_render"))
    loop.train(drawn, template, tmp_path / "drawn", device=device, init_from=warm / loop.CHECKPOINT_NAME)
    # ... but not another seed or another corpus.
    for other in (
        dataclasses.replace(final, seed=6),
        dataclasses.replace(final, corpus=dataclasses.replace(final.corpus, yaw_max_deg=30.0)),
    ):
        with pytest.raises(FormatError, match="same network dimensions, corpus settings and seed"):
            loop.train(
                other, template, tmp_path / "other", device=device, init_from=warm / loop.CHECKPOINT_NAME
            )


def test_training_device_names_the_problem() -> None:
    from ml_backend.cli.train import training_device

    assert training_device("cpu") == torch.device("cpu")
    with pytest.raises(InputError, match="not a device name"):
        training_device("gpu-please")
    if torch.cuda.is_available():
        assert training_device("cuda").type == "cuda"
    else:
        with pytest.raises(InputError, match="no CUDA device"):
            training_device("cuda")


def test_bf16_autocast_is_used_only_where_it_is_native(monkeypatch, caplog) -> None:
    """A bf16 request is honoured on hardware that computes bf16 natively and refused, with a
    warning that says why, where it would be emulated (5x slower on an AVX2 CPU)."""
    from ml_backend.train import precision

    cpu = torch.device("cpu")
    assert precision.training_autocast(False, cpu) is False
    monkeypatch.setattr(precision, "native_bf16", lambda device: True)
    assert precision.training_autocast(True, cpu) is True
    monkeypatch.setattr(precision, "native_bf16", lambda device: False)
    with caplog.at_level("WARNING", logger=precision.__name__):
        assert precision.training_autocast(True, cpu) is False
    assert "no native bf16" in caplog.text and "--no-bf16" in caplog.text
    monkeypatch.undo()
    assert (
        isinstance(precision.native_bf16(cpu), bool) and precision.native_bf16(torch.device("meta")) is False
    )
