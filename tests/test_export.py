"""ONNX export: files, metadata, onnxruntime parity below 1e-4, any number of frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_train import tiny_config

from ml_backend.errors import FormatError
from ml_backend.formats import nets_info
from ml_backend.nets import export
from ml_backend.template import load
from ml_backend.train.loop import build_nets


def _trained_looking(config):
    """Tiny nets with non-trivial weights everywhere (zero-initialised heads randomised)."""
    template = load()
    modelnet, tracknet = build_nets(config, template)
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for param in [*modelnet.parameters(), *tracknet.parameters()]:
            param.add_(torch.randn(param.shape, generator=gen) * 0.05)
        for module in tracknet.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.normal_(0.0, 0.1, generator=gen)
                module.running_var.uniform_(0.5, 1.5, generator=gen)
    return template, modelnet, tracknet


def test_export_parity_and_metadata(tmp_path: Path) -> None:
    config = tiny_config()
    template, modelnet, tracknet = _trained_looking(config)
    record = {"command": "test", "seed": config.seed, "duration_s": 0.0, "final_losses": {}}
    meta_path = export.export_models(
        modelnet,
        tracknet,
        template.masks,
        config,
        tmp_path,
        template_id=template.template_id,
        blendshape_names=template.names,
        record=record,
    )
    for name in (export.ENCODER_FILE, export.DECODER_FILE, export.TRACKNET_FILE):
        assert (tmp_path / name).stat().st_size > 1000
    meta = nets_info.read_metadata(tmp_path)
    assert meta_path.name == export.METADATA_FILE
    assert meta["template_id"] == template.template_id and meta["num_blendshapes"] == 56
    assert meta["files"]["tracknet"]["outputs"]["sh"] == ["F", 27]
    assert meta["training"]["command"] == "test" and meta["config"]["seed"] == config.seed
    gen = torch.Generator().manual_seed(0)
    for frames in (1, 3):  # the encoder runs per frame, the decoder on the mean: any N works
        images = torch.rand(2 * frames, 3, 64, 64, generator=gen)
        diffs = export.parity(modelnet, tracknet, template.masks, config, tmp_path, images, frames)
        assert set(diffs) >= {"feature0", "shape_blendshapes_uv", "albedo_uv", "weights", "sh"}
        assert max(diffs.values()) < export.PARITY_ATOL, diffs
    # exported decoder outputs carry the masks: nothing outside A_i
    import onnxruntime as ort

    enc = ort.InferenceSession(str(tmp_path / export.ENCODER_FILE))
    dec = ort.InferenceSession(str(tmp_path / export.DECODER_FILE))
    feats = enc.run(None, {"images": np.random.default_rng(0).random((1, 3, 64, 64), dtype=np.float32)})
    outputs = dict(
        zip(
            export.DECODER_OUTPUTS,
            dec.run(None, dict(zip(export.feature_names(5), feats, strict=True))),
            strict=True,
        )
    )
    outside = template.masks == 0
    assert np.abs(outputs["shape_blendshapes_uv"][0].transpose(0, 2, 3, 1)[outside]).max() == 0.0
    assert np.abs(outputs["shape_blendshapes_uv"]).max() > 0.0


def test_metadata_is_validated(tmp_path: Path) -> None:
    config = tiny_config()
    template, modelnet, tracknet = _trained_looking(config)
    export.export_models(
        modelnet,
        tracknet,
        template.masks,
        config,
        tmp_path,
        template_id=template.template_id,
        blendshape_names=template.names,
        record={},
    )
    with (tmp_path / export.TRACKNET_FILE).open("ab") as handle:
        handle.write(b"tampered")
    with pytest.raises(FormatError):
        nets_info.read_metadata(tmp_path)
    meta = json.loads((tmp_path / export.METADATA_FILE).read_text())
    meta["version"] = 99
    (tmp_path / export.METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(FormatError):
        nets_info.read_metadata(tmp_path)
    with pytest.raises(FormatError):
        nets_info.read_metadata(tmp_path / "missing")
