"""``train-personalization``: self-supervised fine-tuning of ModelNet + TrackNet on one person (torch).

Starts from the shipped nets (ONNX weights loaded exactly by :mod:`.finetune_weights`, or a
training checkpoint), then minimises the training's own eq. 3 (``ml_backend.train.compose``
``JointModel`` + ``losses.total_loss``: photometric, image gradient, landmark, parsing,
Laplacian, blendshape gradient, regularisers) on the artist's selected frames, with the video
front end's real targets: the 468 FaceMesh landmarks (the template's first 468 vertices) and the
landmark-derived parsing maps.  Each step uses ``frames_per_step`` random frames of the
selection.  To fit a few minutes of a 2-core CPU, the bodies of both nets are frozen and their
activations cached once (``_FrozenBody``): the steps train TrackNet's fully connected layers,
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
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError, InputError, NoFaceError
from ..nets.config import EQ5_AT_TRACKNET_POSE
from ..progress import ProgressCallback, check_cancel, null_progress
from ..runtime.nets import MODELS_DIR, has_nets

LOG = logging.getLogger(__name__)

PERSONA_FILE = "persona.persona"
MODELS_SUBDIR = "models"
REPORT_FILE = "finetune_report.json"
EXPORT_RESERVE_S = 25.0
"""Seconds kept free of the budget for the evaluation, ONNX export and the persona."""
MIN_TRAIN_FRAMES = 2
"""Fewer selected frames than this cannot be told apart from the held-out ones."""
EMA_DECAY = 0.9
"""Smoothing of the loss curve used for early stopping and for picking the best state."""
EYE_CORNERS = (33, 263)


@dataclass(frozen=True)
class FinetuneOptions:
    """Budget and optimiser settings of one fine-tuning run."""

    max_seconds: float = 180.0
    """Wall-time budget, export included (the issue's target: 16 frames in 3 minutes on 2 cores)."""
    max_steps: int = 400
    frames_per_step: int = 2
    """Frames rendered per step: 2 halves the step time of the paper's N = 4 (a step costs
    1.5-5 s on 2 shared cores), and ModelNet's persona uses every selected frame anyway."""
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


@dataclass
class FinetuneResult:
    """What a run produced and measured (all errors on held-out frames)."""

    persona_path: Path
    models_dir: Path
    report_path: Path
    steps: int
    seconds: float
    stopped: str
    start: str
    before: dict[str, float] = field(default_factory=dict)
    after: dict[str, float] = field(default_factory=dict)
    train_frames: list[int] = field(default_factory=list)
    holdout_frames: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        for key in ("persona_path", "models_dir", "report_path"):
            data[key] = str(data[key])
        return data


def _person_lift(joint: Any, body: _FrozenBody, train: dict[str, Any]) -> Any:
    """(1, 3, U, U) FaceMesh-calibrated landmark lift of all training frames (what ``personalize``
    adds at run time); zero, with a warning, when the calibration cannot be read.  With the
    calibration, the training frames' landmark targets are debiased in place
    (``ml_backend.train.lift.debias_landmarks``); the held-out frames keep FaceMesh's own, so the
    reported NME stays comparable."""
    import torch

    from ..train.lift import debias_landmarks
    from .lift_calibration import load as load_calibration

    body.tracknet_bank.index = torch.arange(len(train["images"]))
    with torch.no_grad():
        track = joint.tracknet(train["images"])
    try:
        calibration = load_calibration()
    except FormatError as error:
        LOG.warning("landmark lift skipped: %s", error)
        size = joint.face.uv_size
        return torch.zeros(1, 3, size, size)
    lift = joint.face.lift(
        track.weights[None], track.euler_rad, track.translation_m, train["landmarks468"][None], calibration
    )
    train["landmarks468"] = debias_landmarks(
        joint.face.lift,
        track.weights,
        track.euler_rad,
        track.translation_m,
        train["landmarks468"],
        torch.from_numpy(calibration.at(len(train["images"]))[0]),
    )
    return lift


def _targets(analysis: Any, positions: np.ndarray, image_px: int) -> dict[str, Any]:
    import cv2
    import torch

    from ..model.regions import NUM_REGIONS
    from ..runtime.nets import prepare_images

    scale = image_px / analysis.crops.shape[1]
    images = prepare_images(np.asarray(analysis.crops[positions]), image_px)
    lm468 = np.asarray(analysis.crop_landmarks[positions], np.float32) * scale
    parsing = np.stack(
        [
            cv2.resize(np.asarray(analysis.parsing[p]), (image_px, image_px), interpolation=cv2.INTER_NEAREST)
            for p in positions
        ]
    )
    onehot = np.eye(NUM_REGIONS, dtype=np.float32)[parsing].transpose(0, 3, 1, 2)
    return {
        "images": torch.from_numpy(images),
        "landmarks468": torch.from_numpy(np.ascontiguousarray(lm468)),
        "parsing": torch.from_numpy(np.ascontiguousarray(onehot)),
    }


def _split(analysis: Any, train: np.ndarray, holdout: int) -> tuple[np.ndarray, np.ndarray]:
    rest = np.setdiff1d(np.flatnonzero(analysis.found), train)
    if rest.size == 0:
        return train, train
    picks = np.unique(np.round(np.linspace(0, rest.size - 1, min(holdout, rest.size))).astype(int))
    return train, rest[picks]


class _FrozenBody:
    """Freeze the nets' bodies and cache their activations, so a step trains only the last layers.

    Trainable: TrackNet's fully connected layers, ModelNet's two decoder heads (the 1 x 1 convs
    that emit every UV correction) and R_0^t.  Cached once: TrackNet's pooled ResNet features of
    every frame, and each decoder's last hidden map for the mean feature of the training
    frames.  While active, ``tracknet.encoder`` is a feature bank indexed by
    ``tracknet_bank.index`` and ModelNet ignores its input images (its persona is the training
    frames'); :meth:`restore` puts the real modules back for export.
    """

    def __init__(self, modelnet: Any, tracknet: Any, train_images: Any, all_images: Any) -> None:
        import torch
        from torch import nn

        from ..nets.modelnet import IMAGE_CENTER

        class Bank(nn.Module):
            def __init__(self, features: torch.Tensor) -> None:
                super().__init__()
                self.register_buffer("features", features)
                self.index: torch.Tensor | None = None

            def forward(self, images: torch.Tensor) -> torch.Tensor:
                assert self.index is not None and len(self.index) == images.shape[0]
                return self.features[self.index]

        class NoEncoder(nn.Module):
            def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
                return (images.new_zeros(images.shape[0], 1, 1, 1),)

        class CachedDecoder(nn.Module):
            def __init__(self, hidden: torch.Tensor, head: nn.Module) -> None:
                super().__init__()
                self.register_buffer("hidden", hidden)
                self.head = head

            def forward(self, features: tuple[torch.Tensor, ...]) -> torch.Tensor:
                return self.head(self.hidden)

        self.modelnet, self.tracknet = modelnet, tracknet
        self.saved = (
            tracknet.encoder,
            modelnet.encoder,
            modelnet.decoder.shape_decoder,
            modelnet.decoder.albedo_decoder,
        )
        with torch.no_grad():
            pooled = torch.cat([tracknet.encoder(chunk - IMAGE_CENTER) for chunk in all_images.split(8)])
            features = tuple(f.mean(0, keepdim=True) for f in _encode(modelnet.encoder, train_images))
            hidden = []
            for decoder in (modelnet.decoder.shape_decoder, modelnet.decoder.albedo_decoder):
                head = decoder.head
                decoder.head = nn.Identity()
                try:
                    hidden.append(decoder(features))
                finally:
                    decoder.head = head
        self.tracknet_bank = Bank(pooled)
        tracknet.encoder = self.tracknet_bank
        modelnet.encoder = NoEncoder()
        modelnet.decoder.shape_decoder = CachedDecoder(hidden[0], self.saved[2].head)
        modelnet.decoder.albedo_decoder = CachedDecoder(hidden[1], self.saved[3].head)
        for p in [*modelnet.parameters(), *tracknet.parameters()]:
            p.requires_grad_(False)
        self.params = [
            *tracknet.fc.parameters(),
            *self.saved[2].head.parameters(),
            *self.saved[3].head.parameters(),
        ]
        self.params.append(modelnet.mean_albedo)
        for p in self.params:
            p.requires_grad_(True)

    def restore(self) -> None:
        """Put the real encoders and decoders back (their heads are the trained ones)."""
        self.tracknet.encoder, self.modelnet.encoder = self.saved[0], self.saved[1]
        self.modelnet.decoder.shape_decoder, self.modelnet.decoder.albedo_decoder = (
            self.saved[2],
            self.saved[3],
        )


def _encode(encoder: Any, images: Any) -> tuple[Any, ...]:
    """ModelNet encoder over (F, 3, P, P) in chunks, summed per level then averaged later."""
    import torch

    parts = [encoder(chunk) for chunk in images.split(8)]
    return tuple(torch.cat([p[level] for p in parts]) for level in range(len(parts[0])))


def evaluate(joint: Any, body: _FrozenBody, held: dict[str, Any], held_index: np.ndarray) -> dict[str, float]:
    """Held-out landmark NME (468 points, per inter-ocular distance) and photometric l2,1 error.

    ModelNet's corrections come from the training frames (cached in ``body``), TrackNet runs on
    each held-out frame; the persona is rendered by the training renderer (``JointModel``).
    """
    import torch

    from ..train import losses

    body.tracknet_bank.index = torch.as_tensor(held_index)
    with torch.no_grad():
        rec = joint.reconstruct(held["images"][None])
        photometric = float(losses.photometric_l21(rec.render.image, held["images"], rec.render.mask))
        predicted = rec.render.landmarks468.numpy()
    target = held["landmarks468"].numpy()
    iod = np.linalg.norm(target[:, EYE_CORNERS[0]] - target[:, EYE_CORNERS[1]], axis=1)
    nme = np.linalg.norm(predicted - target, axis=2).mean(1) / np.maximum(iod, 1e-6)
    return {"landmark_nme": float(nme.mean()), "photometric_l21": photometric}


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
        from ..runtime.nets import read_info

        steps = read_info(options.models_dir).training.get("steps", 0)
        return int(steps) if isinstance(steps, int | float) else 0
    return 0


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

    from ..train import losses
    from ..train.compose import FaceModelTensors, JointModel
    from ..train.corpus import Batch
    from ..video import load_analysis
    from .feedforward import personalize as run_personalize
    from .feedforward import usable_positions

    options = options or FinetuneOptions()
    progress = progress or null_progress
    check_cancel(cancel)
    started = time.monotonic()
    deadline = started + options.max_seconds - EXPORT_RESERVE_S
    torch.set_num_threads(max(1, options.threads))
    rng = np.random.default_rng(options.seed)
    torch.manual_seed(options.seed)
    out_dir = Path(out_dir)
    analysis = load_analysis(workdir)
    train_pos = usable_positions(analysis, frames)
    if train_pos.size < MIN_TRAIN_FRAMES:
        raise NoFaceError(
            f"fine-tuning needs at least {MIN_TRAIN_FRAMES} frames with a face, got {train_pos.size}; "
            "select more frames (`facepersona analyze --select 16`)"
        )
    train_pos, held_pos = _split(analysis, train_pos, options.holdout_frames)
    from ..template import load as load_template

    template = load_template()
    progress(0.02, "loading the nets")
    config, modelnet, tracknet, start = _build(options, template)
    # Eq. 5 at TrackNet's pose, whatever the nets trained with.  The training's default (the
    # refitted pose) keeps eq. 5's pose error out of the shapes when the targets are exact; here
    # the parsing targets are drawn from FaceMesh's landmarks, and at a pose refitted to those
    # (debiased) landmarks eq. 5 hands all of FaceMesh's remaining parsing error to the shapes.
    # Measured on the embedded sample with the shipped nets (bench engine, 60 s; docs/training.md): the
    # fine-tuned neutral 2.323 mm from the true face at the refitted pose, 2.058 mm at TrackNet's
    # (un-fine-tuned 2.073, template 2.232).
    config = replace(config, loss=replace(config.loss, **EQ5_AT_TRACKNET_POSE))
    base_steps = _base_steps(options)
    LOG.info("fine-tuning from %s", start)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    joint = JointModel(modelnet, tracknet, face, config.ablation, config.loss)
    train = _targets(analysis, train_pos, config.dims.image_px)
    held = _targets(analysis, held_pos, config.dims.image_px)
    n_train = len(train_pos)
    held_index = np.arange(n_train, n_train + len(held_pos))
    modelnet.eval()
    tracknet.eval()  # frozen BatchNorm statistics (and exact for ONNX-loaded folded BatchNorms)
    progress(0.05, "caching the frozen layers")
    body = _FrozenBody(modelnet, tracknet, train["images"], torch.cat([train["images"], held["images"]]))
    if face.lift is not None and config.ablation.shape_corrections:
        joint.fixed_lift = _person_lift(joint, body, train)
    before = evaluate(joint, body, held, held_index)
    progress(0.08, f"held-out NME {before['landmark_nme']:.4f} before fine-tuning")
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
    after = evaluate(joint, body, held, held_index)
    body.restore()
    check_cancel(cancel)
    progress(0.88, f"held-out NME {after['landmark_nme']:.4f} after {step} steps; exporting")
    result = _write(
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
    result.steps, result.seconds, result.stopped, result.start = (
        step,
        time.monotonic() - started,
        stopped,
        start,
    )
    result.before, result.after = before, after
    if np.array_equal(train_pos, held_pos):
        result.notes.append("no frame outside the selection: the errors are measured on the training frames")
    if "FRESHLY INITIALISED" in start or "UNTRAINED" in start:
        result.notes.append(
            f"started from {start}: the gain is over untrained nets, not over shipped weights"
        )
    _write_report(result)
    progress(1.0, f"done: {result.persona_path}")
    return result


def _write(
    out_dir: Path,
    workdir: str | Path,
    analysis: Any,
    train_pos: np.ndarray,
    held_pos: np.ndarray,
    modelnet: Any,
    tracknet: Any,
    config: Any,
    template: Any,
    run_personalize: Any,
    cancel: threading.Event | None,
    record: dict[str, Any],
) -> FinetuneResult:
    from ..formats import persona as persona_format
    from ..nets.export import export_models

    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".finetune-", dir=out_dir))
    try:
        models = staging / MODELS_SUBDIR
        base_steps = int(record.get("base_steps", 0))
        base = {"steps": base_steps + int(record["finetuned_steps"])}
        export_models(
            modelnet,
            tracknet,
            template.masks,
            config,
            models,
            template_id=template.template_id,
            blendshape_names=template.names,
            record={**base, **record},
        )
        train_frames = [int(f) for f in analysis.frame_indices[train_pos]]
        persona = run_personalize(workdir, frames=train_frames, models_dir=models)
        meta = dict(persona.metadata)
        meta["finetuned"] = record
        persona = persona_format.Persona(**{**_persona_fields(persona), "metadata": meta})
        persona_format.save(persona, staging / PERSONA_FILE)
        check_cancel(cancel)
        final_models = out_dir / MODELS_SUBDIR
        if final_models.exists():
            old = staging / "old-models"
            os.replace(final_models, old)
        os.replace(models, final_models)
        os.replace(staging / PERSONA_FILE, out_dir / PERSONA_FILE)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return FinetuneResult(
        persona_path=out_dir / PERSONA_FILE,
        models_dir=out_dir / MODELS_SUBDIR,
        report_path=out_dir / REPORT_FILE,
        steps=0,
        seconds=0.0,
        stopped="",
        start="",
        train_frames=[int(f) for f in analysis.frame_indices[train_pos]],
        holdout_frames=[int(f) for f in analysis.frame_indices[held_pos]],
    )


def _persona_fields(persona: Any) -> dict[str, Any]:
    names = (
        "template_id",
        "blendshape_names",
        "neutral",
        "blendshapes",
        "faces",
        "uv",
        "albedo",
        "albedo_dynamic",
        "masks",
        "vertex_part",
        "face_part",
    )
    return {name: getattr(persona, name) for name in names}


def _write_report(result: FinetuneResult) -> None:
    tmp = result.report_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result.to_json(), indent=2) + "\n")
    os.replace(tmp, result.report_path)
