"""The FaceMesh calibration of the landmark lift: versioned file, validation, application."""

from __future__ import annotations

import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ml_backend.errors import FormatError
from ml_backend.geometry.lift_calibration import DEFAULT_PATH, LiftCalibration, load, save
from ml_backend.template import load as load_template


def test_round_trip_and_application(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    bias = rng.normal(0, 1e-3, (3, 468, 3))
    calibration = LiftCalibration(
        np.array([2, 4, 16]), bias, np.array([0.2, 0.4, 0.8]), "template-x", "a note"
    )
    back = load(save(calibration, tmp_path / "cal.npz"))
    np.testing.assert_allclose(back.bias_m, bias, atol=1e-9)
    np.testing.assert_array_equal(back.frames, [2, 4, 16])
    assert (back.template_id, back.note) == ("template-x", "a note")
    lift = np.full((468, 3), 2e-3)
    # At a measured count: that row; between counts: linear in 1 / frames; outside: held.
    np.testing.assert_allclose(back.apply(lift, 4), 0.4 * (lift - back.bias_m[1]))
    at8_bias, at8_gain = back.at(8)  # 1/8 is 2/3 of the way from 1/4 to 1/16
    assert at8_gain == pytest.approx(0.4 + 2.0 / 3.0 * 0.4)
    np.testing.assert_allclose(
        at8_bias, back.bias_m[1] + 2.0 / 3.0 * (back.bias_m[2] - back.bias_m[1]), atol=1e-12
    )
    assert back.at(1)[1] == pytest.approx(0.2) and back.at(100)[1] == pytest.approx(0.8)
    assert back.describe(16) == "FaceMesh calibration gain 0.80 at 16 frames"
    constant = LiftCalibration.constant(bias[0], 0.5, "t")
    np.testing.assert_allclose(constant.apply(lift, 3), 0.5 * (lift - bias[0]))
    # ModelNet's identity-independent Delta_0^S is taken out of the calibrated offset.
    mean = rng.normal(0, 1e-3, (468, 3))
    with_mean = load(save(replace(calibration, modelnet_mean_m=mean), tmp_path / "mean.npz"))
    np.testing.assert_allclose(with_mean.modelnet_mean_m, mean, atol=1e-9)
    np.testing.assert_allclose(
        with_mean.apply(lift, 4), 0.4 * (lift - with_mean.bias_m[1]) - with_mean.modelnet_mean_m
    )


def test_version1_files_read_as_one_row(tmp_path: Path) -> None:
    from ml_backend.formats.npzio import write_npy_member

    bias = np.full((468, 3), 1e-3, np.float32)
    path = tmp_path / "v1.npz"
    with zipfile.ZipFile(path, "w") as archive:
        for name, value in {
            "format": np.array("facepersona.facemesh_lift"),
            "version": np.array(1),
            "template_id": np.array("t"),
            "note": np.array("old"),
            "bias_m": bias,
            "gain": np.array(0.7),
        }.items():
            write_npy_member(archive, f"{name}.npy", value)
    old = load(path)
    assert old.modelnet_mean_m is None
    assert old.at(3)[1] == pytest.approx(0.7) and old.at(40)[1] == pytest.approx(0.7)
    np.testing.assert_allclose(old.at(5)[0], bias, atol=1e-9)


def test_the_shipped_calibration_is_valid_and_for_this_template() -> None:
    shipped = load(DEFAULT_PATH)
    assert shipped.template_id == load_template().template_id
    assert ((shipped.gains >= 0.0) & (shipped.gains <= 1.0)).all() and "identities" in shipped.note


def test_bad_files_name_the_fix(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="not calibrated"):
        load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(FormatError, match="calibrate_facemesh_lift"):
        load(tmp_path / "junk.npz")
    good = save(LiftCalibration.constant(np.zeros((468, 3)), 1.5, "t"), tmp_path / "gain.npz")
    with pytest.raises(FormatError, match="gain in"):
        load(good)
    unordered = LiftCalibration(np.array([8, 4]), np.zeros((2, 468, 3)), np.array([0.5, 0.5]), "t")
    with pytest.raises(FormatError, match="increasing"):
        load(save(unordered, tmp_path / "unordered.npz"))
    pickled = tmp_path / "pickled.npz"
    with zipfile.ZipFile(pickled, "w") as archive, archive.open("format.npy", "w") as member:
        np.lib.format.write_array(member, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FormatError, match="never loaded"):
        load(pickled)
