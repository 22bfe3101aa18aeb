"""ONNX export of ModelNet (per-frame encoder + decoder on the averaged feature) and TrackNet.

Files (``ml_backend/models/``):

* ``modelnet_encoder.onnx``: ``images (F, 3, P, P)`` in [0, 1] -> ``feature0 .. feature4``
  (F, C_l, P / 2^(l+1), P / 2^(l+1)).  The runtime averages every feature over a person's
  frames (any number of them) and feeds the means to the decoder.
* ``modelnet_decoder.onnx``: ``feature0 .. feature4`` (B, ...) -> ``shape_identity_uv`` (B, 3, U, U)
  Delta_0^S in meters; ``shape_blendshapes_uv`` (B, K, 3, U, U) A_i Delta_i^S in meters (attention
  masks applied); ``albedo_uv`` (B, 3, U, U) static albedo R_0^t + Delta_0^R; ``albedo_dynamic_uv``
  (B, K, 3, U, U) A_i Delta_i^R.  UV maps have row 0 at the top (v = 1); F (``ml_backend.model.uvmap``)
  brings them to the vertices, then eq. 1 and eq. 2 apply.  Corrections switched off by the
  training's ablation row are exported as zeros.
* ``tracknet.onnx``: ``images (F, 3, P, P)`` -> ``weights (F, K)``, ``euler_rad (F, 3)`` (Blender
  'XYZ'), ``translation_m (F, 3)`` (OpenCV camera frame), ``sh (F, 27)``.
* ``facepersona_nets.json``: format/version, template id, shapes and names of every input and
  output, blendshape names, the training configuration and the training record, sha256 of
  each ONNX file (the format, its constants and its one reader: ``ml_backend.formats.nets_info``).
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..formats.nets_info import (
    DECODER_FILE,
    DECODER_OUTPUTS,
    ENCODER_FILE,
    METADATA_FILE,
    NETS_FORMAT,
    NETS_VERSION,
    TRACK_OUTPUTS,
    TRACKNET_FILE,
    sha256,
)
from .config import CONFIG_VERSION, TrainingConfig
from .modelnet import ModelNet
from .tracknet import TrackNet

OPSET = 17
"""ONNX opset: supported by onnxruntime >= 1.14 (the extension bundles 1.32)."""
FILE_MODE = 0o644
"""Exported files are world-readable (mkstemp creates them private)."""
PARITY_ATOL = 1e-4
"""Largest tolerated |onnxruntime - torch| on any output (the parity bound)."""


def feature_names(levels: int) -> tuple[str, ...]:
    """``feature0`` .. ``feature{levels-1}``."""
    return tuple(f"feature{i}" for i in range(levels))


class EncoderForExport(nn.Module):
    """E^model alone: images -> per-level features."""

    def __init__(self, modelnet: ModelNet) -> None:
        super().__init__()
        self.encoder = modelnet.encoder

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return self.encoder(images)


class DecoderForExport(nn.Module):
    """D_S and D_R on averaged features, with attention masks, R_0^t and ablation applied."""

    def __init__(self, modelnet: ModelNet, masks: torch.Tensor, shape_on: bool, albedo_on: bool) -> None:
        super().__init__()
        self.decoder = modelnet.decoder
        self.mean_albedo = modelnet.mean_albedo
        self.register_buffer("masks", masks.float()[None, :, None])  # (1, K, 1, U, U)
        self.shape_gain = 1.0 if shape_on else 0.0
        self.albedo_gain = 1.0 if albedo_on else 0.0

    def forward(self, *features: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.decoder(tuple(features))
        return (
            out.shape0 * self.shape_gain,
            out.shape * self.masks * self.shape_gain,
            self.mean_albedo.unsqueeze(0) + out.albedo0 * self.albedo_gain,
            out.albedo * self.masks * self.albedo_gain,
        )


class TrackNetForExport(nn.Module):
    """TrackNet with a tuple output."""

    def __init__(self, tracknet: TrackNet) -> None:
        super().__init__()
        self.tracknet = tracknet

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        p = self.tracknet(images)
        return p.weights, p.euler_rad, p.translation_m, p.sh


def _export(
    module: nn.Module,
    args: tuple[torch.Tensor, ...],
    path: Path,
    inputs: tuple[str, ...],
    outputs: tuple[str, ...],
    batch_axis: str,
) -> None:
    axes = {name: {0: batch_axis} for name in (*inputs, *outputs)}
    fd, tmp = tempfile.mkstemp(suffix=".onnx", dir=path.parent)
    os.close(fd)
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.simplefilter("ignore", DeprecationWarning)  # the TorchScript exporter (no onnxscript)
            warnings.simplefilter("ignore", FutureWarning)
            torch.onnx.export(
                module,
                args,
                tmp,
                input_names=list(inputs),
                output_names=list(outputs),
                dynamic_axes=axes,
                opset_version=OPSET,
                dynamo=False,
                do_constant_folding=True,
            )
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def export_models(
    modelnet: ModelNet,
    tracknet: TrackNet,
    masks: np.ndarray,
    config: TrainingConfig,
    out_dir: Path,
    *,
    template_id: str,
    blendshape_names: tuple[str, ...],
    record: dict[str, Any],
) -> Path:
    """Write the three ONNX files and their JSON into ``out_dir``; returns the JSON path.

    Args:
        modelnet, tracknet: trained nets (exported in eval mode, on the CPU, float32).
        masks: (K, U, U) template attention masks A_i.
        config: the training configuration (its ablation row decides what is exported).
        template_id: ``Template.template_id`` the nets were trained on.
        blendshape_names: the K names, in output order.
        record: the training record (command, seed, duration, final losses).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    dims = config.dims
    modelnet = modelnet.cpu().eval().float()
    tracknet = tracknet.cpu().eval().float()
    images = torch.rand(2, 3, dims.image_px, dims.image_px, generator=torch.Generator().manual_seed(0))
    names = feature_names(len(dims.model_channels))
    encoder = EncoderForExport(modelnet).eval()
    decoder = DecoderForExport(
        modelnet,
        torch.as_tensor(np.array(masks)),
        config.ablation.shape_corrections,
        config.ablation.albedo_corrections,
    ).eval()
    track = TrackNetForExport(tracknet).eval()
    with torch.no_grad():
        features = encoder(images)
    _export(encoder, (images,), out_dir / ENCODER_FILE, ("images",), names, "frames")
    _export(
        decoder,
        tuple(f.mean(0, keepdim=True).repeat(2, 1, 1, 1) for f in features),
        out_dir / DECODER_FILE,
        names,
        DECODER_OUTPUTS,
        "identities",
    )
    _export(track, (images,), out_dir / TRACKNET_FILE, ("images",), TRACK_OUTPUTS, "frames")
    metadata = {
        **_interface(dims, names, template_id, blendshape_names),
        "sha256": {name: sha256(out_dir / name) for name in (ENCODER_FILE, DECODER_FILE, TRACKNET_FILE)},
        "config": config.to_dict(),
        "training": record,
    }
    path = out_dir / METADATA_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(metadata, indent=2) + "\n")
    os.replace(tmp, path)
    return path


def _interface(
    dims: Any, names: tuple[str, ...], template_id: str, blendshape_names: tuple[str, ...]
) -> dict[str, Any]:
    """The JSON sidecar's description of the three files: inputs, outputs, shapes and units."""
    p, u, k = dims.image_px, dims.uv_size, dims.num_blendshapes
    feature_shapes = {
        name: ["N", c, p // 2 ** (i + 1), p // 2 ** (i + 1)]
        for i, (name, c) in enumerate(zip(names, dims.model_channels, strict=True))
    }
    return {
        "format": NETS_FORMAT,
        "version": NETS_VERSION,
        "config_version": CONFIG_VERSION,
        "template_id": template_id,
        "image_px": p,
        "uv_size": u,
        "num_blendshapes": k,
        "blendshape_names": list(blendshape_names),
        "image_range": [0.0, 1.0],
        "files": {
            "modelnet_encoder": {
                "file": ENCODER_FILE,
                "inputs": {"images": ["F", 3, p, p]},
                "outputs": feature_shapes,
            },
            "modelnet_decoder": {
                "file": DECODER_FILE,
                "inputs": {name: ["B", *shape[1:]] for name, shape in feature_shapes.items()},
                "outputs": {
                    "shape_identity_uv": ["B", 3, u, u],
                    "shape_blendshapes_uv": ["B", k, 3, u, u],
                    "albedo_uv": ["B", 3, u, u],
                    "albedo_dynamic_uv": ["B", k, 3, u, u],
                },
            },
            "tracknet": {
                "file": TRACKNET_FILE,
                "inputs": {"images": ["F", 3, p, p]},
                "outputs": {
                    "weights": ["F", k],
                    "euler_rad": ["F", 3],
                    "translation_m": ["F", 3],
                    "sh": ["F", 27],
                },
            },
        },
        "units": {
            "shape_identity_uv": "meters, Blender frame",
            "shape_blendshapes_uv": "meters, masks applied",
            "albedo_uv": "albedo [0, 1]",
            "albedo_dynamic_uv": "albedo units, masks applied",
            "euler_rad": "Blender XYZ Euler, radians",
            "translation_m": "OpenCV camera frame, meters",
            "sh": "channel-major 3 x 9 SH",
            "weights": "[0, 1]",
        },
    }


def parity(
    modelnet: ModelNet,
    tracknet: TrackNet,
    masks: np.ndarray,
    config: TrainingConfig,
    models_dir: Path,
    images: torch.Tensor,
    frames_per_identity: int,
) -> dict[str, float]:
    """Max |onnxruntime - torch| per output for ``images`` (F, 3, P, P) grouped in identities.

    The encoder runs per frame in ONNX, the features are averaged per identity in numpy, and
    the decoder runs on the means: the same path as the runtime.
    """
    import onnxruntime as ort

    from .modelnet import average_over_frames

    modelnet = modelnet.cpu().eval()
    tracknet = tracknet.cpu().eval()
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1

    def session(name: str) -> Any:
        return ort.InferenceSession(str(models_dir / name), options, providers=["CPUExecutionProvider"])

    x = images.numpy().astype(np.float32)
    diffs: dict[str, float] = {}
    with torch.no_grad():
        feats = EncoderForExport(modelnet)(images)
        means = average_over_frames(feats, frames_per_identity)
        decoder = DecoderForExport(
            modelnet,
            torch.as_tensor(np.array(masks)),
            config.ablation.shape_corrections,
            config.ablation.albedo_corrections,
        )
        ref_dec = decoder(*means)
        ref_track = TrackNetForExport(tracknet)(images)
    names = feature_names(len(feats))
    onnx_feats = session(ENCODER_FILE).run(list(names), {"images": x})
    for name, a, b in zip(names, onnx_feats, feats, strict=True):
        diffs[name] = float(np.abs(a - b.numpy()).max())
    onnx_means = [f.reshape(-1, frames_per_identity, *f.shape[1:]).mean(1) for f in onnx_feats]
    dec = session(DECODER_FILE).run(list(DECODER_OUTPUTS), dict(zip(names, onnx_means, strict=True)))
    for name, a, b in zip(DECODER_OUTPUTS, dec, ref_dec, strict=True):
        diffs[name] = float(np.abs(a - b.numpy()).max())
    track = session(TRACKNET_FILE).run(list(TRACK_OUTPUTS), {"images": x})
    for name, a, b in zip(TRACK_OUTPUTS, track, ref_track, strict=True):
        diffs[name] = float(np.abs(a - b.numpy()).max())
    return diffs
