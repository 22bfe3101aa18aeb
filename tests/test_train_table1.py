"""Table 1 bench: metric definitions, the acceptance checks, and one real row end to end."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from test_train import tiny_config

from ml_backend.bench import table1
from ml_backend.errors import InputError
from ml_backend.geometry import alignment
from ml_backend.template import load
from ml_backend.train import loop


def test_rigid_alignment_and_errors() -> None:
    rng = np.random.default_rng(0)
    points = rng.random((50, 3)) * 0.1
    angle = 0.7
    rotation = np.array(
        [[math.cos(angle), 0, math.sin(angle)], [0, 1, 0], [-math.sin(angle), 0, math.cos(angle)]]
    )
    moved = points @ rotation.T + np.array([0.01, -0.02, 0.5])
    r, _ = alignment.rigid_align(points, moved)
    np.testing.assert_allclose(r, rotation, atol=1e-9)
    skin = np.ones(50, bool)
    assert alignment.aligned_error_mm(points, moved, skin) < 1e-6
    bumped = moved.copy()
    bumped[:, 2] += 0.001 * (np.arange(50) % 2 * 2 - 1)  # +-1 mm, not removable rigidly
    assert 0.5 < alignment.aligned_error_mm(points, bumped, skin) < 1.01
    truth = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 40.0], [0.0, 40.0]])  # bbox sqrt(10 * 40) = 20
    assert table1.landmark_nme(truth + np.array([2.0, 0.0]), truth) == pytest.approx(10.0)


def _row(mm: float) -> table1.RowResult:
    return table1.RowResult(mm, 0.1, mm, 0.1, 3.0, 20.0, 0.2)


def test_checks() -> None:
    good = {"A_prior": _row(2.0), "B_blendshapes": _row(1.9), "final": _row(1.5)}
    text = table1.format_table(good)
    assert "+25.0% better" in text and "PASS" in text and "FAIL" not in text
    assert "no checkpoint" in text  # rows C and D are missing and say so
    bad = {"A_prior": _row(2.0), "B_blendshapes": _row(2.1), "final": _row(1.9)}
    lines = table1.check_lines(bad)
    assert any("FAIL" in line and "20%" in line for line in lines)
    assert any("monotone rows: FAIL" in line and "B_blendshapes" in line for line in lines)
    worse = table1.check_lines({"A_prior": _row(2.0), "final": _row(2.1)})
    assert any("5.0% worse" in line and "FAIL" in line for line in worse)
    upper = table1.RowResult(2.0, 0.1, 2.0, 0.1, 3.0, 20.0, 0.2, (2.0, 2.2, 1.8))
    lower = table1.RowResult(1.9, 0.1, 1.9, 0.1, 3.0, 20.0, 0.2, (1.9, 2.0, 1.8))
    mean, se = table1.paired_change(upper, lower)
    assert mean == pytest.approx(-0.1) and se == pytest.approx(
        np.std([-0.1, -0.2, 0.0], ddof=1) / math.sqrt(3)
    )
    assert "final vs A_prior: -0.100 +- 0.058 mm" in table1.format_table({"A_prior": upper, "final": lower})


def test_calibration_option_is_checked(tmp_path: Path) -> None:
    from ml_backend.cli import build_parser

    parser = build_parser()

    def run(*options: str) -> int:
        args = parser.parse_args(["bench", "table1", "--root", str(tmp_path), *options])
        return args.func(args)

    with pytest.raises(InputError, match="FaceMesh landmarks"):  # the synthetic set has exact landmarks
        run("--calibration", "final=lift.npz")
    with pytest.raises(InputError, match=r"ROW=CALIBRATION\.npz"):
        run("--calibration", "last=lift.npz")


@pytest.mark.slow
def test_one_row_end_to_end(tmp_path: Path) -> None:
    config = tiny_config(stage1=1, stage2=0)
    loop.train(config, load(), tmp_path, device=torch.device("cpu"))
    checkpoint = tmp_path / loop.CHECKPOINT_NAME
    result = table1.evaluate_checkpoint(checkpoint, identities=1, frames=2, seed=table1.HELDOUT_SEED)
    assert 0.0 < result.frame_mm < 50.0 and 0.0 < result.model_mm < 50.0
    assert 0.0 < result.nme < 100.0 and 0.0 < result.photo < 255.0 and 0.0 <= result.expression <= 1.0
    with pytest.raises(InputError):  # the training seed is not a held-out set
        table1.evaluate_checkpoint(checkpoint, identities=1, frames=2, seed=config.seed)
