"""The FaceMesh calibration of the landmark lift: versioned file, validation, application."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from ml_backend.errors import FormatError
from ml_backend.lift_calibration import DEFAULT_PATH, LiftCalibration, load, save
from ml_backend.template import load as load_template


def test_round_trip_and_application(tmp_path: Path) -> None:
    bias = np.random.default_rng(0).normal(0, 1e-3, (468, 3))
    calibration = LiftCalibration(bias, 0.5, "template-x", "a note")
    path = save(calibration, tmp_path / "cal.npz")
    back = load(path)
    np.testing.assert_allclose(back.bias_m, bias, atol=1e-9)
    assert (back.gain, back.template_id, back.note) == (0.5, "template-x", "a note")
    lift = np.full((468, 3), 2e-3)
    np.testing.assert_allclose(back.apply(lift), 0.5 * (lift - back.bias_m))


def test_the_shipped_calibration_is_valid_and_for_this_template() -> None:
    shipped = load(DEFAULT_PATH)
    assert shipped.template_id == load_template().template_id
    assert 0.0 <= shipped.gain <= 1.0 and "identities" in shipped.note


def test_bad_files_name_the_fix(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="not calibrated"):
        load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(FormatError, match="calibrate_facemesh_lift"):
        load(tmp_path / "junk.npz")
    good = save(LiftCalibration(np.zeros((468, 3)), 1.5, "t"), tmp_path / "gain.npz")
    with pytest.raises(FormatError, match="gain in"):
        load(good)
    pickled = tmp_path / "pickled.npz"
    with zipfile.ZipFile(pickled, "w") as archive, archive.open("format.npy", "w") as member:
        np.lib.format.write_array(member, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FormatError, match="never loaded"):
        load(pickled)
