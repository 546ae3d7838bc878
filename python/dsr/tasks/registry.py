"""The task registry: every task is a YAML file, found by scanning folders (docs/tasks.md, "The registry").

The folders: configs/tasks/ of this checkout, then each folder of the ``DSR_TASKS_DIR`` environment variable
(several separated by ``os.pathsep``, ``:`` on Linux), so that a task of one's own needs a YAML file (and its mesh)
but no code. A task's name is its file's stem (``mug.yaml`` is the task ``mug``); the same name in two files is
an error naming both. Each file is read and validated when the registry is built (at the first import of
dsr.tasks), and a bad file raises TaskConfigError naming the file and the key.

- ``TASKS``: name -> TaskConfig of every registered task, the benchmark's tasks first in their
  ``benchmark_index`` order, then the others by name (deterministic for a given set of files).
- ``TASK_NAMES``: the benchmark's tasks (those with a ``benchmark_index``: bottle, hammer, watering_can, book,
  bowl), what ``--task all`` and the default task lists of ``dsr demo``, ``dsr demo --retrain`` and the reports
  mean. A task without a benchmark index (the example ``mug``, a task of one's own) is registered, so every
  command that takes ``--task NAME`` runs it, but it is never part of ``all``.
- ``task_spec(name)``: a task's config; ``task_file(name)``: its YAML file; ``task_names()``: every registered
  name; ``reload()``: scan the folders again (after changing ``DSR_TASKS_DIR`` in a running process;
  ``TASK_NAMES`` as imported elsewhere keeps its value).
"""
from __future__ import annotations

import os
from pathlib import Path

from dsr.tasks.config import CONFIG_DIR, TaskConfig, TaskConfigError, read_task_file

__all__ = ["TASKS", "TASK_NAMES", "TASKS_DIR_ENV", "task_spec", "task_file", "task_names", "task_dirs", "scan",
           "reload"]

#: The environment variable naming extra folders of task YAML files.
TASKS_DIR_ENV = "DSR_TASKS_DIR"


def task_dirs() -> list[Path]:
    """The folders the registry scans: configs/tasks/, then those of ``DSR_TASKS_DIR`` (each must exist)."""
    dirs = [CONFIG_DIR]
    for entry in os.environ.get(TASKS_DIR_ENV, "").split(os.pathsep):
        if not entry.strip():
            continue
        d = Path(entry).expanduser()
        if not d.is_dir():
            raise TaskConfigError(f"{TASKS_DIR_ENV}: {entry!r}: expected a folder of task YAML files, "
                                  f"no such folder")
        dirs.append(d)
    return dirs


def scan(dirs) -> dict[str, TaskConfig]:
    """Every ``*.yaml`` of ``dirs`` read as a task (name: the file's stem), in registry order: the benchmark's
    tasks by benchmark_index, then the others by name."""
    found: dict[str, TaskConfig] = {}
    for d in dirs:
        for f in sorted(Path(d).glob("*.yaml")):
            if f.stem in found:
                raise TaskConfigError(f"{f}: task {f.stem!r} is already defined by {found[f.stem].path}")
            found[f.stem] = read_task_file(f)
    seen: dict[int, TaskConfig] = {}
    for cfg in found.values():
        if cfg.benchmark_index is None:
            continue
        if cfg.benchmark_index in seen:
            raise TaskConfigError(f"{cfg.path}: benchmark_index: {cfg.benchmark_index} is already the index of "
                                  f"{seen[cfg.benchmark_index].name!r} ({seen[cfg.benchmark_index].path})")
        seen[cfg.benchmark_index] = cfg
    order = sorted(found.values(), key=lambda c: (c.benchmark_index is None, c.benchmark_index or 0, c.name))
    return {c.name: c for c in order}


TASKS: dict[str, TaskConfig] = {}
TASK_NAMES: tuple[str, ...] = ()


def reload() -> dict[str, TaskConfig]:
    """Scan the folders again: ``TASKS`` is updated in place (so every module that imported it sees it),
    this module's ``TASK_NAMES`` rebound."""
    global TASK_NAMES
    tasks = scan(task_dirs())
    TASKS.clear()
    TASKS.update(tasks)
    TASK_NAMES = tuple(n for n, c in tasks.items() if c.benchmark_index is not None)
    return TASKS


def task_names() -> tuple[str, ...]:
    """Every registered task's name, in registry order (the benchmark's first)."""
    return tuple(TASKS)


def task_spec(name: str) -> TaskConfig:
    """The registered task ``name``'s config (as read when the registry was built)."""
    if name not in TASKS:
        raise TaskConfigError(f"task: unknown task {name!r}; known: {list(TASKS)} (a task is a YAML file in "
                              f"{CONFIG_DIR} or in a folder of {TASKS_DIR_ENV}; docs/tasks.md)")
    return TASKS[name]


def task_file(name: str) -> Path:
    """The YAML file of the registered task ``name``."""
    return Path(task_spec(name).path)


reload()
