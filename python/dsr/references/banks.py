"""Reference banks for RL: prior references generated once, batched, for initial object poses drawn uniformly
from the task's initial region (the reset distribution of the environment), in the ``dsr.prior.bank`` format
(``dsr rl bank``; read back by :class:`dsr.references.samplers.BankSampler`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["check_bank_task", "initial_o0", "generate_task_bank", "write_task_bank"]


def check_bank_task(path, task: str) -> Path:
    """``path`` as a Path, once it is a file holding a bank of ``task``: its recorded ``task_text`` (where it has
    one) is the task's text.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the bank was sampled for another task (naming both texts).
    """
    from dsr.data.io import _open_npz
    from dsr.tasks.registry import task_spec

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"bank: no such file {path} (expected a reference bank of `dsr rl bank --task {task}`)")
    with _open_npz(path) as z:
        text = str(z["task_text"]) if "task_text" in z.files else None
    want = task_spec(task).text
    if text is not None and text != want:
        raise ValueError(f"bank: {path} holds references for {text!r}, not for the task {task!r} ({want!r}); "
                         f"sample one with `dsr rl bank --task {task}`")
    return path


def initial_o0(task: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 9) initial object poses [position, rot6d] uniform in the task's initial region (configs/tasks)."""
    from dsr import kernels
    from dsr.tasks import load_task_config
    from dsr.tasks.initial import sample_initial_poses

    pos, quat = sample_initial_poses(load_task_config(task), rng, n)
    return np.concatenate([pos, kernels.matrix_to_rot6d(kernels.quat_to_matrix(quat))], axis=1)


def generate_task_bank(checkpoint, out, task: str, num: int, seed: int = 0, device: str = "cpu") -> Path:
    """A bank (dsr.prior.bank format) of ``num`` prior references for initial object poses drawn uniformly from
    the task's initial region, the reset distribution of the RL environment."""
    from dsr.prior.bank import generate_bank

    return generate_bank(checkpoint, out, num, task, seed=seed, device=device,
                         o0=initial_o0(task, np.random.default_rng(seed), num))


def write_task_bank(prior, out, task: str, num: int = 1024, seed: int = 0, device: str = "cpu", log=print) -> Path:
    """``dsr rl bank``: ``generate_task_bank`` from the prior checkpoint ``prior`` into ``out``, timed and logged
    in one line. Returns the bank's path."""
    import time

    t0 = time.perf_counter()
    path = generate_task_bank(prior, out, task, num, seed=seed, device=device)
    log(f"wrote {num} {task} references for initial poses in the task's region to {path} "
        f"({time.perf_counter() - t0:.1f} s)")
    return path
