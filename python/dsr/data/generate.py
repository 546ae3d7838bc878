"""The data stage's outputs on disk, as ``dsr data demos`` and ``dsr data augment`` write them (the command line
and the pipelines, ``dsr reproduce --train`` and ``dsr demo --retrain``, call these):

- ``write_demos(out)``: the SYNTHETIC scripted demonstrations, ``<out>/demos/<task>/demo_<i>.npz``;
- ``write_augmented(out)``: the object-centric augmentation of ``<out>/demos/<task>/*.npz`` into npz shards
  ``<out>/augmented/<task>_<k>.npz``, with ``norm_stats.npz`` and ``dataset.json`` (what
  ``dsr.prior.dataset.load_augmented`` reads).

Both take the data profile (``--profile``: a shipped name of configs/data/, default ``cpu``, or a YAML path with
demos:/augment: sections; dsr.data.config), apply the command line's overrides (``seed``, ``num_per_task``),
save the section they ran with as ``data_config.yaml`` next to their outputs, and log one line per result
through ``log``.
"""
from __future__ import annotations

import time
from pathlib import Path

__all__ = ["write_demos", "write_augmented", "MissingDemonstrations"]


class MissingDemonstrations(FileNotFoundError):
    """A task's demonstrations folder holds no .npz files (``write_augmented`` before ``write_demos``)."""


def write_demos(out="data", task: str = "all", seed: int | None = None, profile="cpu", log=print) -> Path:
    """Writes the profile's ``demos.num_per_task`` scripted demonstrations of ``task`` (or of every task, "all")
    to ``<out>/demos/<task>/``, seeded with ``seed`` (None: the profile's), and the resolved ``demos:`` section to
    ``<out>/demos/data_config.yaml``. Returns ``<out>/demos``."""
    from dataclasses import replace

    from dsr.data.config import DATA_CONFIG_FILE, load_config, save_data_config
    from dsr.data.demos import TASK_NAMES, make_task_demos
    from dsr.data.io import save_trajectory

    cfg = load_config(profile).demos
    seed = cfg.seed if seed is None else seed
    t0 = time.perf_counter()
    tasks = TASK_NAMES if task == "all" else (task,)
    for name in tasks:
        for i, tr in enumerate(make_task_demos(name, cfg.num_per_task, seed, cfg.yaw_range_deg, cfg.keypoint_noise_m)):
            save_trajectory(Path(out) / "demos" / name / f"demo_{i:02d}.npz", tr)
    save_data_config("demos", replace(cfg, seed=seed), Path(out) / "demos" / DATA_CONFIG_FILE, profile)
    log(f"wrote {cfg.num_per_task} synthetic demonstrations x {len(tasks)} tasks to {Path(out) / 'demos'} "
        f"in {time.perf_counter() - t0:.2f} s")
    return Path(out) / "demos"


def write_augmented(out="data", task: str = "all", seed: int | None = None, num_per_task: int | None = None,
                    profile="cpu", log=print) -> Path:
    """Augments the demonstrations in ``<out>/demos/<task>/`` (every task for "all") into ``<out>/augmented/``:
    ``num_per_task`` trajectories per task (None: the profile's ``augment.num_per_task``), seeded with ``seed``
    (None: the profile's), shards of an earlier, larger run of a task removed; the resolved ``augment:`` section
    goes to ``<out>/augmented/data_config.yaml``. Returns ``<out>/augmented``.

    Raises:
        MissingDemonstrations: a task has no demonstrations (the tasks before it are written).
    """
    from dataclasses import replace

    import numpy as np

    from dsr.data.augment import augment_demos
    from dsr.data.config import DATA_CONFIG_FILE, load_config, save_data_config
    from dsr.data.demos import TASK_NAMES
    from dsr.data.features import compute_norm_stats, to_features
    from dsr.data.io import load_trajectory, save_shard
    from dsr.io_utils import atomic_write_json
    from dsr.tasks.config import load_task_config
    from dsr.tasks.registry import task_spec

    cfg = load_config(profile).augment
    if num_per_task is not None:
        cfg.num_per_task = num_per_task
    seed = cfg.seed if seed is None else seed
    t0 = time.perf_counter()
    tasks = TASK_NAMES if task == "all" else (task,)
    root = Path(out) / "augmented"
    feats = []
    for name in tasks:
        files = sorted((Path(out) / "demos" / name).glob("*.npz"))
        if not files:
            raise MissingDemonstrations(f"no demonstrations in {Path(out) / 'demos' / name}; run `dsr data demos` "
                                        "first")
        demos = [load_trajectory(f) for f in files]
        target = load_task_config(name).target
        trajs, params = augment_demos(demos, cfg, seed=seed + 1000 * (task_spec(name).seed_stream + 1),
                                      target_region=(target.region_center, target.region_half))
        redrawn = sum(p["redraws"] > 0 for p in params)
        if redrawn:
            log(f"{name}: {redrawn} of {len(params)} draws redrawn to end inside the target region "
                f"(augment.goal_in_region; margin {cfg.goal_margin_m} m)")
        feats.append(np.stack([to_features(t) for t in trajs]))
        written = set()
        for s in range(0, len(trajs), cfg.shard_size):
            meta = {"task": name, "augmentation": cfg.to_dict(), "seed": seed, "demos": [str(f) for f in files],
                    "params": params[s:s + cfg.shard_size], "synthetic": True}
            path = root / f"{name}_{s // cfg.shard_size:03d}.npz"
            save_shard(path, trajs[s:s + cfg.shard_size], meta)
            written.add(path.name)
        # shards of an earlier, larger run would otherwise be read back as part of this one
        for stale in root.glob(f"{name}_[0-9][0-9][0-9].npz"):
            if stale.name not in written:
                stale.unlink()
    compute_norm_stats(np.concatenate(feats)).save(root / "norm_stats.npz")
    atomic_write_json(root / "dataset.json", {"tasks": list(tasks), "augmentation": cfg.to_dict(), "seed": seed,
                                              "synthetic": True, "norm_stats": "norm_stats.npz"})
    save_data_config("augment", replace(cfg, seed=seed), root / DATA_CONFIG_FILE, profile)
    log(f"wrote {cfg.num_per_task} augmented trajectories x {len(tasks)} tasks to {root} in "
        f"{time.perf_counter() - t0:.2f} s")
    return root
