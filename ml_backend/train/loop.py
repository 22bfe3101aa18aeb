"""Two-stage training of ModelNet + TrackNet (paper section 4), resumable, DDP-ready.

Stage 1 trains both nets jointly with eq. 3 (Adam, ``OptimConfig.stage1_lr``); stage 2
freezes TrackNet (weights and BatchNorm statistics) and fine-tunes ModelNet at
``stage2_lr`` without the regularization loss.  Every ``checkpoint_every`` steps (and at the
end, on cancel or when the time budget runs out) the run writes ``checkpoint.safetensors``,
appends to ``train_log.csv`` and redraws ``loss_curve.png``; a rerun with the same output
folder resumes from the checkpoint.

Scaling: launched by ``torchrun`` (``WORLD_SIZE`` > 1) each process joins a gloo process
group, wraps the joint model in DistributedDataParallel (gradients averaged, so parameters
stay identical on every rank) and draws its own samples: step s, rank r uses corpus indices
``(s * world + r) * B + j``.  BatchNorm statistics are averaged across ranks before every
checkpoint.  Rank 0 alone writes files.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from ..errors import FormatError, InputError
from ..nets.config import TrainingConfig
from ..nets.modelnet import ModelNet
from ..nets.tracknet import TrackNet
from ..progress import ProgressCallback, check_cancel, null_progress
from ..template import Template
from . import losses
from .checkpoint import RETRAIN_HINT, TrainState, load_checkpoint, read_metadata, save_checkpoint, warm_start
from .compose import FaceModelTensors, JointModel
from .corpus import SyntheticCorpus, collate
from .logs import CsvLog, plot_losses
from .precision import training_autocast

LOG = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.safetensors"
CSV_NAME = "train_log.csv"
PNG_NAME = "loss_curve.png"
RECORD_NAME = "training_record.json"
WARM_START_NAME = "warm_start.json"
"""Written once when a run starts from another run's nets (``init_from``); kept for the record."""
GRADIENT_SUBSET_SALT = 7
"""Mixed into the per-step seed that picks eq. 7's blendshape subset (independent of the corpus)."""


@dataclass(frozen=True)
class Distributed:
    """This process's place in the job: rank, world size (1 when not launched by torchrun)."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed() -> Distributed:
    """Join the gloo process group when launched by torchrun (``WORLD_SIZE`` > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Distributed()
    if not dist.is_initialized():
        dist.init_process_group("gloo")
    return Distributed(dist.get_rank(), dist.get_world_size())


def build_nets(config: TrainingConfig, template: Template) -> tuple[ModelNet, TrackNet]:
    """Fresh ModelNet (R_0^t from the template) and TrackNet, seeded by ``config.seed``."""
    torch.manual_seed(config.seed)
    albedo = torch.as_tensor(np.array(template.albedo), dtype=torch.float32)
    return ModelNet(config.dims, albedo), TrackNet(config.dims)


def load_joint_model(checkpoint: Path, template: Template) -> tuple[TrainingConfig, JointModel]:
    """A checkpoint's nets, in eval mode on the CPU, joined with ``template`` as its row's JointModel."""
    config, _ = read_metadata(checkpoint)
    modelnet, tracknet = build_nets(config, template)
    load_checkpoint(checkpoint, config, modelnet, tracknet, None)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    joint = JointModel(modelnet.eval(), tracknet.eval(), face, config.ablation, config.loss).eval()
    return config, joint


def _set_trainable(
    modelnet: ModelNet, tracknet: TrackNet, config: TrainingConfig, stage: int
) -> list[nn.Parameter]:
    """requires_grad per stage and ablation row; returns the parameters to optimize.

    Decoders of switched-off corrections (Table 1 rows A-B) and, in stage 2, all of TrackNet
    are frozen; frozen parts never reach DDP, so no unused-parameter search is needed.
    """
    ablation = config.ablation
    uses_encoder = ablation.shape_corrections or ablation.albedo_corrections
    parts = {
        modelnet.encoder: uses_encoder,
        modelnet.decoder.shape_decoder: ablation.shape_corrections,
        modelnet.decoder.albedo_decoder: ablation.albedo_corrections,
        tracknet: stage == 1,
    }
    for module, on in parts.items():
        module.requires_grad_(on)
    modelnet.mean_albedo.requires_grad_(True)
    tracknet.train(stage == 1)
    return [p for p in [*modelnet.parameters(), *tracknet.parameters()] if p.requires_grad]


def _optimizer(params: list[nn.Parameter], config: TrainingConfig, stage: int) -> torch.optim.Adam:
    lr = config.optim.stage1_lr if stage == 1 else config.optim.stage2_lr
    return torch.optim.Adam(params, lr=lr, betas=config.optim.adam_betas)


def _average_batchnorm(tracknet: TrackNet, env: Distributed) -> None:
    """Average BatchNorm running statistics over the ranks (DDP here does not broadcast buffers)."""
    if env.world <= 1:
        return
    for module in tracknet.modules():
        if isinstance(module, nn.BatchNorm2d):
            for stat in (module.running_mean, module.running_var):
                dist.all_reduce(stat)
                stat /= env.world


def _gradient_subset(config: TrainingConfig, step: int) -> list[int]:
    k = config.dims.num_blendshapes
    count = min(config.optim.gradient_loss_blendshapes, k)
    rng = np.random.default_rng([config.seed, GRADIENT_SUBSET_SALT, step])
    return sorted(rng.choice(k, size=count, replace=False).tolist())


def total_steps(config: TrainingConfig) -> int:
    """Stage 1 plus stage 2 steps."""
    return config.optim.stage1_steps + config.optim.stage2_steps


def train(config: TrainingConfig, template: Template, out_dir: Path, **kwargs: object) -> TrainState:
    """:func:`run_training`, returning only the final :class:`TrainState` (same arguments)."""
    return run_training(config, template, out_dir, **kwargs)[0]


def _start_state(
    config: TrainingConfig,
    template: Template,
    modelnet: ModelNet,
    tracknet: TrackNet,
    checkpoint: Path,
    init_from: Path | None,
    record_dir: Path | None,
) -> tuple[TrainState, list, torch.optim.Optimizer]:
    """Where a run starts: its checkpoint (resume), a warm start from another run's nets
    (recorded in ``record_dir``, rank 0 only), or step 0; with the trainable parameters and
    the optimizer of that stage."""
    state = TrainState(step=0, stage=1, template_id=template.template_id, elapsed_s=0.0, losses={})
    if checkpoint.exists():
        stage = int(read_metadata(checkpoint)[1].get("stage", 1))
        params = _set_trainable(modelnet, tracknet, config, stage)
        optimizer = _optimizer(params, config, stage)
        state = load_checkpoint(checkpoint, config, modelnet, tracknet, optimizer)
        LOG.info("resuming %s at step %d (stage %d)", checkpoint, state.step, state.stage)
        return state, params, optimizer
    if init_from is not None:
        source_config, source = warm_start(Path(init_from), config, modelnet, tracknet)
        if source.step >= config.optim.stage1_steps:
            raise InputError(
                f"warm start {init_from} is at step {source.step}, past this run's stage 1 "
                f"({config.optim.stage1_steps} steps); raise --stage1-steps above {source.step}"
            )
        state = replace(state, step=source.step, elapsed_s=source.elapsed_s)
        if record_dir is not None:
            record_dir.mkdir(parents=True, exist_ok=True)
            info = {
                "checkpoint": str(init_from),
                "step": source.step,
                "ablation": dataclasses.asdict(source_config.ablation),
                "elapsed_s": round(source.elapsed_s, 1),
            }
            (record_dir / WARM_START_NAME).write_text(json.dumps(info, indent=2) + "\n")
    params = _set_trainable(modelnet, tracknet, config, 1)
    return state, params, _optimizer(params, config, 1)


def _optimise(
    runner: Any,
    batch: Any,
    config: TrainingConfig,
    step: int,
    stage: int,
    params: list,
    optimizer: torch.optim.Optimizer,
    autocast: bool,
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """One optimizer step on ``batch``: the eq. 3 terms and their weighted total (eq. 8's
    regularisers in stage 1 only), clipped gradients."""
    terms = runner(batch, _gradient_subset(config, step), autocast)
    total = losses.total_loss(terms, config.loss, config.ablation, regularize=stage == 1)
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    torch.nn.utils.clip_grad_norm_(params, config.optim.grad_clip_norm)
    optimizer.step()
    return terms, total


def run_training(
    config: TrainingConfig,
    template: Template,
    out_dir: Path,
    *,
    device: torch.device,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
    time_budget_s: float | None = None,
    command: str = "",
    init_from: Path | None = None,
) -> tuple[TrainState, ModelNet, TrackNet]:
    """Train (or resume) into ``out_dir``; returns the final state and this process's nets.

    Args:
        config: the whole configuration (stored in the checkpoint; resuming needs the same).
        template: the prior.
        out_dir: checkpoint, CSV, PNG and ``training_record.json`` go here.
        device: where the nets run (the z-buffer always runs on the CPU).
        progress: ``(fraction, message)`` callback (rank 0 only).
        cancel: set it to stop after the current step (a checkpoint is written first).
        time_budget_s: stop (with a checkpoint) once this much training time has passed in
            this call; None = run to the end of stage 2.
        command: the command line, recorded in the training record.
        init_from: start a new run from this checkpoint's nets (fresh optimizer), continuing
            its step count, so its steps count towards this run's schedule and the corpus stream
            goes on where it stopped.  Table 1 rows share one TrackNet warm-up this way.  Ignored
            when ``out_dir`` already has a checkpoint (that run resumes).
    """
    if total_steps(config) < 1:
        raise InputError("training needs at least one step: raise stage1_steps or stage2_steps")
    env = setup_distributed()
    progress = progress or null_progress
    out_dir = Path(out_dir)
    checkpoint = out_dir / CHECKPOINT_NAME
    if checkpoint.exists() and read_metadata(checkpoint)[0] != config:
        raise FormatError(f"checkpoint {checkpoint} was written with another configuration; {RETRAIN_HINT}")
    modelnet, tracknet = build_nets(config, template)
    modelnet.to(device)
    tracknet.to(device)
    face = FaceModelTensors(template, config.dims, device)
    state, params, optimizer = _start_state(
        config, template, modelnet, tracknet, checkpoint, init_from, out_dir if env.main else None
    )
    log = CsvLog(out_dir / CSV_NAME, losses.LOSS_TERMS) if env.main else None
    if log is not None:
        log.truncate_after(state.step)
    joint = JointModel(modelnet, tracknet, face, config.ablation, config.loss)
    runner = _wrap(joint, env)
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=config.seed)
    n_total = total_steps(config)
    batch_size = config.optim.identities_per_step
    autocast = training_autocast(config.optim.bf16_autocast, device)
    started = time.monotonic()
    elapsed_before = state.elapsed_s

    def save(current: TrainState) -> None:
        _average_batchnorm(tracknet, env)
        if env.main:
            save_checkpoint(checkpoint, config, current, modelnet, tracknet, optimizer)
            plot_losses(out_dir / CSV_NAME, out_dir / PNG_NAME)

    step = first_step = state.step
    while step < n_total:
        stage = 1 if step < config.optim.stage1_steps else 2
        if stage != state.stage:
            params = _set_trainable(modelnet, tracknet, config, stage)
            optimizer = _optimizer(params, config, stage)
            runner = _wrap(joint, env)
            state = replace(state, stage=stage)
        first = (step * env.world + env.rank) * batch_size
        batch = collate([corpus[first + j] for j in range(batch_size)], device)
        terms, total = _optimise(runner, batch, config, step, stage, params, optimizer, autocast)
        step += 1
        elapsed = elapsed_before + time.monotonic() - started
        values = {name: float(value.detach()) for name, value in terms.items()}
        state = TrainState(
            step, stage, template.template_id, elapsed, {**values, "total": float(total.detach())}
        )
        if log is not None and (step % config.optim.log_every == 0 or step == n_total):
            log.append(step, stage, elapsed, float(total.detach()), values)
        if env.main:
            per_step = (time.monotonic() - started) / (step - first_step)
            loss = float(total.detach())
            progress(
                step / n_total,
                f"stage {stage} step {step}/{n_total} loss {loss:.4f} ETA {format_eta(per_step * (n_total - step))}",
            )
        out_of_time = time_budget_s is not None and time.monotonic() - started >= time_budget_s
        cancelled = cancel is not None and cancel.is_set()
        if step % config.optim.checkpoint_every == 0 or step == n_total or out_of_time or cancelled:
            save(state)
        check_cancel(cancel)
        if out_of_time:
            LOG.info("time budget of %.0f s reached at step %d", time_budget_s, step)
            break
    if env.main:
        write_record(out_dir, config, state, command, autocast)
    return state, modelnet, tracknet


def format_eta(seconds: float) -> str:
    """``1h02m`` / ``3m07s`` style remaining time (the bar's ETA also shows in plain-text logs)."""
    minutes, secs = divmod(max(int(seconds), 0), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"


def _wrap(joint: JointModel, env: Distributed) -> nn.Module:
    if env.world <= 1:
        return joint
    return DistributedDataParallel(joint, broadcast_buffers=False)


def write_record(
    out_dir: Path, config: TrainingConfig, state: TrainState, command: str, autocast: bool
) -> None:
    """``training_record.json``: command, seed, steps, duration, final losses and precision of the run."""
    record = {
        "command": command,
        "seed": config.seed,
        "steps": state.step,
        "stage1_steps": config.optim.stage1_steps,
        "stage2_steps": config.optim.stage2_steps,
        "finished": state.step >= total_steps(config),
        "stage": state.stage,
        "duration_s": round(state.elapsed_s, 1),
        "final_losses": {k: round(v, 6) for k, v in state.losses.items()},
        "template_id": state.template_id,
        "torch_threads": torch.get_num_threads(),
        "bf16_autocast": autocast,
    }
    warm = out_dir / WARM_START_NAME
    if warm.exists():
        record["warm_start"] = json.loads(warm.read_text())
    tmp = out_dir / (RECORD_NAME + ".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    os.replace(tmp, out_dir / RECORD_NAME)
