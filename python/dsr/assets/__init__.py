"""The shipped checkpoints (``dsr/assets/``): the prior and the per-task policies that ``dsr demo`` runs, and the
manifest that says how each was made.

``manifest.json`` (format ``dsr-assets``, version 1)::

    {"format": "dsr-assets", "version": 1, "total_bytes": ..., "files": [
       {"file": "prior_mmfp.pt", "kind": "prior", "task": null, "method": "mmfp", "profile": "cpu", "seed": 0,
        "git_commit": "d212a6d...", "command": "dsr prior train --data ... --methods mmfp", "sha256": "...",
        "size": 1234567, "source": "runs/retrain/prior/mmfp/checkpoint.pt"},
       {"file": "teacher_bowl.pt", "kind": "teacher", "task": "bowl", "method": "task_residual", ...},
       {"file": "student_bowl.pt", "kind": "student", "task": "bowl", ...},
       {"file": "baseline_bowl_joint_absolute.pt", "kind": "baseline", "task": "bowl", "method": "joint_absolute", ...}]}

``kind`` is ``prior`` (task null: one prior serves every task), ``teacher``, ``student`` or ``baseline`` (a
teacher of another action representation, trained with the shipped teacher's profile and budget: the rows of
Table 2 that ``dsr reproduce --assets`` evaluates; ``dsr demo`` does not run them). Every file is checked
against its sha256 before use; a missing or corrupt file raises ``AssetError`` naming the file and how to
recreate it (``dsr demo --retrain``). The assets folder is the package's own, or ``$DSR_ASSETS_DIR``, or the
``root`` argument.

Shipping (``ship_checkpoints``, also ``scripts/ship_checkpoints.py``) strips what inference does not need: a prior
keeps what ``dsr.prior.api.Prior.load`` and ``dsr prior fidelity`` read (format, config, normalizer, text
embeddings, weights in float16, task names and rates, the training demonstrations' fingerprint, o0 range and split); a
policy drops the optimizer, the critic and the training state, keeping what
``dsr.evaluation.harness.evaluate``/``load_policy`` read (``actor_state_dict``, ``dsr_config``, ``dsr_ablation``).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import subprocess
from dataclasses import asdict, dataclass, field
from pathlib import Path

__all__ = ["AssetError", "AssetEntry", "Manifest", "assets_dir", "load_manifest", "find", "verify", "sha256_file",
           "strip_checkpoint", "ship_checkpoints", "default_file_name", "write_manifest", "git_commit", "KINDS",
           "MAX_TOTAL_BYTES", "HOW_TO_CREATE"]

FORMAT = "dsr-assets"
VERSION = 1
KINDS = ("prior", "teacher", "student", "baseline")
MAX_TOTAL_BYTES = 50 * 1024 * 1024
HOW_TO_CREATE = ("create them with `dsr demo --retrain` (trains the prior and the teachers with the cpu profile "
                 "and ships them here), or ship existing run checkpoints with `python scripts/ship_checkpoints.py`")
_PACKAGE_DIR = Path(__file__).resolve().parent

#: checkpoint keys a shipped policy drops: optimizer and critic state, rsl-rl's RND and logging extras
_POLICY_DROP = ("optimizer", "critic", "rnd", "infos", "train_state", "rng")
#: the keys a shipped prior keeps (dsr.prior.checkpoint.load_checkpoint + Prior.__init__)
_PRIOR_KEEP = ("format", "version", "method", "config", "normalizer", "texts", "model", "task_fps", "task_names",
               "complete", "demo_fingerprint", "o0_range", "split")


class AssetError(FileNotFoundError):
    """A shipped file is missing, corrupt or not in the manifest; the message names it and says how to fix it."""


@dataclass
class AssetEntry:
    file: str
    kind: str
    task: str | None = None
    method: str = ""
    profile: str = ""
    seed: int = 0
    git_commit: str = ""
    command: str = ""
    sha256: str = ""
    size: int = 0
    source: str = ""

    def check(self, where: str) -> "AssetEntry":
        if self.kind not in KINDS:
            raise AssetError(f"{where}: kind: expected one of {list(KINDS)}, got {self.kind!r}")
        if not self.file or "/" in self.file or self.file.startswith("."):
            raise AssetError(f"{where}: file: expected a plain file name, got {self.file!r}")
        if self.kind != "prior" and not self.task:
            raise AssetError(f"{where}: task: a {self.kind} entry needs its task")
        if self.kind == "baseline" and not self.method:
            raise AssetError(f"{where}: method: a baseline entry needs its action representation")
        return self


@dataclass
class Manifest:
    root: Path
    files: list = field(default_factory=list)  #: list of AssetEntry

    def entries(self, kind: str | None = None, task: str | None = None) -> list:
        return [e for e in self.files if (kind is None or e.kind == kind) and (task is None or e.task == task)]

    @property
    def total_bytes(self) -> int:
        return sum(e.size for e in self.files)


def assets_dir(root=None) -> Path:
    """The assets folder: ``root``, else ``$DSR_ASSETS_DIR``, else the package's ``dsr/assets``."""
    if root is not None:
        return Path(root)
    env = os.environ.get("DSR_ASSETS_DIR")
    return Path(env) if env else _PACKAGE_DIR


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_manifest(root=None) -> Manifest:
    """The manifest of the assets folder (not yet verifying the files: see ``verify``/``find``)."""
    root = assets_dir(root)
    path = root / "manifest.json"
    if not path.is_file():
        raise AssetError(f"no shipped checkpoints: {path} does not exist; {HOW_TO_CREATE}")
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise AssetError(f"{path}: unreadable manifest ({e}); {HOW_TO_CREATE}") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("version") != VERSION:
        raise AssetError(f"{path}: not a {FORMAT} v{VERSION} manifest")
    files = []
    names = set()
    for i, raw in enumerate(d.get("files", [])):
        where = f"{path}: files[{i}]"
        unknown = set(raw) - set(AssetEntry.__dataclass_fields__)
        if unknown:
            raise AssetError(f"{where}: unknown keys {sorted(unknown)}")
        try:
            e = AssetEntry(**raw).check(where)
        except TypeError as err:
            raise AssetError(f"{where}: {err}") from None
        if e.file in names:
            raise AssetError(f"{where}: file {e.file!r} listed twice")
        names.add(e.file)
        files.append(e)
    return Manifest(root, files)


def verify(entry: AssetEntry, root) -> Path:
    """The path of a manifest entry after checking it exists with the recorded size and sha256."""
    path = Path(root) / entry.file
    if not path.is_file():
        raise AssetError(f"shipped {entry.kind} checkpoint {path} is missing (listed in {Path(root) / 'manifest.json'}); "
                         f"{HOW_TO_CREATE}")
    size = path.stat().st_size
    if size != entry.size or sha256_file(path) != entry.sha256:
        raise AssetError(f"shipped {entry.kind} checkpoint {path} is corrupt: sha256/size do not match the manifest "
                         f"(expected {entry.sha256[:12]}..., {entry.size} bytes; found {size} bytes); {HOW_TO_CREATE}")
    return path


def find(kind: str, task: str | None = None, root=None, required: bool = True) -> Path | None:
    """The verified path of the shipped ``kind`` checkpoint (for ``task``; a prior has none), or None when the
    manifest has none and ``required`` is False."""
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {list(KINDS)}, got {kind!r}")
    m = load_manifest(root)
    found = m.entries(kind, None if kind == "prior" else task)
    if not found:
        if required:
            what = f"{kind} checkpoint" + (f" for task {task!r}" if task and kind != "prior" else "")
            raise AssetError(f"no shipped {what} in {m.root / 'manifest.json'}; {HOW_TO_CREATE}")
        return None
    return verify(found[0], m.root)


def git_commit(repo=None) -> str:
    """The commit of the checkout (with ``-dirty`` when it has changes), or '' outside a git checkout."""
    repo = Path(repo) if repo else _PACKAGE_DIR
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=60)
        if sha.returncode != 0:
            return ""
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, timeout=60)
        return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return ""


def strip_checkpoint(src, dst, kind: str) -> Path:
    """Writes ``src`` without what inference does not need to ``dst`` (atomically); checks the result loads."""
    import io

    import torch

    from dsr.io_utils import atomic_write_bytes

    if kind == "prior":
        from dsr.prior.checkpoint import load_checkpoint

        ck = load_checkpoint(src)
        if not ck.get("complete", False):
            raise ValueError(f"{src}: prior training is not complete; finish it before shipping")
        small = {k: ck[k] for k in _PRIOR_KEEP if k in ck}
        # float16 halves the file; loading copies the weights back into the float32 model (tested: the samples
        # move by far less than the prior's own error)
        small["model"] = {k: v.half() if v.is_floating_point() else v for k, v in ck["model"].items()}
        small["weights_dtype"] = "float16"
    elif kind in ("teacher", "student", "baseline"):
        ck = torch.load(src, map_location="cpu", weights_only=False)
        if not isinstance(ck, dict) or "dsr_config" not in ck:
            raise ValueError(f"{src}: not a dsr policy checkpoint (no 'dsr_config')")
        small = {k: v for k, v in ck.items() if not any(d in k for d in _POLICY_DROP)}
        small["dsr_shipped_from"] = {}
        for key in ("dsr_config", "teacher_dsr_config"):
            if isinstance(small.get(key), dict):
                small[key], local = _without_run_paths(small[key])
                small["dsr_shipped_from"].update({f"{key}.{k}": v for k, v in local.items()})
    else:
        raise ValueError(f"kind: expected one of {list(KINDS)}, got {kind!r}")
    buf = io.BytesIO()
    torch.save(small, buf)
    out = atomic_write_bytes(dst, buf.getvalue())
    if kind == "prior":
        from dsr.prior.api import Prior

        Prior.load(out)  # the shipped file must load as it will be used
    return out


def default_file_name(kind: str, task: str | None, method: str | None) -> str:
    """``prior_<method>.pt``, ``<kind>_<task>.pt``, or ``baseline_<task>_<method>.pt`` (one per representation)."""
    if kind == "prior":
        return f"prior_{method or 'mmfp'}.pt"
    return f"baseline_{task}_{method}.pt" if kind == "baseline" else f"{kind}_{task}.pt"


def _without_run_paths(cfg: dict) -> tuple[dict, dict]:
    """An RlConfig mapping without the paths that only exist on the training machine: ``init_checkpoint`` (the
    start of a fine-tune; a config that names a missing one is refused) and ``references.data`` (the training
    references; without it, source data means the scripted demonstrations). Returns (config, {key: old value})."""
    cfg = {**cfg, "references": dict(cfg.get("references") or {})}
    local = {}
    if cfg.get("init_checkpoint"):
        local["init_checkpoint"] = cfg["init_checkpoint"]
        cfg["init_checkpoint"] = ""
    if cfg["references"].get("data"):
        local["references.data"] = cfg["references"]["data"]
        cfg["references"]["data"] = ""
    return cfg, local


def write_manifest(root, entries: list) -> Path:
    from dsr.io_utils import atomic_write_text

    d = {"format": FORMAT, "version": VERSION, "total_bytes": sum(e.size for e in entries),
         "files": [asdict(e) for e in entries]}
    return atomic_write_text(Path(root) / "manifest.json", json.dumps(d, indent=1) + "\n")


def ship_checkpoints(specs: list, root=None, max_total_bytes: int = MAX_TOTAL_BYTES, replace: bool = False,
                     log=print) -> Manifest:
    """Strips and copies run checkpoints into the assets folder and records them in its manifest.

    ``specs``: dicts with ``source`` (a checkpoint file), ``kind`` and the AssetEntry fields to record (``task``,
    ``method``, ``profile``, ``seed``, ``command``; ``git_commit`` defaults to this checkout's, ``file`` to
    ``default_file_name``). Entries of the existing manifest for other files are kept
    unless ``replace``. Raises ValueError (and leaves the manifest as it was) when the shipped files would
    exceed ``max_total_bytes``.
    """
    root = assets_dir(root)
    root.mkdir(parents=True, exist_ok=True)
    old = []
    if not replace and (root / "manifest.json").is_file():
        old = load_manifest(root).files
    from dsr.io_utils import atomic_path

    new = []
    commit = git_commit()
    # every file is staged beside its target and renamed only when all of them passed their checks and the size
    # limit: a failure on any spec leaves the shipped files and the manifest as they were, and no staged file
    with contextlib.ExitStack() as staged:
        for s in specs:
            s = dict(s)
            kind, src = s.pop("kind"), Path(s.pop("source"))
            if not src.is_file():
                raise FileNotFoundError(f"ship: {src}: no such checkpoint")
            name = s.pop("file", None) or default_file_name(kind, s.get("task"), s.get("method"))
            tmp = staged.enter_context(atomic_path(root / name))
            strip_checkpoint(src, tmp, kind)
            new.append(AssetEntry(file=name, kind=kind, source=str(src), git_commit=s.pop("git_commit", None) or commit,
                                  sha256=sha256_file(tmp), size=tmp.stat().st_size, **s).check(f"ship {src}"))
        names = {e.file for e in new}
        entries = [e for e in old if e.file not in names] + new
        total = sum(e.size for e in entries)
        if total > max_total_bytes:
            raise ValueError(f"ship: the shipped files would total {total / 2**20:.1f} MB, over the "
                             f"{max_total_bytes / 2**20:.0f} MB limit ({', '.join(f'{e.file} {e.size / 2**20:.1f} MB' for e in entries)})")
    for e in new:
        log(f"shipped {e.kind:<8} {e.file:<24} {e.size / 2**20:6.2f} MB  <- {e.source}")
    write_manifest(root, entries)
    log(f"{root / 'manifest.json'}: {len(entries)} files, {total / 2**20:.2f} MB of {max_total_bytes / 2**20:.0f} MB")
    return Manifest(root, entries)
