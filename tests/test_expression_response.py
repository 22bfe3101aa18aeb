"""The detector's expression response (ml_backend.track.response): fit, file, and use in track."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ml_backend.errors import FormatError, InputError
from ml_backend.track import response

NAMES = ("jawOpen", "eyeBlinkLeft", "mouthFunnel", "mouthPucker")


def test_the_fit_undoes_a_known_response() -> None:
    """Solved weights that under-read blinks and read a funnel as a pucker: the fitted map gives the
    true weights back on new frames."""
    rng = np.random.default_rng(0)
    true = rng.uniform(0, 1, (400, 4)) * (rng.uniform(size=(400, 4)) < 0.4)
    solved = true.copy()
    solved[:, 1] = 0.6 * true[:, 1]
    solved[:, 3] = true[:, 3] + 0.5 * true[:, 2]
    solved[:, 2] = 0.4 * true[:, 2]
    fitted = response.fit_response(
        solved, true, NAMES, ("eyeBlinkLeft", "mouthFunnel", "mouthPucker"), ridge=1e-3
    )
    fresh = rng.uniform(0, 1, (50, 4))
    seen = fresh.copy()
    seen[:, 1], seen[:, 3], seen[:, 2] = 0.6 * fresh[:, 1], fresh[:, 3] + 0.5 * fresh[:, 2], 0.4 * fresh[:, 2]
    np.testing.assert_allclose(fitted.apply(seen, NAMES), np.clip(fresh, 0, 1), atol=1e-3)


def test_a_strong_ridge_reads_the_channels_as_solved() -> None:
    rng = np.random.default_rng(1)
    solved = rng.uniform(0, 1, (100, 4))
    fitted = response.fit_response(solved, np.zeros_like(solved), NAMES, ("jawOpen",), ridge=1e9)
    np.testing.assert_allclose(fitted.apply(solved, NAMES), solved, atol=1e-5)


def test_the_file_round_trips_and_is_validated(tmp_path) -> None:
    fitted = response.fit_response(np.eye(4), np.eye(4), NAMES, ("jawOpen",))
    path = response.save(fitted, tmp_path / "r.npz")
    loaded = response.load(path)
    assert loaded.names == NAMES and loaded.targets == ("jawOpen",)
    np.testing.assert_array_equal(loaded.matrix, fitted.matrix)
    with pytest.raises(InputError, match="other channels"):
        loaded.apply(np.zeros((1, 4)), ("a", "b", "c", "d"))
    np.savez(
        tmp_path / "bad.npz",
        names=np.asarray(NAMES),
        targets=np.asarray(["jawOpen"]),
        matrix=fitted.matrix,
        meta=np.asarray(json.dumps({"format": "x", "version": 1})),
    )
    with pytest.raises(FormatError, match="expected"):
        response.load(tmp_path / "bad.npz")
    with pytest.raises(FormatError, match="not an expression response"):
        response.load(tmp_path / "missing.npz")


def test_the_shipped_response_fits_the_template_channels() -> None:
    from ml_backend.template import load as load_template

    shipped = response.load()
    assert shipped.names == load_template().names
    assert {"jawOpen", "eyeBlinkLeft", "eyeBlinkRight", "mouthFunnel", "mouthPucker"} <= set(shipped.targets)
    assert shipped.meta["frames"] >= 400
