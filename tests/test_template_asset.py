"""The template asset: load() API, validation of corrupt files, masks, albedo, parsing T, landmarks, CLI."""

from __future__ import annotations

import numpy as np
import pytest

from ml_backend.cli import main as cli_main
from ml_backend.errors import FormatError
from ml_backend.model.parsing_regions import region_polygons
from ml_backend.model.regions import Region
from ml_backend.model.uvmap import bilinear_stencil
from ml_backend.template import SKIN, asset_path, load
from ml_backend.template.asset import read_asset

UV_SIZE = 128
NOSE_TIP = 1


@pytest.fixture(scope="module")
def tpl():
    return load()


@pytest.fixture(scope="module")
def raw():
    return read_asset(asset_path())


def test_load_is_cached_and_read_only(tpl):
    assert load() is tpl
    for array in (tpl.neutral, tpl.blendshapes, tpl.masks, tpl.uv, tpl.faces, tpl.albedo, tpl.parsing_uv):
        assert not array.flags.writeable
    with pytest.raises(AttributeError):
        tpl.neutral = None  # type: ignore[misc]
    assert tpl.version == 1 and tpl.template_id
    assert tpl.albedo.shape == (UV_SIZE, UV_SIZE, 3) and tpl.albedo_hires.shape == (512, 512, 3)
    assert tpl.albedo.min() >= 0.0 and tpl.albedo.max() <= 1.0


def _write(tmp_path, arrays, name="bad.npz"):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda a: a.pop("masks"), "masks"),
        (lambda a: a.update(version=np.array(99)), "version"),
        (lambda a: a.update(format=np.array("something.else")), "format"),
        (lambda a: a.update(neutral=a["neutral"][:-1]), "axis 1"),
        (lambda a: a.update(blendshape_offsets=np.full_like(a["blendshape_offsets"], np.nan)), "NaN"),
        (lambda a: a.update(faces=a["faces"] + 10**6), "faces"),
        (lambda a: a.update(masks=a["masks"] * 2 + 0.5), "masks"),
        (lambda a: a.update(parsing_uv=a["parsing_uv"].astype(np.float32)), "parsing_uv"),
    ],
)
def test_validation_rejects_corrupt_assets(tmp_path, raw, mutate, message):
    arrays = dict(raw)
    mutate(arrays)
    with pytest.raises(FormatError, match=message):
        load(_write(tmp_path, arrays))


def test_validation_rejects_unreadable_files(tmp_path):
    with pytest.raises(FormatError, match="missing"):
        load(tmp_path / "absent.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip at all")
    with pytest.raises(FormatError, match="unreadable"):
        load(garbage)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(asset_path().read_bytes()[:5000])
    with pytest.raises(FormatError):
        load(truncated)


def test_masks_are_normalized_and_zero_far_from_their_region(tpl):
    assert tpl.masks.min() >= 0.0 and tpl.masks.max() <= 1.0
    assert np.allclose(tpl.masks.max(axis=(1, 2)), 1.0, atol=0.25), "each mask peaks near 1 after the blur"
    index, _ = bilinear_stencil(tpl.uv[[159, 152, 386, 10]], UV_SIZE, UV_SIZE)
    right_eye, chin, left_eye, forehead = (
        tpl.masks.reshape(len(tpl.names), -1)[:, i].max(axis=1) for i in index
    )
    blink_left = tpl.index("eyeBlinkLeft")
    assert tpl.masks[blink_left].reshape(-1)[index[2]].max() > 0.3
    assert right_eye[blink_left] == 0.0 and chin[blink_left] == 0.0
    jaw_open = tpl.index("jawOpen")
    assert chin[jaw_open] > 0.5 and forehead[jaw_open] == 0.0 and left_eye[jaw_open] == 0.0


def test_parsing_map_uses_the_shared_polygons(tpl):
    labels = set(np.unique(tpl.parsing_uv).tolist())
    assert labels == {r.value for r in Region}
    index, weight = bilinear_stencil(tpl.uv[:468], UV_SIZE, UV_SIZE)
    nearest = index[np.arange(468), weight.argmax(axis=1)]
    flat = tpl.parsing_uv.ravel()
    assert flat[nearest[NOSE_TIP]] == Region.NOSE
    assert flat[nearest[0]] in (Region.UPPER_LIP, Region.SKIN)
    # Midway between a brow's lower and upper edge is BROWS (both brows are polygons there).
    assert len(region_polygons()[Region.BROWS]) == 2
    for lower_edge, upper_edge in ((282, 334), (52, 105)):
        centre = 0.5 * (tpl.uv[lower_edge] + tpl.uv[upper_edge])
        c, r = int(centre[0] * UV_SIZE), int((1 - centre[1]) * UV_SIZE)
        assert tpl.parsing_uv[r, c] == Region.BROWS


def test_landmarks68_are_skin_vertices_and_mirror_symmetric(tpl):
    lm = tpl.landmarks68
    assert lm.shape == (68,) and (tpl.vertex_part[lm] == SKIN).all()
    np.testing.assert_array_equal(tpl.landmarks468, np.arange(468))
    ibug_mirror = np.r_[16:-1:-1, 26:16:-1, 27:31, 35:30:-1, 45:41:-1, 47, 46, 39:35:-1, 41, 40,
                        54:47:-1, 59:54:-1, 64:59:-1, 67:64:-1]  # fmt: skip
    np.testing.assert_array_equal(tpl.mirror[lm], lm[ibug_mirror])
    p = tpl.neutral[lm]
    assert p[8, 2] == p[:, 2].min(), "iBUG 8 is the chin"
    assert p[36, 0] < 0 < p[45, 0], "iBUG 36 is the subject's right eye corner"


def test_cli_info_and_export(tmp_path, capsys, tpl):
    assert cli_main(["template", "info"]) == 0
    out = capsys.readouterr().out
    assert "blendshapes 56" in out and "tongueOut" in out
    target = tmp_path / "jaw.obj"
    assert cli_main(["template", "export-obj", str(target), "--shape", "jawOpen"]) == 0
    lines = target.read_text().splitlines()
    assert sum(line.startswith("v ") for line in lines) == tpl.num_vertices
    assert sum(line.startswith("vt ") for line in lines) == tpl.num_vertices
    assert sum(line.startswith("f ") for line in lines) == len(tpl.faces)
    assert cli_main(["template", "export-obj", str(target), "--shape", "nope"]) == 2
