"""``facepersona bench train-step``: training step time per Table 1 row, in float32 and with bf16 autocast (torch, CPU).

One forward + backward + gradient clip + Adam step of the joint model on the shipped configuration's batch
(``OptimConfig.identities_per_step`` corpus identities), timed after a warm-up step; the corpus
sample is drawn outside the timer (its time is printed on its own).  bf16 is timed as requested
even where training would refuse it (``ml_backend.train.precision``), so the table shows what
the refusal saves; the CPU's native bf16 support is printed above it.

Usage: ``facepersona bench train-step [--rows A_prior D_parsing] [--steps 5] [--threads 2]``
"""

from __future__ import annotations

import argparse
import statistics
import time

BENCH_SEED = 1
"""Corpus seed of the timed batches (any seed: only the time is read)."""


def time_steps(row: str, bf16: bool, steps: int) -> tuple[float, float]:
    """(median step s, median sample s) of ``steps`` timed steps of ``row``."""
    import torch

    from ..nets.config import ABLATION_ROWS, TrainingConfig
    from ..template import load
    from ..train import losses
    from ..train.compose import FaceModelTensors, JointModel
    from ..train.corpus import SyntheticCorpus, collate
    from ..train.loop import build_nets

    template, config = load(), TrainingConfig()
    torch.manual_seed(0)
    modelnet, tracknet = build_nets(config, template)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    ablation = ABLATION_ROWS[row]
    joint = JointModel(modelnet, tracknet, face, ablation, config.loss)
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=BENCH_SEED)
    optimizer = torch.optim.Adam(joint.parameters(), lr=config.optim.stage1_lr)
    per_step = config.optim.identities_per_step
    step_s, sample_s = [], []
    for step in range(steps + 1):
        started = time.perf_counter()
        batch = collate([corpus[step * per_step + j] for j in range(per_step)], torch.device("cpu"))
        drawn = time.perf_counter()
        terms = joint(batch, list(range(config.optim.gradient_loss_blendshapes)), bf16)
        total = losses.total_loss(terms, config.loss, ablation, regularize=True)
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(joint.parameters(), config.optim.grad_clip_norm)
        optimizer.step()
        if step:  # the first step pays for lazy initialisation
            step_s.append(time.perf_counter() - drawn)
            sample_s.append(drawn - started)
    return statistics.median(step_s), statistics.median(sample_s)


DESCRIPTION = "Training step time per Table 1 row, in float32 and with bf16 autocast (torch, CPU)."


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    parser.add_argument("--rows", nargs="+", default=["A_prior", "D_parsing"], help="Table 1 rows to time")
    parser.add_argument("--steps", type=int, default=5, help="timed steps per row (default 5)")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")


def command(args: argparse.Namespace) -> int:
    import torch

    from ..train.precision import native_bf16

    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, "
        f"native bf16: {native_bf16(torch.device('cpu'))}, {args.threads} threads, "
        f"median of {args.steps} steps"
    )
    print(f"{'row':<14} {'float32 s':>10} {'bf16 s':>8} {'bf16 / fp32':>12} {'sample s':>9}")
    for row in args.rows:
        fp32, sample = time_steps(row, False, args.steps)
        bf16, _ = time_steps(row, True, args.steps)
        print(f"{row:<14} {fp32:>10.3f} {bf16:>8.3f} {bf16 / fp32:>12.2f} {sample:>9.3f}")
    return 0
