"""Persona format: validation, blending (eqs. 1, 2), round trips and load errors."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ml_backend.errors import FormatError, InputError
from ml_backend.formats import persona as P
from ml_backend.formats import persona_file
from ml_backend.formats.dynamic_albedo import DynamicAlbedo

NAMES = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "browInnerUp")


def make_persona(
    seed: int = 0, vertices: int = 12, size: int = 8, mask_size: int = 4, **overrides
) -> P.Persona:
    """A small random but valid persona (K=4)."""
    rng = np.random.default_rng(seed)
    count = len(NAMES)
    neutral = rng.normal(0.0, 0.05, (vertices, 3)).astype(np.float32)
    dynamic = np.zeros((count, size, size, 3), np.float32)
    dynamic[0] = rng.normal(0.0, 0.1, (size, size, 3))
    dynamic[2] = rng.normal(0.0, 0.05, (size, size, 3))
    dynamic[3] = 1e-7  # near zero: pruned on save
    fields = {
        "template_id": "test-template-v1",
        "blendshape_names": NAMES,
        "neutral": neutral,
        "blendshapes": neutral[None] + rng.normal(0.0, 0.01, (count, vertices, 3)).astype(np.float32),
        "faces": rng.integers(0, vertices, (2 * vertices, 3)).astype(np.int32),
        "uv": rng.random((vertices, 2)).astype(np.float32),
        "albedo": rng.uniform(0.2, 0.8, (size, size, 3)).astype(np.float32),
        "albedo_dynamic": dynamic,
        "masks": rng.random((count, mask_size, mask_size)).astype(np.float32),
        "vertex_part": rng.integers(0, 8, vertices).astype(np.uint8),
        "face_part": rng.integers(0, 8, 2 * vertices).astype(np.uint8),
        "metadata": {"source": "unit test", "frames_used": [0, 5, 9]},
    }
    fields.update(overrides)
    return P.Persona(**fields)


def test_evaluate_is_delta_blend_of_absolute_shapes():
    persona = make_persona()
    weights = np.array([0.5, 0.25, 0.0, 1.0], np.float32)
    expected = persona.neutral + sum(
        w * (b - persona.neutral) for w, b in zip(weights, persona.blendshapes, strict=True)
    )
    np.testing.assert_allclose(persona.evaluate(weights), expected, atol=1e-7)
    np.testing.assert_array_equal(persona.evaluate(np.zeros(4)), persona.neutral)
    np.testing.assert_allclose(persona.evaluate(np.eye(4)[1]), persona.blendshapes[1], atol=1e-7)
    batch = persona.evaluate(np.stack([weights, np.zeros(4)]))
    assert batch.shape == (2, persona.num_vertices, 3)
    np.testing.assert_allclose(batch[0], expected, atol=1e-7)


def test_a_static_albedo_finer_than_the_dynamic_maps_round_trips(tmp_path):
    """A baked static albedo (16 x 16) over 8 x 8 dynamic maps: eq. 2 upsamples the change
    bilinearly, and save/load keeps both sizes."""
    import cv2

    small = make_persona(size=8, mask_size=4)
    rng = np.random.default_rng(3)
    fine = P.Persona(**{**_fields_of(small), "albedo": rng.uniform(0.2, 0.8, (16, 16, 3)).astype(np.float32)})
    weights = np.array([0.7, 0.0, 0.3, 0.0], np.float32)
    change = small.albedo_at(weights, clip=False) - small.albedo
    expected = fine.albedo + cv2.resize(change, (16, 16), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(fine.albedo_at(weights, clip=False), expected, atol=1e-6)
    loaded = P.load(P.save(fine, tmp_path / "fine.persona", dynamic_dtype="float32", prune_tolerance=0))
    assert loaded.albedo.shape == (16, 16, 3) and loaded.albedo_dynamic.shape == (4, 8, 8, 3)
    np.testing.assert_allclose(loaded.albedo_at(weights, clip=False), expected, atol=1e-6)


def _fields_of(persona: P.Persona) -> dict:
    names = ("template_id", "blendshape_names", "neutral", "blendshapes", "faces", "uv", "albedo")
    rest = ("albedo_dynamic", "masks", "vertex_part", "face_part", "metadata")
    return {n: getattr(persona, n) for n in names + rest}


def test_albedo_at_follows_eq2_with_upsampled_masks():
    persona = make_persona(size=8, mask_size=4)
    weights = np.array([0.7, 0.0, 0.3, 0.5], np.float32)
    masks = np.repeat(np.repeat(persona.masks, 2, axis=1), 2, axis=2)
    dense = np.asarray(persona.albedo_dynamic)
    expected = persona.albedo + np.einsum("k,khw,khwc->hwc", weights, masks, dense)
    np.testing.assert_allclose(persona.albedo_at(weights, clip=False), expected, atol=1e-6)
    np.testing.assert_allclose(persona.albedo_at(weights), np.clip(expected, 0, 1), atol=1e-6)
    np.testing.assert_array_equal(persona.albedo_at(np.zeros(4)), persona.albedo)


def test_dynamic_albedo_is_sparse_but_reads_dense():
    persona = make_persona()
    dynamic = persona.albedo_dynamic
    assert dynamic.shape == (4, 8, 8, 3)
    assert dynamic.stored_indices == (0, 2, 3) and dynamic.zero_indices == (1,)
    assert not np.any(dynamic[1]) and dynamic[1].shape == (8, 8, 3)
    assert np.asarray(dynamic).shape == (4, 8, 8, 3)


def test_round_trip_float32_is_exact(tmp_path: Path):
    persona = make_persona()
    path = P.save(persona, tmp_path / "a.persona", dynamic_dtype="float32", prune_tolerance=0.0)
    loaded = P.load(path)
    for name in ("neutral", "blendshapes", "faces", "uv", "albedo", "masks", "vertex_part", "face_part"):
        got, want = getattr(loaded, name), getattr(persona, name)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.asarray(loaded.albedo_dynamic), np.asarray(persona.albedo_dynamic))
    assert loaded.blendshape_names == NAMES and loaded.template_id == persona.template_id
    assert loaded.metadata["source"] == "unit test" and loaded.metadata["frames_used"] == [0, 5, 9]
    assert loaded.metadata["software_version"] and loaded.metadata["created"]


def test_round_trip_float16_prunes_and_records(tmp_path: Path):
    persona = make_persona()
    path = P.save(persona, tmp_path / "a.persona")
    with zipfile.ZipFile(path) as archive:
        manifest = json.loads(archive.read("manifest.json"))
    section = manifest["albedo_dynamic"]
    assert section["stored"] == [0, 2] and section["pruned_as_zero"] == [1, 3]
    assert section["storage_dtype"] == "float16"
    loaded = P.load(path)
    assert loaded.albedo_dynamic.stored_indices == (0, 2)
    assert loaded.albedo_dynamic.dtype == np.float32
    error = np.abs(np.asarray(loaded.albedo_dynamic) - np.asarray(persona.albedo_dynamic)).max()
    assert error < 2.5e-4
    weights = np.array([1.0, 1.0, 1.0, 1.0], np.float32)
    assert np.abs(loaded.albedo_at(weights) - persona.albedo_at(weights)).max() < 1.0 / 255


def test_optional_parts_may_be_absent(tmp_path: Path):
    persona = make_persona(vertex_part=None, face_part=None)
    loaded = P.load(P.save(persona, tmp_path / "b.persona"))
    assert loaded.vertex_part is None and loaded.face_part is None


def test_arrays_are_read_only():
    persona = make_persona()
    with pytest.raises(ValueError):
        persona.neutral[0, 0] = 1.0
    with pytest.raises(ValueError):
        persona.albedo_dynamic[0][0, 0, 0] = 1.0


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"neutral": np.full((12, 3), np.nan, np.float32)}, "NaN"),
        ({"neutral": np.zeros((12, 2), np.float32)}, "shape"),
        ({"blendshapes": np.zeros((3, 12, 3), np.float32)}, "blendshapes"),
        ({"faces": np.array([[0, 1, 12]], np.int32)}, "faces"),
        ({"faces": np.array([[0.0, 1.0, 2.0]])}, "integers"),
        ({"blendshape_names": ("a", "b", "a", "c")}, "unique"),
        ({"blendshape_names": "jawOpen"}, "sequence"),
        ({"uv": np.full((12, 2), 1.5, np.float32)}, "uv"),
        ({"albedo": np.full((8, 8, 3), 1.2, np.float32)}, "[0, 1]"),
        ({"masks": np.zeros((4, 3, 3), np.float32)}, "divide"),
        ({"masks": np.full((4, 4, 4), -0.5, np.float32)}, "masks"),
        ({"albedo_dynamic": np.zeros((4, 3, 3, 3), np.float32)}, "albedo_dynamic"),
        ({"albedo_dynamic": np.full((4, 8, 8, 3), 3.0, np.float32)}, "rescale"),
        ({"vertex_part": np.full(12, 9, np.uint8)}, "Region"),
        ({"neutral": np.full((12, 3), 150.0, np.float32)}, "meters"),
        ({"units": "millimeters"}, "meters"),
        ({"template_id": ""}, "template_id"),
        ({"metadata": {"bad": object()}}, "JSON"),
    ],
)
def test_invalid_personas_raise_input_error(overrides, fragment):
    with pytest.raises(InputError, match=None) as info:
        make_persona(**overrides)
    assert fragment in str(info.value)


def test_weights_are_checked():
    persona = make_persona()
    with pytest.raises(InputError, match="expected"):
        persona.evaluate(np.zeros(3))
    with pytest.raises(InputError, match="NaN"):
        persona.albedo_at(np.array([np.nan, 0, 0, 0]))


def test_save_is_atomic_and_keeps_the_old_file(tmp_path: Path, monkeypatch):
    target = tmp_path / "keep.persona"
    P.save(make_persona(seed=1), target)
    assert target.stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
    before = target.read_bytes()

    def explode(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(persona_file, "write_npy_member", explode)
    with pytest.raises(OSError, match="disk full"):
        P.save(make_persona(seed=2), target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.persona"]


def _rewrite(path: Path, out: Path, edit_manifest=None, replace: dict[str, bytes] | None = None) -> Path:
    """Copy a persona zip, optionally editing the manifest or replacing members."""
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(out, "w") as target:
        for info in source.infolist():
            data = source.read(info.filename)
            if info.filename == "manifest.json" and edit_manifest is not None:
                manifest = json.loads(data)
                edit_manifest(manifest)
                data = json.dumps(manifest).encode()
            if replace and info.filename in replace:
                data = replace.pop(info.filename)
                if data is None:
                    continue
            target.writestr(info.filename, data)
        for name, data in (replace or {}).items():
            target.writestr(name, data)
    return out


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    return P.save(make_persona(), tmp_path / "good.persona")


def _npy_bytes(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=allow_pickle)
    return buffer.getvalue()


@pytest.mark.parametrize(
    ("edit", "replace", "fragment"),
    [
        (lambda m: m.update(version=3), None, "version 3 is not supported"),
        (lambda m: m.update(format="something.else"), None, "not a persona file"),
        (lambda m: m.pop("blendshape_names"), None, "blendshape_names"),
        (lambda m: m["albedo_dynamic"].update(stored=[0, 9]), None, "indices"),
        (lambda m: m["members"]["uv"].update(shape=[5, 2]), None, "shape"),
        (None, {"uv.npy": None}, "missing"),
        (None, {"manifest.json": None}, "manifest.json"),
        (None, {"manifest.json": b"{not json"}, "JSON"),
        (None, {"neutral.npy": b"\x93NUMPY garbage"}, "neutral.npy"),
        (None, {"uv.npy": _npy_bytes(np.zeros((12, 2), np.float64))}, "dtype"),
        (None, {"uv.npy": _npy_bytes(np.array([{"evil": 1}] * 12, dtype=object), True)}, "pickled"),
        (None, {"neutral.npy": _npy_bytes(np.full((12, 3), np.nan, np.float32))}, "NaN"),
    ],
)
def test_bad_files_raise_format_error(saved: Path, tmp_path: Path, edit, replace, fragment):
    bad = _rewrite(saved, tmp_path / "bad.persona", edit, dict(replace) if replace else None)
    with pytest.raises(FormatError) as info:
        P.load(bad)
    assert fragment in str(info.value)


def test_truncated_and_non_zip_files(saved: Path, tmp_path: Path):
    data = saved.read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 1):
        (tmp_path / "cut.persona").write_bytes(data[:cut])
        with pytest.raises(FormatError):
            P.load(tmp_path / "cut.persona")
    (tmp_path / "text.persona").write_text("hello")
    with pytest.raises(FormatError, match="truncated or damaged"):
        P.load(tmp_path / "text.persona")


def test_missing_file_is_input_error(tmp_path: Path):
    with pytest.raises(InputError, match="does not exist"):
        P.load(tmp_path / "nope.persona")


def test_dynamic_albedo_container_checks():
    with pytest.raises(InputError, match="outside"):
        DynamicAlbedo(2, 4, 4, {5: np.zeros((4, 4, 3))})
    with pytest.raises(InputError, match="shape"):
        DynamicAlbedo(2, 4, 4, {0: np.zeros((4, 3, 3))})
