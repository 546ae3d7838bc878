"""The device check's parts that run here, without network: the bundle helper (scripts/device_bundle.py: pins,
wheel stripping, split, manifest, verification on a fake part set, the calls' plan), the report writer and the
training summary of benchmarks/device_check.py, and its ``--json`` run at N = 2 on Warp's CPU device (the probe's
NVRTC compile to PTX included; no training). scripts/device_check.sh --dry-run rehearses the whole check but
downloads, so it is not a test (docs/warp_backend.md, "The device check").

Compile time: the CPU run compiles MuJoCo Warp's and the float32 Warp kernel set's kernels on a cold kernel cache
(the suite's Warp tests compile the same ones); with them cached it takes ~10 s.
"""
from __future__ import annotations

import base64
import csv
import hashlib
import io
import json
import math
import sys
import zipfile

import numpy as np
import pytest

from tests.conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "scripts"))
sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
import device_bundle as db  # noqa: E402
import device_check as dc  # noqa: E402


def _fake_wheel(path, files: dict) -> None:
    dist = "pkg-1.0.dist-info"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        rows = []
        for name, data in files.items():
            z.writestr(name, data)
            rows.append(f"{name},sha256=x,{len(data)}")
        z.writestr(f"{dist}/METADATA", "Name: pkg\nVersion: 1.0\n")
        z.writestr(f"{dist}/RECORD", "\n".join(rows + [f"{dist}/METADATA,,", f"{dist}/RECORD,,"]) + "\n")


def test_strip_wheel_drops_or_keeps_members_stores_them_and_rewrites_the_record(tmp_path):
    src = tmp_path / "pkg-1.0-py3-none-any.whl"
    _fake_wheel(src, {"pkg/__init__.py": b"x = 1\n", "pkg/bin/jit.so": b"\0" * 5000, "pkg/tests/t.py": b"assert 1\n",
                      "pkg/bin/core.so": b"core"})
    info = db.strip_wheel(src, tmp_path / "a", drop=["pkg/bin/jit.so", "pkg/tests/*"])
    assert sorted(info["removed"]) == ["pkg/bin/jit.so", "pkg/tests/t.py"] and info["removed_bytes"] == 5009
    with zipfile.ZipFile(tmp_path / "a" / src.name) as z:
        names = set(z.namelist())
        assert names == {"pkg/__init__.py", "pkg/bin/core.so", "pkg-1.0.dist-info/METADATA", "pkg-1.0.dist-info/RECORD"}
        assert all(i.compress_type == zipfile.ZIP_STORED for i in z.infolist())
        record = list(csv.reader(io.StringIO(z.read("pkg-1.0.dist-info/RECORD").decode())))
        for name, digest, size in record[:-1]:  # every member but RECORD itself, with its true hash and size
            data = z.read(name)
            want = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            assert digest == f"sha256={want}" and int(size) == len(data)
        assert {r[0] for r in record} == names
    kept = db.strip_wheel(src, tmp_path / "b", keep=["pkg/bin/core.so"])
    with zipfile.ZipFile(tmp_path / "b" / src.name) as z:
        assert {n for n in z.namelist() if not n.startswith("pkg-1.0.dist-info/")} == {"pkg/bin/core.so"}
    assert len(kept["removed"]) == 3


def test_pins_come_from_the_pyproject_or_the_installed_versions(tmp_path):
    py = tmp_path / "pyproject.toml"
    py.write_text('[project]\nname = "x"\ndependencies = ["mujoco==4.0.1", "torch==2.13.0", "rsl-rl-lib==5.5.1",'
                  ' "numpy>=1"]\n[project.optional-dependencies]\nwarp = ["mujoco-warp==4.0.0", "warp-lang==1.19.0"]\n')
    pins = dict(db.bundle_pins(py, installed=lambda name: "9.9"))
    assert pins["mujoco"] == "4.0.1" and pins["warp-lang"] == "1.19.0" and pins["mujoco-warp"] == "4.0.0"
    assert pins["rsl-rl-lib"] == "5.5.1" and pins["tensordict"] == "9.9" and pins["mujoco-core"] == "9.9"
    assert "torch" not in pins and "numpy" not in pins  # the node has them
    py.write_text('[project]\nname = "x"\ndependencies = ["mujoco>=4"]\n')
    with pytest.raises(ValueError, match="mujoco: expected an exact pin"):
        db.bundle_pins(py, installed=lambda name: "1")
    # the project's own pyproject pins what the bundle needs
    real = dict(db.bundle_pins(REPO_ROOT / "pyproject.toml", installed=lambda name: "0"))
    assert set(real) == {name for name, _ in db.BUNDLED}


def test_split_manifest_and_verification_of_a_fake_part_set(tmp_path):
    rng = np.random.default_rng(0)
    work = tmp_path / "work"
    (work / "wheels").mkdir(parents=True)
    _fake_wheel(work / "wheels" / "pkg-1.0-py3-none-any.whl", {"pkg/__init__.py": b""})
    archive = work / "dsr-device.tar.xz"
    data = rng.bytes(10_000)
    archive.write_bytes(data)
    out = tmp_path / "bundle"
    parts = db.split(archive, 3000, out_dir=out)
    assert [p.name for p in parts] == [f"dsr-device.tar.xz.part{i:02d}" for i in range(4)]
    assert [p.stat().st_size for p in parts] == [3000, 3000, 3000, 1000]
    m = db.write_manifest(archive, work / "wheels", budget_bytes=6500, tree=123, out=out / "manifest.json",
                          parts_dir=out)
    assert m["archive"]["sha256"] == hashlib.sha256(data).hexdigest() and m["tree_bytes"] == 123
    assert m["calls"] == [["dsr-device.tar.xz.part00", "dsr-device.tar.xz.part01"],
                          ["dsr-device.tar.xz.part02", "dsr-device.tar.xz.part03"]]
    assert m["wheels"][0]["name"] == "pkg" and m["wheels"][0]["version"] == "1.0"
    # all parts: verified, joined, the archive's sha256 checked
    joined = tmp_path / "joined"
    res = db.verify(out / "manifest.json", out, join=joined)
    assert res == {"ok": True, "missing": [], "bad": [], "stale": [], "archive_ok": True}
    assert joined.read_bytes() == data
    # the first call only: status 3 (staged, parts missing), nothing joined
    stage = tmp_path / "stage"
    stage.mkdir()
    for name in m["calls"][0]:
        (stage / name).write_bytes((out / name).read_bytes())
    args = ["verify", "--manifest", str(out / "manifest.json"), "--parts-dir", str(stage), "--join",
            str(stage / "j")]
    assert db.main(args) == 3 and not (stage / "j").exists()
    for name in m["calls"][1]:
        (stage / name).write_bytes((out / name).read_bytes())
    assert db.main(args) == 0 and (stage / "j").read_bytes() == data
    # a corrupt part: status 1, named
    bad = bytearray((stage / "dsr-device.tar.xz.part02").read_bytes())
    bad[7] ^= 1
    (stage / "dsr-device.tar.xz.part02").write_bytes(bytes(bad))
    res = db.verify(out / "manifest.json", stage)
    assert not res["ok"] and res["bad"] == ["dsr-device.tar.xz.part02"]
    assert db.main(args[:-2]) == 1
    # carried in this call and corrupt: bad (1); left from another bundle (not carried): removed, missing (3)
    assert db.main(args[:-2] + ["--carried", "dsr-device.tar.xz.part02"]) == 1
    assert db.main(args[:-2] + ["--carried", "dsr-device.tar.xz.part00"]) == 3
    assert not (stage / "dsr-device.tar.xz.part02").exists()
    res = db.verify(out / "manifest.json", stage)
    assert res["missing"] == ["dsr-device.tar.xz.part02"] and res["bad"] == []
    with pytest.raises(ValueError, match="format"):
        db.verify({"format": "other"}, stage)


def test_the_calls_plan_packs_consecutive_parts_within_the_budget():
    assert db.plan_calls([40, 40, 10], 45) == [[0], [1], [2]]
    assert db.plan_calls([20, 20, 10], 45) == [[0, 1], [2]]
    with pytest.raises(ValueError, match="over the call budget"):
        db.plan_calls([50], 45)
    # each call's bytes with the working tree as it is: the tree, the manifest and the call's parts
    m = {"parts": [{"name": "a", "bytes": 30 << 20}, {"name": "b", "bytes": 10 << 20}], "calls": [["a"], ["b"]]}
    rows = db.call_sizes(m, tree=30 << 20, manifest_bytes=100)
    assert [r["bytes"] for r in rows] == [(60 << 20) + 100, (40 << 20) + 100] and all(r["fits"] for r in rows)
    assert not db.call_sizes(m, tree=35 << 20, manifest_bytes=0)[0]["fits"]


def test_the_report_is_strict_json_with_the_same_keys_in_both_modes(tmp_path):
    for mode in ("device", "dry-run"):
        r = dc.new_report(mode)
        assert tuple(r) == dc.REPORT_KEYS and r["mode"] == mode
    with pytest.raises(ValueError, match="mode"):
        dc.new_report("gpu")
    r = dc.new_report("dry-run")
    r["throughput"] = {"rows": [{"env_steps_per_s": np.float32(2.5), "bound_steps_per_s": float("nan"),
                                 "num_envs": np.int64(8)}]}
    r["training"] = {"rows": [], "summary": {"best": float("inf")}, "path": tmp_path}
    path = dc.write_report(tmp_path / "o" / "r.json", r)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["throughput"]["rows"][0] == {"env_steps_per_s": 2.5, "bound_steps_per_s": None, "num_envs": 8}
    assert back["training"]["summary"]["best"] is None and back["training"]["path"] == str(tmp_path)
    assert not list((tmp_path / "o").glob("*.tmp"))


def test_training_rows_are_read_from_progress_csv_and_summarized(tmp_path):
    from dsr.rl.train import PROGRESS_COLUMNS

    rows = [dict.fromkeys(PROGRESS_COLUMNS, 0) for _ in range(4)]
    for i, (w, sr) in enumerate([(20.0, "nan"), (50.0, 0.1), (100.0, 0.3), (190.0, 0.2)]):
        rows[i].update(iteration=i, wall_s=w, env_steps=1000 * (i + 1), success_rate=sr)
    path = tmp_path / "progress.csv"
    path.write_text(",".join(PROGRESS_COLUMNS) + "\n"
                    + "".join(",".join(str(r[c]) for c in PROGRESS_COLUMNS) + "\n" for r in rows))
    got = dc.read_progress(path)
    assert [r["iteration"] for r in got] == [0, 1, 2, 3] and math.isnan(got[0]["success_rate"])
    s = dc.training_summary(got)
    assert s["iterations"] == 4 and s["wall_s"] == 190.0 and s["env_steps"] == 4000
    assert s["final_success_rate"] == 0.2 and s["best_success_rate"] == 0.3
    assert s["env_steps_per_s"] == pytest.approx(4000 / 190.0)
    assert math.isnan(s["sr_at"]["30"]) and s["sr_at"]["60"] == 0.1 and s["sr_at"]["180"] == 0.3
    assert dc.training_summary([])["sr_at"] == {"30": None, "60": None, "120": None, "180": None}


def test_the_benchmark_writes_its_json_at_tiny_sizes_on_warps_cpu_device(tmp_path):
    pytest.importorskip("mujoco_warp", reason="mujoco_warp is not installed (pip install '.[warp]')")
    out = tmp_path / "check.json"
    rc = dc.main(["--json", str(out), "--mode", "dry-run", "--device", "cpu", "--sizes", "2", "--steps", "1",
                  "--warmup", "1", "--train-seconds", "0", "--variants", "warp:float32", "torch:float64",
                  "--deadline-s", "600"])
    r = json.loads(out.read_text())
    assert rc == 0 and r["ok"] and r["errors"] == [], r["errors"]
    assert tuple(r) == dc.REPORT_KEYS and r["mode"] == "dry-run" and r["device"]["warp"] == "cpu"
    assert r["probe"]["nvrtc_ok"] and r["probe"]["nvrtc_arch"] == 90 and r["probe"]["ptx_bytes"] > 0
    rows = r["throughput"]["rows"]
    assert [(x["kernels"], x["dtype"], x["num_envs"]) for x in rows] == [("warp", "float32", 2), ("torch", "float64", 2)]
    for x in rows:
        assert set(dc.ROW_KEYS) <= set(x) and x["env_steps_per_s"] > 0 and x["bound_steps_per_s"] > 0
        assert x["env_over_bound"] == pytest.approx(x["env_steps_per_s"] / x["bound_steps_per_s"])
    assert r["training"] is None
    # a spent deadline skips the rows and says so
    rc = dc.main(["--json", str(out), "--mode", "dry-run", "--device", "cpu", "--sizes", "2", "--train-seconds", "0",
                  "--deadline-s", "0"])
    r = json.loads(out.read_text())
    assert rc == 1 and r["throughput"]["rows"] == [] and len(r["throughput"]["skipped"]) == 2
