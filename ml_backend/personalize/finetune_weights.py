"""Shipped ONNX weights -> torch ModelNet / TrackNet, for fine-tuning (torch + onnx; training only).

The shipped product has ONNX files only (``ml_backend.nets.export``).  Export folds each
eval-mode BatchNorm into its convolution and renames folded tensors, so weights are matched by
*order*, not name: the torch leaf modules (Conv2d, Linear, GroupNorm, BatchNorm2d) in the order
a forward pass runs them, against the ONNX parameter nodes in graph order (Conv, Gemm, and the
Mul / Add pair after each InstanceNormalization, which is how GroupNorm is exported).  A folded
BatchNorm becomes an exact identity carrying the folded bias (mean 0, variance 1 - eps).  Every
load is verified: the torch nets must reproduce onnxruntime's outputs on random images
(``PARITY_ATOL``), otherwise :class:`FormatError` says to pass a training checkpoint instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..errors import FormatError
from ..formats.nets_info import TRACK_OUTPUTS
from ..nets.modelnet import ModelNet
from ..nets.tracknet import TrackNet
from ..runtime.nets import FaceNets

PARITY_ATOL = 1e-3
"""Largest tolerated |torch - onnxruntime| after loading (float32 reassociation is ~1e-5)."""
PARITY_FRAMES = 2
LOAD_HINT = "pass --checkpoint with the training checkpoint (checkpoint.safetensors) instead"


def _initializers(path: Path) -> tuple[Any, dict[str, np.ndarray], dict[str, str]]:
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(str(path)).graph
    values = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    for node in graph.node:
        if node.op_type == "Constant":
            for attr in node.attribute:
                if attr.name == "value":
                    values[node.output[0]] = numpy_helper.to_array(attr.t)
    alias = {n.output[0]: n.input[0] for n in graph.node if n.op_type == "Identity"}
    return graph, values, alias


def _param_sequence(path: Path) -> list[tuple[str, list[np.ndarray]]]:
    """ONNX parameter groups in graph order: ('conv', [W, B?]), ('gemm', [W, B]), ('norm', [g, b])."""
    graph, values, alias = _initializers(path)

    def value(name: str) -> np.ndarray | None:
        while name in alias:
            name = alias[name]
        return values.get(name)

    out: list[tuple[str, list[np.ndarray]]] = []
    pending_norm: list[np.ndarray] | None = None
    for node in graph.node:
        if node.op_type == "Conv":
            out.append(("conv", [a for a in (value(n) for n in node.input[1:]) if a is not None]))
        elif node.op_type == "Gemm":
            trans_b = any(a.name == "transB" and a.i == 1 for a in node.attribute)
            weight = value(node.input[1])
            if weight is None:
                raise FormatError(f"{path}: a Gemm without constant weights; {LOAD_HINT}")
            out.append(("gemm", [weight if trans_b else weight.T, value(node.input[2])]))
        elif node.op_type == "InstanceNormalization":
            pending_norm = []
        elif pending_norm is not None and node.op_type in ("Mul", "Add"):
            constant = next(
                (value(n) for n in node.input if value(n) is not None and value(n).ndim == 3), None
            )
            if constant is not None:
                pending_norm.append(constant.reshape(-1))
                if len(pending_norm) == 2:
                    out.append(("norm", pending_norm))
                    pending_norm = None
    return out


def _leaf_order(module: nn.Module, run: Any) -> list[nn.Module]:
    order: list[nn.Module] = []
    kinds = (nn.Conv2d, nn.Linear, nn.GroupNorm, nn.BatchNorm2d)
    hooks = [
        m.register_forward_hook(lambda mod, _i, _o: order.append(mod))
        for m in module.modules()
        if isinstance(m, kinds)
    ]
    try:
        with torch.no_grad():
            run()
    finally:
        for hook in hooks:
            hook.remove()
    return order


def _assign(leaves: list[nn.Module], params: list[tuple[str, list[np.ndarray]]], label: str) -> None:
    queue = list(params)
    i = 0
    while i < len(leaves):
        leaf = leaves[i]
        if not queue:
            raise FormatError(f"{label}: the ONNX file has fewer parameter layers than the net; {LOAD_HINT}")
        kind, arrays = queue.pop(0)
        if isinstance(leaf, nn.Conv2d) and kind == "conv":
            weight = torch.as_tensor(np.array(arrays[0]))
            if weight.shape != leaf.weight.shape:
                raise FormatError(
                    f"{label}: conv {tuple(weight.shape)} vs {tuple(leaf.weight.shape)}; {LOAD_HINT}"
                )
            leaf.weight.data.copy_(weight)
            bias = torch.as_tensor(np.array(arrays[1])) if len(arrays) > 1 else None
            follower = leaves[i + 1] if i + 1 < len(leaves) else None
            if isinstance(follower, nn.BatchNorm2d):  # folded into this conv at export
                follower.running_mean.zero_()
                follower.running_var.fill_(1.0 - follower.eps)
                follower.weight.data.fill_(1.0)
                follower.bias.data.copy_(bias if bias is not None else torch.zeros_like(follower.bias))
                i += 1
            elif leaf.bias is not None:
                leaf.bias.data.copy_(bias if bias is not None else torch.zeros_like(leaf.bias))
            elif bias is not None and float(bias.abs().max()) > 0:
                raise FormatError(f"{label}: a conv has a bias the net cannot hold; {LOAD_HINT}")
        elif (isinstance(leaf, nn.Linear) and kind == "gemm") or (
            isinstance(leaf, nn.GroupNorm) and kind == "norm"
        ):
            leaf.weight.data.copy_(torch.as_tensor(np.array(arrays[0])))
            leaf.bias.data.copy_(torch.as_tensor(np.array(arrays[1])))
        else:
            raise FormatError(
                f"{label}: layer {i} is {type(leaf).__name__} but the ONNX has {kind}; {LOAD_HINT}"
            )
        i += 1
    if queue:
        raise FormatError(
            f"{label}: the ONNX file has {len(queue)} more parameter layers than the net; {LOAD_HINT}"
        )


def _mean_albedo(path: Path, uv_size: int) -> np.ndarray:
    graph, values, alias = _initializers(path)
    for node in graph.node:
        if node.op_type == "Add":
            for name in node.input:
                while name in alias:
                    name = alias[name]
                array = values.get(name)
                if array is not None and array.shape == (1, 3, uv_size, uv_size):
                    return array[0]
    raise FormatError(f"{path}: no mean albedo R_0^t found; {LOAD_HINT}")


def load_onnx_weights(modelnet: ModelNet, tracknet: TrackNet, nets: FaceNets) -> dict[str, float]:
    """Fill ``modelnet`` / ``tracknet`` from the ONNX files of ``nets``; returns the parity diffs.

    TrackNet's BatchNorms become folded identities: keep TrackNet in eval mode when training.
    """
    import json

    models_dir = nets.info.models_dir
    meta = json.loads((models_dir / "facepersona_nets.json").read_text())
    files = {key: models_dir / entry["file"] for key, entry in meta["files"].items()}
    p = nets.info.image_px
    images = torch.rand(PARITY_FRAMES, 3, p, p, generator=torch.Generator().manual_seed(1))
    modelnet.eval()
    tracknet.eval()
    _assign(_leaf_order(tracknet, lambda: tracknet(images)), _param_sequence(files["tracknet"]), "tracknet")
    encoder_leaves = _leaf_order(modelnet.encoder, lambda: modelnet.encoder(images))
    _assign(encoder_leaves, _param_sequence(files["modelnet_encoder"]), "modelnet encoder")
    features = modelnet.encoder(images)
    decoder_leaves = _leaf_order(modelnet.decoder, lambda: modelnet.decoder(features))
    _assign(decoder_leaves, _param_sequence(files["modelnet_decoder"]), "modelnet decoder")
    albedo = _mean_albedo(files["modelnet_decoder"], nets.info.uv_size)
    modelnet.mean_albedo.data.copy_(torch.as_tensor(np.array(albedo)))
    return parity(modelnet, tracknet, nets, images)


def parity(modelnet: ModelNet, tracknet: TrackNet, nets: FaceNets, images: torch.Tensor) -> dict[str, float]:
    """Max |torch - onnxruntime| per output; raises :class:`FormatError` above :data:`PARITY_ATOL`."""
    x = images.numpy().astype(np.float32)
    with torch.no_grad():
        track = tracknet(images)
        corrections = modelnet.decoder(tuple(f.mean(0, keepdim=True) for f in modelnet.encoder(images)))
    onnx_track = nets.track(x)
    diffs = {
        name: float(np.abs(getattr(onnx_track, name) - getattr(track, name).numpy()).max())
        for name in TRACK_OUTPUTS
    }
    decoded = nets.decode(nets.encode_mean(x))
    diffs["shape_identity_uv"] = float(
        np.abs(decoded.shape_identity - corrections.shape0[0].permute(1, 2, 0).numpy()).max()
    )
    albedo = (modelnet.mean_albedo + corrections.albedo0[0]).detach().permute(1, 2, 0).numpy()
    diffs["albedo_uv"] = float(np.abs(decoded.albedo - albedo).max())
    worst = max(diffs, key=diffs.get)
    if diffs[worst] > PARITY_ATOL:
        raise FormatError(
            f"weights loaded from {nets.info.models_dir} do not reproduce the ONNX output {worst} "
            f"(max diff {diffs[worst]:.2e} > {PARITY_ATOL}); {LOAD_HINT}"
        )
    return diffs
