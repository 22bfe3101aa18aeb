"""DistributedDataParallel: two torchrun processes (gloo, CPU) train a few steps and stay in sync.

Run as a script by torchrun (see ``test_two_processes_stay_in_sync``), this file is the worker.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def worker(out_dir: Path) -> None:
    """One rank: train the tiny configuration, then dump this rank's parameters and buffers."""
    from safetensors.torch import save_file
    from test_train import tiny_config

    from ml_backend.template import load
    from ml_backend.train import loop

    torch.set_num_threads(1)
    config = tiny_config(stage1=2, stage2=1)
    template = load()
    state, modelnet, tracknet = loop.run_training(
        config, template, out_dir / "run", device=torch.device("cpu")
    )
    rank = int(os.environ["RANK"])
    tensors = {f"modelnet.{k}": v.contiguous() for k, v in modelnet.state_dict().items()}
    tensors.update({f"tracknet.{k}": v.contiguous() for k, v in tracknet.state_dict().items()})
    save_file(tensors, str(out_dir / f"rank{rank}.safetensors"), metadata={"step": str(state.step)})


def test_two_processes_stay_in_sync(tmp_path: Path) -> None:
    from safetensors import safe_open
    from safetensors.torch import load_file

    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": f"{REPO / 'tests'}{os.pathsep}{REPO}"}
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        str(Path(__file__).resolve()),
        str(tmp_path),
    ]
    result = subprocess.run(command, capture_output=True, text=True, cwd=REPO, env=env, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    ranks = [load_file(str(tmp_path / f"rank{r}.safetensors")) for r in (0, 1)]
    with safe_open(str(tmp_path / "rank1.safetensors"), framework="pt") as handle:
        assert handle.metadata()["step"] == "3"
    assert ranks[0].keys() == ranks[1].keys()
    for key in ranks[0]:
        torch.testing.assert_close(ranks[0][key], ranks[1][key], rtol=0, atol=0, msg=key)
    # the ranks saw different samples, so equality comes from gradient averaging: the nets moved
    from test_train import tiny_config

    from ml_backend.template import load
    from ml_backend.train import loop

    fresh_modelnet, fresh_tracknet = loop.build_nets(tiny_config(), load())
    moved = [
        not torch.equal(ranks[0][f"tracknet.{k}"], v)
        for k, v in fresh_tracknet.state_dict().items()
        if v.is_floating_point()
    ]
    assert sum(moved) > len(moved) // 2
    assert (tmp_path / "run" / loop.CHECKPOINT_NAME).exists()  # rank 0 wrote the checkpoint
    del fresh_modelnet


if __name__ == "__main__":
    worker(Path(sys.argv[1]))
