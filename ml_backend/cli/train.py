"""``facepersona train``: two-stage training on the synthetic corpus, then the ONNX export.

torch is imported inside the verbs, so building the parser stays torch-free.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError
from ..formats.nets_info import MODELS_DIR
from ..nets.config import ABLATION_ROWS, TrainingConfig

if TYPE_CHECKING:
    import torch

DEFAULT_OUT = Path("out/train")


def configure(train: argparse.ArgumentParser) -> None:
    """The ``train`` verb's options."""
    train.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="checkpoint / log folder (resumes if present)"
    )
    train.add_argument("--models", type=Path, default=MODELS_DIR, help="where the ONNX files go")
    train.add_argument("--no-export", action="store_true", help="skip the ONNX export at the end")
    train.add_argument("--ablation", choices=sorted(ABLATION_ROWS), default="final", help="Table 1 row")
    train.add_argument("--stage1-steps", type=int, help="override OptimConfig.stage1_steps")
    train.add_argument("--stage2-steps", type=int, help="override OptimConfig.stage2_steps")
    train.add_argument("--identities-per-step", type=int, help="override OptimConfig.identities_per_step")
    train.add_argument("--seed", type=int, help="training corpus seed (default TrainingConfig.seed)")
    train.add_argument(
        "--time-budget-min", type=float, help="stop (with a checkpoint) after this many minutes"
    )
    train.add_argument("--threads", type=int, help="torch CPU threads")
    train.add_argument(
        "--device",
        default="cpu",
        help="where the nets and the differentiable renderer's shading run: cpu (default), cuda or "
        "cuda:N; the corpus and the z-buffer stay on the CPU",
    )
    train.add_argument(
        "--init-from",
        type=Path,
        metavar="CHECKPOINT",
        help="start from another run's nets (e.g. the shared TrackNet warm-up of the Table 1 rows), "
        "continuing its step count; ignored when --out already has a checkpoint",
    )
    train.add_argument(
        "--loss",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override one LossWeights field (repeatable), e.g. --loss parsing_to_identity=0",
    )
    train.add_argument(
        "--corpus",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override one CorpusConfig field (repeatable), e.g. --corpus parsing_target=crop_render",
    )
    train.add_argument("--no-bf16", action="store_true", help="disable bf16 autocast")
    train.add_argument("--progress-json", action="store_true", help="progress as JSON lines on stdout")


def config_from_args(args: argparse.Namespace) -> TrainingConfig:
    """The default :class:`TrainingConfig` with the command-line overrides applied."""
    config = TrainingConfig(ablation=ABLATION_ROWS[args.ablation])
    optim = config.optim
    overrides = {
        "stage1_steps": args.stage1_steps,
        "stage2_steps": args.stage2_steps,
        "identities_per_step": args.identities_per_step,
    }
    optim = dataclasses.replace(optim, **{k: v for k, v in overrides.items() if v is not None})
    if args.no_bf16:
        optim = dataclasses.replace(optim, bf16_autocast=False)
    config = dataclasses.replace(config, optim=optim)
    if args.seed is not None:
        config = dataclasses.replace(config, seed=args.seed)
    if args.loss:
        config = dataclasses.replace(config, loss=field_overrides(config.loss, args.loss, "--loss"))
    if args.corpus:
        config = dataclasses.replace(config, corpus=field_overrides(config.corpus, args.corpus, "--corpus"))
    return config


def field_overrides(value: Any, items: list[str], option: str) -> Any:
    """The frozen dataclass ``value`` with ``NAME=VALUE`` overrides of its bool, number or
    string fields (``--loss``, ``--corpus``); :class:`InputError` names a bad one."""
    kinds = {f.name: type(getattr(value, f.name)) for f in dataclasses.fields(value)}
    changes: dict[str, float | bool | str] = {}
    for item in items:
        name, _, raw = item.partition("=")
        if name not in kinds or kinds[name] not in (bool, int, float, str) or not raw:
            settable = sorted(k for k, kind in kinds.items() if kind in (bool, int, float, str))
            raise InputError(f"train {option}: expected NAME=VALUE with NAME one of {settable}, got {item!r}")
        if kinds[name] is bool:
            if raw.lower() not in ("true", "false", "1", "0"):
                raise InputError(f"train {option} {name}: expected true or false, got {raw!r}")
            changes[name] = raw.lower() in ("true", "1")
        elif kinds[name] is str:
            changes[name] = raw
        else:
            try:
                changes[name] = kinds[name](raw)
            except ValueError:
                raise InputError(f"train {option} {name}: expected a number, got {raw!r}") from None
    return dataclasses.replace(value, **changes)


def command(args: argparse.Namespace) -> int:
    import torch

    from ..progress import JsonLinesProgress, TerminalBar
    from ..template import load
    from ..train.loop import CHECKPOINT_NAME, setup_distributed, train

    if args.threads:
        torch.set_num_threads(args.threads)
    config = config_from_args(args)
    device = training_device(args.device)
    env = setup_distributed()
    progress = JsonLinesProgress() if args.progress_json else TerminalBar("train")
    template = load()
    budget = None if args.time_budget_min is None else args.time_budget_min * 60.0
    command = " ".join(shlex.quote(a) for a in ["facepersona", *sys.argv[1:]])
    state = train(
        config,
        template,
        args.out,
        device=device,
        progress=progress if env.main else None,
        time_budget_s=budget,
        command=command,
        init_from=args.init_from,
    )
    print(f"trained {state.step} steps in {state.elapsed_s / 60:.1f} min; losses {state.losses}")
    if env.main and not args.no_export:
        # A fresh process: torch's TorchScript ONNX exporter, run in the process that trained,
        # deduplicated distinct initializers into Identity nodes (caught by the parity check).
        export = [sys.executable, "-m", "ml_backend.cli", "export", str(args.out / CHECKPOINT_NAME)]
        subprocess.run([*export, "--models", str(args.models)], check=True)
    return 0


def training_device(name: str) -> torch.device:
    """The ``--device`` as a torch device; a clear error when it is not usable here."""
    import torch

    try:
        device = torch.device(name)
    except RuntimeError as error:
        raise InputError(
            f"train: --device {name!r} is not a device name ({error}); use cpu or cuda"
        ) from error
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(
            f"train: --device {name} asked for a GPU, but torch sees no CUDA device here; use --device cpu"
        )
    if device.type not in ("cpu", "cuda"):
        raise InputError(f"train: --device {name}: only cpu and cuda are supported")
    return device
