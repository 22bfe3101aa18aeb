"""``train-personalization``: self-supervised fine-tuning of ModelNet + TrackNet on one person (torch).

Starts from the shipped nets (ONNX weights loaded exactly by :mod:`.finetune_weights`, or a
training checkpoint), then minimises the training's own eq. 3 (``ml_backend.train.compose``
``JointModel`` + ``losses.total_loss``: photometric, image gradient, landmark, parsing,
Laplacian, blendshape gradient, regularisers) on the artist's selected frames, with the video
front end's real targets: the 468 FaceMesh landmarks (the template's first 468 vertices) and the
landmark-derived parsing maps.  Each step uses ``frames_per_step`` random frames of the
selection.  To fit a few minutes of a 2-core CPU, the bodies of both nets are frozen and their
activations cached once (:class:`.finetune_body.FrozenBody`): the steps train TrackNet's fully connected layers,
ModelNet's decoder heads (the 1 x 1 convs that emit every UV correction) and the mean albedo
R_0^t, i.e. the person-specific read-out of features the shipped nets already compute.

Bounded: ``max_seconds`` of wall time (export included), ``max_steps``, and early stopping when
the smoothed loss has not improved for ``patience`` steps; the best state (lowest smoothed
loss) is kept.  Evaluation: on held-out frames of the same video (analyzed frames not in the
selection) the landmark NME and the photometric l2,1 error of the shipped nets and of the
fine-tuned ones are measured the same way (ModelNet on the selection, TrackNet per held-out
frame, the project's renderer).  Outputs (``out_dir``): ``persona.persona`` (from the fine-tuned
ModelNet through the ONNX runtime path, as ``personalize`` does), ``models/`` (all three ONNX
files + JSON, for ``track --models``), ``finetune_report.json``.  Everything is written to
temporary names and renamed at the end, so a cancelled run leaves earlier results in place.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, NoFaceError
from ..formats.nets_info import has_nets
from ..nets.config import EQ5_AT_TRACKNET_POSE
from ..progress import ProgressCallback, check_cancel, null_progress
from ..runtime.nets import MODELS_DIR
from .finetune_body import FrozenBody, evaluate, frame_targets, person_lift
from .finetune_output import (
    MODELS_SUBDIR,
    PERSONA_FILE,
    REPORT_FILE,
    FinetuneResult,
    write_outputs,
    write_report,
)

__all__ = [
    "MODELS_SUBDIR",
    "PERSONA_FILE",
    "REPORT_FILE",
    "FinetuneOptions",
    "FinetuneResult",
    "evaluate",
    "finetune",
]

LOG = logging.getLogger(__name__)

EXPORT_RESERVE_S = 25.0
"""Seconds kept free of the budget for the evaluation, ONNX export and the persona."""
MIN_TRAIN_FRAMES = 2
"""Fewer selected frames than this cannot be told apart from the held-out ones."""
EMA_DECAY = 0.9
"""Smoothing of the loss curve used for early stopping and for picking the best state."""


@dataclass(frozen=True)
class FinetuneOptions:
    """Budget and optimiser settings of one fine-tuning run."""

    max_seconds: float = 180.0
    """Wall-time budget, export included (the target: 16 frames in 3 minutes on a 2-core CPU)."""
    max_steps: int = 400
    frames_per_step: int = 2
    """Frames rendered per step: 2 halves the step time of the paper's N = 4 (a step costs
    1.5-5 s on a 2-core CPU), and ModelNet's persona uses every selected frame anyway."""
    learning_rate: float = 5e-4
    """Adam rate for the last layers only: 5x the paper's 1e-4, since a run has tens of steps,
    not thousands (the early-stopping state guards against overshoot)."""
    patience: int = 40
    """Stop when the smoothed loss has not improved by ``min_improvement`` for this many steps."""
    min_improvement: float = 0.002
    holdout_frames: int = 6
    threads: int = 2
    seed: int = 7
    models_dir: Path = MODELS_DIR
    checkpoint: Path | None = None
    """A training checkpoint to start from instead of the ONNX files."""

    def __post_init__(self) -> None:
        if not (self.max_seconds > 0 and self.max_steps >= 1 and self.frames_per_step >= 1):
            raise InputError("max_seconds, max_steps and frames_per_step must be positive")


def _split(analysis: Any, train: np.ndarray, holdout: int) -> tuple[np.ndarray, np.ndarray]:
    """The selection's analysis positions and up to ``holdout`` evenly spread others to score on
    (the selection itself when the video has no other frame with a face)."""
    if train.size < MIN_TRAIN_FRAMES:
        raise NoFaceError(
            f"fine-tuning needs at least {MIN_TRAIN_FRAMES} frames with a face, got {train.size}; "
            "select more frames (`facepersona analyze --select 16`)"
        )
    rest = np.setdiff1d(np.flatnonzero(analysis.found), train)
    if rest.size == 0:
        return train, train
    picks = np.unique(np.round(np.linspace(0, rest.size - 1, min(holdout, rest.size))).astype(int))
    return train, rest[picks]


def _build(options: FinetuneOptions, template: Any) -> tuple[Any, Any, Any, str]:
    """Config + nets, filled from the checkpoint, the ONNX files or (said plainly) fresh."""
    from ..nets.config import TrainingConfig
    from ..train.loop import build_nets

    if options.checkpoint is not None:
        from ..train.checkpoint import load_checkpoint, read_metadata

        config, _ = read_metadata(Path(options.checkpoint))
        modelnet, tracknet = build_nets(config, template)
        load_checkpoint(Path(options.checkpoint), config, modelnet, tracknet, None)
        return config, modelnet, tracknet, f"training checkpoint {options.checkpoint}"
    if has_nets(options.models_dir):
        from ..runtime.nets import FaceNets
        from .finetune_weights import load_onnx_weights

        nets = FaceNets(options.models_dir, 1)
        meta = json.loads((Path(options.models_dir) / "facepersona_nets.json").read_text())
        config = TrainingConfig.from_versioned_dict(meta["config"], int(meta.get("config_version", 0)))
        modelnet, tracknet = build_nets(config, template)
        load_onnx_weights(modelnet, tracknet, nets)
        return config, modelnet, tracknet, nets.info.describe()
    config = TrainingConfig()
    modelnet, tracknet = build_nets(config, template)
    return config, modelnet, tracknet, f"FRESHLY INITIALISED nets (no ONNX nets in {options.models_dir})"


def _base_steps(options: FinetuneOptions) -> int:
    """Training steps of the starting nets (0 for fresh nets or a record without steps)."""
    if options.checkpoint is None and has_nets(options.models_dir):
        from ..formats.nets_info import read_info

        steps = read_info(options.models_dir).training.get("steps", 0)
        return int(steps) if isinstance(steps, int | float) else 0
    return 0


def _optimise(
    joint: Any,
    body: FrozenBody,
    train: dict[str, Any],
    config: Any,
    options: FinetuneOptions,
    clock: tuple[float, float],
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> tuple[int, str]:
    """Adam on ``body.params`` over random ``frames_per_step`` subsets of ``train`` until the
    step limit, the ``clock`` (started, deadline) or early stopping; leaves the best state (lowest
    smoothed loss) in the parameters.  Returns the steps taken and why it stopped."""
    import torch

    from ..train import losses
    from ..train.corpus import Batch

    started, deadline = clock
    rng = np.random.default_rng(options.seed)
    n_train = len(train["images"])
    params = body.params
    optimizer = torch.optim.Adam(params, lr=options.learning_rate, betas=config.optim.adam_betas)

    def snapshot() -> list[Any]:
        return [p.detach().clone() for p in params]

    best_state = snapshot()
    best_ema = float("inf")
    ema: float | None = None
    since_best = 0
    stopped = "max_steps"
    step = 0
    k_grad = min(config.optim.gradient_loss_blendshapes, config.dims.num_blendshapes)
    while step < options.max_steps:
        check_cancel(cancel)
        if time.monotonic() >= deadline:
            stopped = "time budget"
            break
        pick = np.sort(rng.choice(n_train, size=min(options.frames_per_step, n_train), replace=False))
        body.tracknet_bank.index = torch.as_tensor(pick)
        batch = Batch(
            images=train["images"][pick][None],
            landmarks468=train["landmarks468"][pick][None],
            parsing=train["parsing"][pick][None],
        )
        subset = sorted(rng.choice(config.dims.num_blendshapes, size=k_grad, replace=False).tolist())
        terms = joint(batch, subset, False)
        total = losses.total_loss(terms, config.loss, config.ablation, regularize=True)
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(params, config.optim.grad_clip_norm)
        optimizer.step()
        step += 1
        value = float(total.detach())
        ema = value if ema is None else EMA_DECAY * ema + (1 - EMA_DECAY) * value
        if ema < best_ema * (1 - options.min_improvement):
            best_ema, since_best = ema, 0
            best_state = snapshot()
        else:
            since_best += 1
        budget = max(options.max_seconds - EXPORT_RESERVE_S, 1e-6)
        fraction = 0.08 + 0.77 * min(
            max(step / options.max_steps, (time.monotonic() - started) / budget), 1.0
        )
        progress(fraction, f"step {step} loss {value:.4f} (smoothed {ema:.4f})")
        if since_best >= options.patience:
            stopped = "early stopping"
            break
    with torch.no_grad():
        for p, best in zip(params, best_state, strict=True):
            p.copy_(best)
    return step, stopped


def _frozen_joint(
    config: Any, template: Any, modelnet: Any, tracknet: Any, train: dict[str, Any], held: dict[str, Any]
) -> tuple[Any, FrozenBody]:
    """The training's JointModel over the nets in eval mode (frozen BatchNorm statistics, exact
    for ONNX-loaded folded BatchNorms) with their bodies cached, and the person's landmark lift
    fixed when the nets use it."""
    import torch

    from ..train.compose import FaceModelTensors, JointModel

    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    joint = JointModel(modelnet, tracknet, face, config.ablation, config.loss)
    modelnet.eval()
    tracknet.eval()
    body = FrozenBody(modelnet, tracknet, train["images"], torch.cat([train["images"], held["images"]]))
    if face.lift is not None and config.ablation.shape_corrections:
        joint.fixed_lift = person_lift(joint, body, train)
    return joint, body


def _caveats(start: str, scored_on_training: bool) -> list[str]:
    """What the report's figures do not say on their own."""
    notes = []
    if scored_on_training:
        notes.append("no frame outside the selection: the errors are measured on the training frames")
    if "FRESHLY INITIALISED" in start or "UNTRAINED" in start:
        notes.append(f"started from {start}: the gain is over untrained nets, not over shipped weights")
    return notes


def finetune(
    workdir: str | Path,
    out_dir: str | Path,
    frames: Sequence[int] | None = None,
    options: FinetuneOptions | None = None,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
) -> FinetuneResult:
    """Fine-tune on the selected frames of ``workdir``; write persona, ONNX and report to ``out_dir``.

    Args:
        workdir: analysis work directory.
        out_dir: output folder (created).
        frames: source frames to train on (None: the analysis's selection).
        options: :class:`FinetuneOptions`.
        progress, cancel: as every long job; cancelling leaves ``out_dir`` as it was.
    """
    import torch

    from ..video import load_analysis
    from .feedforward import personalize as run_personalize
    from .feedforward import usable_positions

    options = options or FinetuneOptions()
    progress = progress or null_progress
    check_cancel(cancel)
    started = time.monotonic()
    deadline = started + options.max_seconds - EXPORT_RESERVE_S
    torch.set_num_threads(max(1, options.threads))
    torch.manual_seed(options.seed)
    out_dir = Path(out_dir)
    analysis = load_analysis(workdir)
    train_pos, held_pos = _split(analysis, usable_positions(analysis, frames), options.holdout_frames)
    from ..template import load as load_template

    template = load_template()
    progress(0.02, "loading the nets")
    config, modelnet, tracknet, start = _build(options, template)
    # Eq. 5 at TrackNet's pose: the parsing targets come from FaceMesh's landmarks, and at a pose
    # refitted to them eq. 5 hands FaceMesh's parsing error to the shapes (the sample's fine-tuned
    # neutral 2.058 mm vs 2.323 mm at the refitted pose; docs/training.md).
    config = replace(config, loss=replace(config.loss, **EQ5_AT_TRACKNET_POSE))
    base_steps = _base_steps(options)
    LOG.info("fine-tuning from %s", start)
    train = frame_targets(analysis, train_pos, config.dims.image_px)
    held = frame_targets(analysis, held_pos, config.dims.image_px)
    held_index = np.arange(len(train_pos), len(train_pos) + len(held_pos))
    progress(0.05, "caching the frozen layers")
    joint, body = _frozen_joint(config, template, modelnet, tracknet, train, held)
    before = evaluate(joint, body, held, held_index)
    progress(0.08, f"held-out NME {before['landmark_nme']:.4f} before fine-tuning")
    step, stopped = _optimise(joint, body, train, config, options, (started, deadline), progress, cancel)
    after = evaluate(joint, body, held, held_index)
    body.restore()
    check_cancel(cancel)
    progress(0.88, f"held-out NME {after['landmark_nme']:.4f} after {step} steps; exporting")
    result = write_outputs(
        out_dir,
        workdir,
        analysis,
        train_pos,
        held_pos,
        modelnet,
        tracknet,
        config,
        template,
        run_personalize,
        cancel,
        record={
            "finetuned_steps": step,
            "base_steps": base_steps,
            "start": start,
            "before": before,
            "after": after,
        },
    )
    result = replace(
        result,
        steps=step,
        seconds=time.monotonic() - started,
        stopped=stopped,
        start=start,
        before=before,
        after=after,
        notes=_caveats(start, np.array_equal(train_pos, held_pos)),
    )
    write_report(result)
    progress(1.0, f"done: {result.persona_path}")
    return result
