"""The device bundle's helper (scripts/device_bundle.sh builds a bundle with it, scripts/device_check.sh installs one):
the pinned versions, the wheels' stripping and repacking, the split into parts, the manifest and its verification.

A bundle is one archive (``dsr-device.tar.xz``: ``wheels/`` with every wheel the GPU node lacks, each stored
uncompressed so that xz compresses across them) cut into parts of at most ``part_bytes`` (``<archive>.part00``,
``.part01``, ...) and ``manifest.json``: the sha256 and size of every part and of the archive, the wheels (name,
version, sha256, what was stripped from them), the calls (which parts travel together), the project's git commit
and the sha256 of the C++ sources its compiled module was built from. docs/warp_backend.md, "Getting onto an
air-gapped GPU node".

Commands (``python scripts/device_bundle.py CMD ...``; standard library only, so that it runs on the node before
anything is installed):
- ``pins --pyproject P``: the bundle's ``name==version`` lines (pyproject's exact pins, else the installed version);
- ``strip WHEEL --out DIR [--drop GLOB ...] [--keep GLOB ...]``: WHEEL repacked uncompressed into DIR without the
  files matching a --drop glob (or, with --keep, without everything else), its RECORD rewritten;
- ``split ARCHIVE --part-bytes N``: the parts beside ARCHIVE;
- ``manifest ARCHIVE --wheels DIR --budget-bytes B --tree-bytes T --out M [--repo R]``: the manifest of a split archive;
- ``verify --manifest M --parts-dir D [--join OUT]``: checks every part (and with --join the reassembled archive,
  written to OUT) against the manifest; exit 0 when they match, 3 when parts are missing, 1 on a mismatch;
- ``tree-bytes --repo R``: the bytes of what a device call sends (tracked and untracked-not-ignored files);
- ``calls --manifest M --repo R``: each call's bytes with the working tree as it is now (the tree, the manifest and
  the call's parts); exit 1 when one is over 64 MiB (re-split: ``device_bundle.sh --resplit``).
"""
from __future__ import annotations

import argparse
import base64
import csv
import fnmatch
import hashlib
import io
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

FORMAT = "dsr-device-bundle"
FORMAT_VERSION = 1
CALL_BYTES = 64 * 1024 * 1024  #: what one call to the node carries: the working tree plus the carried paths
#: the packages the node lacks, the project's runtime needs and its extras: (name, where its version comes from):
#: "pyproject" (an exact pin there), or "installed" (the version in the environment the project is tested in)
BUNDLED = (
    ("mujoco", "pyproject"),
    ("mujoco-core", "installed"),  # mujoco's compiled core (cp312-specific), pinned by mujoco to its own version
    ("mujoco-warp", "pyproject"),
    ("warp-lang", "pyproject"),
    ("rsl-rl-lib", "pyproject"),
    ("tensordict", "installed"),  # rsl-rl-lib's
    ("pyvers", "installed"),  # tensordict's
    ("GitPython", "installed"),  # rsl-rl-lib's logger imports git
    ("gitdb", "installed"),  # GitPython's
    ("smmap", "installed"),  # gitdb's
)
#: the sources the compiled module dsr._core is built from: the node runs the working tree's Python with the
#: bundle's module, which is right only while these are unchanged
CORE_SOURCES = ("CMakeLists.txt", "cmake", "cpp", "python/dsr/robot/panda_allegro.json")


def sha256_file(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


# -- pins ---------------------------------------------------------------------------------------------------------
def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def pyproject_pins(pyproject) -> dict:
    """{canonical name: version} of the exact ``==`` pins in pyproject.toml's dependencies and optional
    dependencies."""
    import tomllib

    data = tomllib.loads(Path(pyproject).read_text())
    proj = data.get("project", {})
    reqs = list(proj.get("dependencies", []))
    for extra in proj.get("optional-dependencies", {}).values():
        reqs += list(extra)
    pins = {}
    for r in reqs:
        m = re.match(r"^\s*([A-Za-z0-9_.\-]+)\s*==\s*([A-Za-z0-9_.+\-!]+)\s*(;.*)?$", r)
        if m:
            pins[_canonical(m.group(1))] = m.group(2)
    return pins


def bundle_pins(pyproject, installed=None) -> list[tuple[str, str]]:
    """[(name, version)] of BUNDLED: the pyproject's pin, or the installed version (``installed``: a name ->
    version callable, default importlib.metadata.version). Raises ValueError naming a package without either."""
    if installed is None:
        from importlib.metadata import version as installed
    pins = pyproject_pins(pyproject)
    out = []
    for name, source in BUNDLED:
        if source == "pyproject":
            v = pins.get(_canonical(name))
            if v is None:
                raise ValueError(f"{name}: expected an exact pin (==) in {pyproject}")
        else:
            try:
                v = installed(name)
            except Exception:
                raise ValueError(f"{name}: not installed here, so its version is unknown; install the project's "
                                 "environment first (pip install -e '.[warp]')") from None
        out.append((name, v))
    return out


# -- wheels -------------------------------------------------------------------------------------------------------
def _record_line(name: str, data: bytes) -> list[str]:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return [name, f"sha256={digest}", str(len(data))]


def strip_wheel(wheel, out_dir, drop=(), keep=()) -> dict:
    """WHEEL repacked into ``out_dir`` (same file name) with every member stored uncompressed, without the members
    matching a ``drop`` glob, or (``keep`` given) without those matching no ``keep`` glob (the .dist-info is
    always kept); its RECORD lists what is left. Returns {file, removed (names), removed_bytes, bytes}."""
    wheel, out_dir = Path(wheel), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dst = out_dir / wheel.name
    removed, removed_bytes, rows = [], 0, []
    with zipfile.ZipFile(wheel) as src:
        infos = src.infolist()
        record = next((i.filename for i in infos if i.filename.endswith(".dist-info/RECORD")), None)
        if record is None:
            raise ValueError(f"{wheel}: no .dist-info/RECORD (not a wheel?)")
        dist_info = record.rsplit("/", 1)[0] + "/"

        def kept(name: str) -> bool:
            if name.startswith(dist_info):
                return True
            if keep and not any(fnmatch.fnmatch(name, g) for g in keep):
                return False
            return not any(fnmatch.fnmatch(name, g) for g in drop)

        with zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_STORED) as z:
            for info in infos:
                if info.filename == record:
                    continue
                if not kept(info.filename):
                    removed.append(info.filename)
                    removed_bytes += info.file_size
                    continue
                data = src.read(info)
                new = zipfile.ZipInfo(info.filename, date_time=(1980, 1, 1, 0, 0, 0))
                new.external_attr = info.external_attr
                new.compress_type = zipfile.ZIP_STORED
                z.writestr(new, data)
                if not info.is_dir():
                    rows.append(_record_line(info.filename, data))
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerows(rows + [[record, "", ""]])
            rec = zipfile.ZipInfo(record, date_time=(1980, 1, 1, 0, 0, 0))
            rec.external_attr = 0o644 << 16
            z.writestr(rec, buf.getvalue())
    return {"file": dst.name, "removed": removed, "removed_bytes": removed_bytes, "bytes": dst.stat().st_size}


def wheel_name_version(filename: str) -> tuple[str, str]:
    parts = Path(filename).name.split("-")
    return parts[0], parts[1]


# -- parts --------------------------------------------------------------------------------------------------------
def part_name(archive_name: str, i: int) -> str:
    return f"{archive_name}.part{i:02d}"


def split(archive, part_bytes: int, out_dir=None) -> list[Path]:
    """ARCHIVE cut into parts of at most ``part_bytes`` in ``out_dir`` (default: beside it); old parts of that
    name there are removed first."""
    archive = Path(archive)
    out_dir = Path(out_dir) if out_dir is not None else archive.parent
    if part_bytes < 1:
        raise ValueError(f"part_bytes: expected >= 1, got {part_bytes}")
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.glob(f"{archive.name}.part*"):
        old.unlink()
    parts = []
    with open(archive, "rb") as f:
        while block := f.read(part_bytes):
            p = out_dir / part_name(archive.name, len(parts))
            p.write_bytes(block)
            parts.append(p)
    return parts


def plan_calls(part_sizes: list[int], call_budget: int) -> list[list[int]]:
    """The parts (indices, in order) of each call: consecutive parts together while they fit ``call_budget``."""
    calls, cur, used = [], [], 0
    for i, s in enumerate(part_sizes):
        if s > call_budget:
            raise ValueError(f"part {i}: {s} bytes is over the call budget of {call_budget} bytes")
        if cur and used + s > call_budget:
            calls.append(cur)
            cur, used = [], 0
        cur.append(i)
        used += s
    if cur:
        calls.append(cur)
    return calls


def tree_bytes(repo) -> int:
    """The bytes a device call sends of the checkout: tracked and untracked-not-ignored files."""
    out = subprocess.run(["git", "-C", str(repo), "ls-files", "-z", "-co", "--exclude-standard"], check=True,
                         capture_output=True).stdout
    total = 0
    for name in out.split(b"\0"):
        p = Path(repo) / os.fsdecode(name)
        if name and p.is_file() and not p.is_symlink():
            total += p.stat().st_size
    return total


def sources_sha256(repo, paths=CORE_SOURCES) -> str:
    """One sha256 over the files under ``paths`` (relative names and contents, in sorted order)."""
    h = hashlib.sha256()
    repo = Path(repo)
    files = []
    for p in paths:
        q = repo / p
        files += [q] if q.is_file() else sorted(f for f in q.rglob("*") if f.is_file() and "__pycache__" not in f.parts)
    for f in sorted(files):
        h.update(str(f.relative_to(repo)).encode() + b"\0")
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def git_state(repo) -> dict:
    def git(*a):
        return subprocess.run(["git", "-C", str(repo), *a], capture_output=True, text=True).stdout.strip()

    return {"commit": git("rev-parse", "HEAD") or None, "dirty": bool(git("status", "--porcelain", "-uno"))}


def write_manifest(archive, wheels_dir, budget_bytes: int, tree: int, out, repo=None, extra=None,
                   parts_dir=None) -> dict:
    """The manifest of ``archive`` and its parts (``split`` into ``parts_dir``, default beside it), written to
    ``out``; returned."""
    archive = Path(archive)
    parts = sorted(Path(parts_dir or archive.parent).glob(f"{archive.name}.part*"))
    if not parts:
        raise ValueError(f"{archive}: no parts beside it (split first)")
    wheels = []
    strip_info = {}
    info_path = Path(wheels_dir) / "stripped.json"
    if info_path.is_file():
        strip_info = {d["file"]: d for d in json.loads(info_path.read_text())}
    for w in sorted(Path(wheels_dir).glob("*.whl")):
        name, version = wheel_name_version(w.name)
        s = strip_info.get(w.name, {})
        wheels.append({"file": w.name, "name": name, "version": version, "sha256": sha256_file(w),
                       "bytes": w.stat().st_size, "removed": s.get("removed_summary", []),
                       "removed_bytes": s.get("removed_bytes", 0)})
    sizes = [p.stat().st_size for p in parts]
    manifest = {
        "format": FORMAT, "version": FORMAT_VERSION,
        "archive": {"name": archive.name, "bytes": archive.stat().st_size, "sha256": sha256_file(archive)},
        "parts": [{"name": p.name, "bytes": s, "sha256": sha256_file(p)} for p, s in zip(parts, sizes)],
        "call_bytes": CALL_BYTES, "tree_bytes": tree, "part_budget_bytes": budget_bytes,
        "calls": [[parts[i].name for i in c] for c in plan_calls(sizes, budget_bytes)],
        "wheels": wheels,
        "python": "cp312",
    }
    if repo is not None:
        manifest["git"] = git_state(repo)
        manifest["core_sources_sha256"] = sources_sha256(repo)
    manifest.update(extra or {})
    Path(out).write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def call_sizes(manifest: dict, tree: int, manifest_bytes: int) -> list[dict]:
    """[{call, parts, bytes, fits}] of the manifest's calls with a working tree of ``tree`` bytes."""
    sizes = {p["name"]: p["bytes"] for p in manifest["parts"]}
    out = []
    for i, names in enumerate(manifest["calls"]):
        total = tree + manifest_bytes + sum(sizes[n] for n in names)
        out.append({"call": i + 1, "parts": names, "bytes": total, "fits": total <= CALL_BYTES})
    return out


def verify(manifest, parts_dir, join=None, carried=None) -> dict:
    """{ok, missing: [part names], bad: [part names], stale: [part names], archive_ok} of the parts in
    ``parts_dir`` against the manifest (a dict or a path); with ``join`` (a path), the parts are concatenated into
    it when all are there and good, and the archive's sha256 is checked (archive_ok). With ``carried`` (the part
    names this call brought), a mismatching part that was not carried is left over from another bundle: it is
    removed and counted as missing (``stale``), not as bad."""
    if not isinstance(manifest, dict):
        manifest = json.loads(Path(manifest).read_text())
    if manifest.get("format") != FORMAT:
        raise ValueError(f"manifest: expected format {FORMAT!r}, got {manifest.get('format')!r}")
    parts_dir = Path(parts_dir)
    missing, bad, stale = [], [], []
    for p in manifest["parts"]:
        f = parts_dir / p["name"]
        if not f.is_file():
            missing.append(p["name"])
        elif f.stat().st_size != p["bytes"] or sha256_file(f) != p["sha256"]:
            if carried is not None and p["name"] not in carried:
                f.unlink()
                stale.append(p["name"])
                missing.append(p["name"])
            else:
                bad.append(p["name"])
    out = {"ok": not missing and not bad, "missing": missing, "bad": bad, "stale": stale, "archive_ok": None}
    if join is not None and out["ok"]:
        h = hashlib.sha256()
        with open(join, "wb") as dst:
            for p in manifest["parts"]:
                with open(parts_dir / p["name"], "rb") as src:
                    while block := src.read(1 << 20):
                        h.update(block)
                        dst.write(block)
        out["archive_ok"] = h.hexdigest() == manifest["archive"]["sha256"]
        out["ok"] = out["archive_ok"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pins")
    p.add_argument("--pyproject", required=True)
    p = sub.add_parser("strip")
    p.add_argument("wheel")
    p.add_argument("--out", required=True)
    p.add_argument("--drop", nargs="*", default=[])
    p.add_argument("--keep", nargs="*", default=[])
    p = sub.add_parser("split")
    p.add_argument("archive")
    p.add_argument("--part-bytes", type=int, required=True)
    p.add_argument("--out", default=None, help="the parts' folder (default: beside the archive)")
    p = sub.add_parser("manifest")
    p.add_argument("archive")
    p.add_argument("--wheels", required=True)
    p.add_argument("--budget-bytes", type=int, required=True)
    p.add_argument("--tree-bytes", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--repo", default=None)
    p.add_argument("--extra", default=None, help="a JSON file merged into the manifest")
    p.add_argument("--parts-dir", default=None)
    p = sub.add_parser("verify")
    p.add_argument("--manifest", required=True)
    p.add_argument("--parts-dir", required=True)
    p.add_argument("--join", default=None)
    p.add_argument("--carried", nargs="*", default=None, help="the part names this call brought")
    p.add_argument("--json", default=None, help="write the result here too")
    p = sub.add_parser("tree-bytes")
    p.add_argument("--repo", required=True)
    p = sub.add_parser("calls")
    p.add_argument("--manifest", required=True)
    p.add_argument("--repo", required=True)
    p = sub.add_parser("sources-sha256")
    p.add_argument("--repo", required=True)
    a = ap.parse_args(argv)
    if a.cmd == "pins":
        for name, v in bundle_pins(a.pyproject):
            print(f"{name}=={v}")
    elif a.cmd == "strip":
        info = strip_wheel(a.wheel, a.out, drop=a.drop, keep=a.keep)
        # the stripped wheels' record (kept beside them, read by ``manifest``): the removed globs' file counts
        log = Path(a.out) / "stripped.json"
        rows = json.loads(log.read_text()) if log.is_file() else []
        rows = [r for r in rows if r["file"] != info["file"]]
        summary = sorted({"/".join(n.split("/")[:3]) for n in info["removed"]})
        rows.append({"file": info["file"], "removed_summary": summary, "removed_bytes": info["removed_bytes"]})
        log.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"{info['file']}: {info['bytes']} bytes stored, {len(info['removed'])} files "
              f"({info['removed_bytes']} bytes) removed")
    elif a.cmd == "split":
        for part in split(a.archive, a.part_bytes, a.out):
            print(part)
    elif a.cmd == "manifest":
        extra = json.loads(Path(a.extra).read_text()) if a.extra else None
        m = write_manifest(a.archive, a.wheels, a.budget_bytes, a.tree_bytes, a.out, repo=a.repo, extra=extra,
                           parts_dir=a.parts_dir)
        print(f"{a.out}: {len(m['parts'])} parts in {len(m['calls'])} calls, archive {m['archive']['bytes']} bytes")
    elif a.cmd == "verify":
        res = verify(a.manifest, a.parts_dir, join=a.join, carried=None if a.carried is None else set(a.carried))
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
        print(json.dumps(res))
        return 0 if res["ok"] else (3 if res["missing"] and not res["bad"] else 1)
    elif a.cmd == "tree-bytes":
        print(tree_bytes(a.repo))
    elif a.cmd == "calls":
        rows = call_sizes(json.loads(Path(a.manifest).read_text()), tree_bytes(a.repo), Path(a.manifest).stat().st_size)
        for r in rows:
            print(f"call {r['call']}: {r['bytes']} bytes of {CALL_BYTES} ({'fits' if r['fits'] else 'OVER'}): "
                  f"{' '.join(r['parts'])}")
        return 0 if all(r["fits"] for r in rows) else 1
    elif a.cmd == "sources-sha256":
        print(sources_sha256(a.repo))
    return 0


if __name__ == "__main__":
    sys.exit(main())
