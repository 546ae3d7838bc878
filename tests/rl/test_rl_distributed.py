"""Teacher training under torchrun on the CPU: two gloo ranks train a tiny run, then resume it with the same
command. Rank 0 owns the run folder; every rank checks the saved config, trains with its own seed and resumes
from the same checkpoint."""
from __future__ import annotations

import os
import re
import subprocess
import sys

import torch

from dsr.rl.config import load_rl_config, rl_config_to_dict
from dsr.rl.train import run_checkpoints

_RANK_LINE = re.compile(r"^rank (\d+)/2 \(gloo, cpu\): seed (\d+), iterations (\d+) to (\d+)(?: from (\S+))?$",
                        re.MULTILINE)


def _torchrun_train(run, iterations: int, cwd) -> dict[int, tuple[int, int, str | None]]:
    """``dsr rl train --resume`` on 2 CPU ranks; returns {rank: (seed, first iteration, checkpoint resumed)}."""
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "dsr.cli", "rl", "train", "--task", "bowl", "--profile", "tiny", "--num-envs", "4",
           "--threads", "1", "--iterations", str(iterations), "--out", str(run), "--resume", "--no-progress"]
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "LOCAL_RANK", "WORLD_SIZE", "MASTER_ADDR",
                                                            "MASTER_PORT")}
    env["OMP_NUM_THREADS"] = "1"
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, f"torchrun exited {p.returncode}:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}"
    ranks = {int(m[1]): (int(m[2]), int(m[3]), m[5]) for m in _RANK_LINE.finditer(p.stdout)}
    assert sorted(ranks) == [0, 1], p.stdout
    assert all(int(m[4]) == iterations - 1 for m in _RANK_LINE.finditer(p.stdout))
    return ranks


def test_torchrun_two_cpu_ranks_train_and_resume(tmp_path):
    run = tmp_path / "run"
    first = _torchrun_train(run, 2, tmp_path)
    assert first == {0: (0, 0, None), 1: (1, 0, None)}  # the rank's seed offset; a fresh start
    assert [it for it, _ in run_checkpoints(run)] == [0, 1]
    kept = {p.name: p.read_bytes() for _, p in run_checkpoints(run)}

    resumed = _torchrun_train(run, 4, tmp_path)
    # every rank resumed from the saved iteration, with its own seed
    assert resumed == {0: (0, 2, "model_1.pt"), 1: (1, 2, "model_1.pt")}
    ckpts = run_checkpoints(run)
    assert [it for it, _ in ckpts] == [0, 1, 2, 3]
    assert {name: (run / name).read_bytes() for name in kept} == kept  # the first run's checkpoints untouched

    # one config, the run's: the base seed, not a rank's
    assert sorted(p.relative_to(run).as_posix() for p in run.rglob("config.yaml")) == ["config.yaml"]
    base = load_rl_config("tiny", task="bowl", num_envs=4, threads=1, iterations=4)
    assert rl_config_to_dict(load_rl_config(run / "config.yaml")) == rl_config_to_dict(base)
    last = torch.load(ckpts[-1][1], weights_only=False)
    assert last["iter"] == 3 and last["dsr_config"] == rl_config_to_dict(base)
    assert not [p.name for p in run.iterdir() if ".tmp" in p.name]

    # progress.csv (rank 0's): one row per iteration, the resumed rows continue the first run's step count
    rows = [r.split(",") for r in (run / "progress.csv").read_text().strip().splitlines()[1:]]
    assert [r[0] for r in rows] == ["0", "1", "2", "3"]
    steps = [int(r[1]) for r in rows]
    assert steps == [steps[0] * (i + 1) for i in range(4)] and steps[0] == 4 * base.num_steps_per_env
    assert len(list(run.glob("events.out.tfevents.*"))) == 2  # one TensorBoard writer per launch: rank 0's
