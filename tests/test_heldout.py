"""Held-out set files (ml_backend.train.heldout): round trip, validation, and Table 1 through them."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from test_train import tiny_config

from ml_backend.bench import table1
from ml_backend.errors import FormatError, InputError
from ml_backend.template import load
from ml_backend.train import heldout, loop
from ml_backend.train.corpus import SyntheticCorpus


@pytest.fixture(scope="module")
def template():
    return load()


def set_from_corpus(template, identities: int = 2, frames: int = 2) -> heldout.HeldoutSet:
    """The synthetic held-out identities written as a held-out set (exact landmarks)."""
    config = tiny_config()
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=table1.HELDOUT_SEED, frames=frames)
    samples = [corpus[i] for i in range(identities)]
    return heldout.HeldoutSet(
        crops=np.stack([np.round(s.images * 255.0).astype(np.uint8) for s in samples]),
        landmarks468=np.stack([s.landmarks468 for s in samples]).astype(np.float32),
        landmarks68=np.stack([s.landmarks68 for s in samples]).astype(np.float32),
        weights=np.stack([s.weights for s in samples]).astype(np.float32),
        vertices=np.stack([s.vertices for s in samples]).astype(np.float32),
        neutral=np.stack([s.identity.neutral for s in samples]).astype(np.float32),
        blendshapes=np.stack([s.identity.blendshapes for s in samples]).astype(np.float32),
        template_id=template.template_id,
        renderer="ours (test)",
        landmark_source="truth",
    )


def test_round_trip_and_validation(template, tmp_path: Path) -> None:
    original = set_from_corpus(template, identities=1)
    path = heldout.save(original, tmp_path / "set.npz")
    back = heldout.load(path)
    assert (
        back.describe()
        == original.describe()
        == "1 identities x 2 frames rendered by ours (test), truth landmarks"
    )
    np.testing.assert_array_equal(back.crops, original.crops)
    np.testing.assert_allclose(back.blendshapes, original.blendshapes)
    with pytest.raises(FormatError, match="landmarks68 must be"):
        replace(original, landmarks68=original.landmarks68[:, :1]).validate()
    with pytest.raises(FormatError, match="NaN"):
        bad = original.vertices.copy()
        bad[0, 0, 0] = np.nan
        replace(original, vertices=bad).validate()
    with pytest.raises(FormatError, match="landmark_source"):
        replace(original, landmark_source="guess").validate()
    with pytest.raises(FormatError, match="does not exist"):
        heldout.load(tmp_path / "missing.npz")
    data = dict(np.load(path, allow_pickle=False))
    meta = json.loads(str(data["meta"]))
    data["meta"] = np.array(json.dumps({**meta, "version": 99}))
    np.savez(tmp_path / "future.npz", **data)
    with pytest.raises(FormatError, match="version 99"):
        heldout.load(tmp_path / "future.npz")


@pytest.mark.slow
def test_table1_reads_a_set_like_the_synthetic_one(template, tmp_path: Path) -> None:
    """The synthetic held-out set through a set file gives the synthetic path's metrics."""
    config = tiny_config(stage1=1, stage2=0)
    loop.train(config, template, tmp_path, device=torch.device("cpu"))
    checkpoint = tmp_path / loop.CHECKPOINT_NAME
    direct = table1.evaluate_checkpoint(checkpoint, identities=2, frames=2, seed=table1.HELDOUT_SEED)
    via_set = table1.evaluate_checkpoint(
        checkpoint, 0, 0, 0, heldout.load(heldout.save(set_from_corpus(template), tmp_path / "s.npz"))
    )
    assert via_set.frame_mm == pytest.approx(direct.frame_mm, rel=0.02)
    assert via_set.model_mm == pytest.approx(direct.model_mm, rel=0.02)
    assert via_set.nme == pytest.approx(direct.nme, rel=0.02)
    assert via_set.photo == pytest.approx(direct.photo, rel=0.05)
    with pytest.raises(InputError, match="template"):
        table1.evaluate_checkpoint(
            checkpoint, 0, 0, 0, replace(set_from_corpus(template, 1), template_id="other")
        )


@pytest.mark.slow
def test_table1_reads_a_rows_own_calibration(
    template, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A FaceMesh set's lift goes through the calibration given for the row: gain 0 switches the
    lift off, gain 1 with no bias keeps it, and the personalized model differs between them."""
    from ml_backend.geometry.lift_calibration import LiftCalibration, save

    config = tiny_config(stage1=1, stage2=0)
    loop.train(config, template, tmp_path, device=torch.device("cpu"))
    checkpoint = tmp_path / loop.CHECKPOINT_NAME
    facemesh = replace(set_from_corpus(template, 1), landmark_source="facemesh")
    zero = np.zeros((468, 3))
    off, on = (
        save(LiftCalibration.constant(zero, gain, template.template_id), tmp_path / f"gain{gain}.npz")
        for gain in (0.0, 1.0)
    )
    lift_off = table1.evaluate_checkpoint(checkpoint, 0, 0, 0, facemesh, calibration=off)
    lift_on = table1.evaluate_checkpoint(checkpoint, 0, 0, 0, facemesh, calibration=on)
    assert lift_off.model_mm != pytest.approx(lift_on.model_mm, rel=1e-4)
    # bench table1 reads the calibration beside a row's checkpoint; --calibration overrides it
    import shutil

    from ml_backend import cli

    shutil.copy(off, tmp_path / table1.ROW_CALIBRATION_NAME)
    set_file = heldout.save(facemesh, tmp_path / "facemesh_set.npz")
    base = ["bench", "table1", "--root", str(tmp_path / "none"), "--row", f"final={checkpoint}"]
    assert cli.main([*base, "--set", str(set_file)]) == 0
    assert f"per row: final {tmp_path / table1.ROW_CALIBRATION_NAME}" in capsys.readouterr().out
    assert cli.main([*base, "--set", str(set_file), "--calibration", f"final={on}"]) == 0
    assert f"per row: final {on}" in capsys.readouterr().out
