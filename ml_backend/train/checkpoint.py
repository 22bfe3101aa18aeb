"""Training checkpoints: one safetensors file (nets + Adam state) with JSON metadata, validated on load.

Tensor keys: ``modelnet.<param>``, ``tracknet.<param>`` (state dicts, buffers included) and
``optim.<index>.<name>`` (Adam moments; the step counts too).  Metadata (safetensors'
string map): ``format``, ``version``, ``config`` (``TrainingConfig.to_dict`` as JSON),
``state`` (JSON: global step, stage, template id, optimizer param groups, elapsed seconds,
last losses).  Writes go to a temporary file, then rename.  Never pickle.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from ..errors import FormatError
from ..nets.config import CONFIG_VERSION, OLDEST_READABLE_CONFIG, TrainingConfig

CHECKPOINT_FORMAT = "facepersona.checkpoint"
CHECKPOINT_VERSION = 1
RETRAIN_HINT = "delete it to start over, or resume with the configuration it was written with"


@dataclass(frozen=True)
class TrainState:
    """Where a run stands: ``step`` completed steps overall, ``stage`` 1 or 2, seconds trained."""

    step: int
    stage: int
    template_id: str
    elapsed_s: float
    losses: dict[str, float]


def save_checkpoint(
    path: Path,
    config: TrainingConfig,
    state: TrainState,
    modelnet: nn.Module,
    tracknet: nn.Module,
    optimizer: torch.optim.Optimizer,
) -> None:
    """Write one checkpoint atomically."""
    tensors: dict[str, torch.Tensor] = {}
    for prefix, net in (("modelnet", modelnet), ("tracknet", tracknet)):
        for key, value in net.state_dict().items():
            tensors[f"{prefix}.{key}"] = value.detach().cpu().contiguous()
    optim_state = optimizer.state_dict()
    for index, slots in optim_state["state"].items():
        for name, value in slots.items():
            tensors[f"optim.{index}.{name}"] = torch.as_tensor(value).detach().cpu().contiguous()
    metadata = {
        "format": CHECKPOINT_FORMAT,
        "version": str(CHECKPOINT_VERSION),
        "config_version": str(CONFIG_VERSION),
        "config": json.dumps(config.to_dict()),
        "state": json.dumps(
            {
                "step": state.step,
                "stage": state.stage,
                "template_id": state.template_id,
                "elapsed_s": state.elapsed_s,
                "losses": state.losses,
                "param_groups": optim_state["param_groups"],
            }
        ),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".safetensors", dir=path.parent)
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata=metadata)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_metadata(path: Path) -> tuple[TrainingConfig, dict[str, Any]]:
    """(config, state JSON) of a checkpoint, validated; raises :class:`FormatError`."""
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = handle.metadata() or {}
    except (OSError, SafetensorError) as error:
        raise FormatError(f"checkpoint {path} is unreadable ({error}); {RETRAIN_HINT}") from error
    if metadata.get("format") != CHECKPOINT_FORMAT:
        raise FormatError(f"{path} is not a FacePersona checkpoint (format {metadata.get('format')!r})")
    config_version = metadata.get("config_version", "")
    if metadata.get("version") != str(CHECKPOINT_VERSION) or not config_version.isdigit():
        raise FormatError(
            f"checkpoint {path} has version {metadata.get('version')}/{config_version}, this "
            f"FacePersona reads {CHECKPOINT_VERSION}/{OLDEST_READABLE_CONFIG}-{CONFIG_VERSION}; {RETRAIN_HINT}"
        )
    try:
        config = TrainingConfig.from_versioned_dict(json.loads(metadata["config"]), int(config_version))
        state = json.loads(metadata["state"])
    except (KeyError, json.JSONDecodeError) as error:
        raise FormatError(f"checkpoint {path} has corrupt metadata ({error}); {RETRAIN_HINT}") from error
    except FormatError as error:
        raise FormatError(f"checkpoint {path}: {error}") from error
    return config, state


def _load_net(net: nn.Module, tensors: dict[str, torch.Tensor], prefix: str, path: Path) -> None:
    expected = net.state_dict()
    stored = {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
    if set(stored) != set(expected):
        missing = sorted(set(expected) - set(stored))[:5]
        extra = sorted(set(stored) - set(expected))[:5]
        raise FormatError(
            f"checkpoint {path}: {prefix} keys differ (missing {missing}, unexpected {extra}); {RETRAIN_HINT}"
        )
    for key, value in stored.items():
        if value.shape != expected[key].shape:
            raise FormatError(
                f"checkpoint {path}: {prefix}.{key} has shape {tuple(value.shape)}, the net expects "
                f"{tuple(expected[key].shape)}; {RETRAIN_HINT}"
            )
    net.load_state_dict(stored)


def load_checkpoint(
    path: Path,
    config: TrainingConfig,
    modelnet: nn.Module,
    tracknet: nn.Module,
    optimizer: torch.optim.Optimizer | None,
) -> TrainState:
    """Load nets (and the optimizer, when its stage matches) in place; returns the :class:`TrainState`.

    Raises :class:`FormatError` when the file is not a checkpoint of ``config``.
    """
    stored_config, state = read_metadata(path)
    if stored_config != config:
        raise FormatError(f"checkpoint {path} was written with another configuration; {RETRAIN_HINT}")
    tensors = load_file(str(path), device="cpu")
    _load_net(modelnet, tensors, "modelnet", path)
    _load_net(tracknet, tensors, "tracknet", path)
    if optimizer is not None:
        slots: dict[int, dict[str, torch.Tensor]] = {}
        for key, value in tensors.items():
            if key.startswith("optim."):
                _, index, name = key.split(".", 2)
                slots.setdefault(int(index), {})[name] = value
        try:
            optimizer.load_state_dict({"state": slots, "param_groups": state["param_groups"]})
        except (ValueError, KeyError) as error:
            raise FormatError(
                f"checkpoint {path}: optimizer state does not fit ({error}); {RETRAIN_HINT}"
            ) from error
    return _train_state(state)


def _train_state(state: dict[str, Any]) -> TrainState:
    """The :class:`TrainState` of a checkpoint's ``state`` JSON."""
    return TrainState(
        step=int(state["step"]),
        stage=int(state["stage"]),
        template_id=str(state["template_id"]),
        elapsed_s=float(state["elapsed_s"]),
        losses={k: float(v) for k, v in state["losses"].items()},
    )


def warm_start(
    path: Path, config: TrainingConfig, modelnet: nn.Module, tracknet: nn.Module
) -> tuple[TrainingConfig, TrainState]:
    """Load the nets of another run's checkpoint (no optimizer state) for a warm start.

    The source may be another Table 1 row (its ablation, schedule and step count may differ),
    but it must share the network dimensions, the corpus and its seed, so the new run continues
    the same sample stream.  Returns the source's config and state.
    """
    source_config, state = read_metadata(path)
    # The landmark lift adds no weights, so a run may switch it on over nets trained without it;
    # eq. 5's targets do not change the sample stream (images, landmarks, truth), so a row with
    # the parsing loss may draw them another way than its warm-up did.
    comparable = replace(
        source_config,
        dims=replace(source_config.dims, landmark_lift=config.dims.landmark_lift),
        corpus=replace(source_config.corpus, parsing_target=config.corpus.parsing_target),
    )
    for part in ("dims", "corpus", "seed"):
        if getattr(comparable, part) != getattr(config, part):
            raise FormatError(
                f"warm start {path}: its {part} differ from this run's; warm-start only from a run "
                "with the same network dimensions, corpus settings and seed"
            )
    tensors = load_file(str(path), device="cpu")
    _load_net(modelnet, tensors, "modelnet", path)
    _load_net(tracknet, tensors, "tracknet", path)
    return source_config, _train_state(state)
