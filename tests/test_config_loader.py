"""dsr.config_loader: ``base:`` inheritance, the deep merge, the strict dataclass builder, and every shipped YAML
config loaded through its stage's loader."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from dsr.config_loader import build_dataclass, deep_merge, merge_overrides, read_yaml_profile
from dsr.rl.config import RlConfigError, load_rl_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------- base: inheritance
def test_base_is_deep_merged_under_the_files_keys(tmp_path):
    _write(tmp_path / "base.yaml", "a: 1\nn: {x: 1, y: 2, deep: {p: 1, q: 2}}\nl: [1, 2, 3]\ns: keep\n")
    child = _write(tmp_path / "child.yaml", "base: base.yaml\nn: {y: 3, deep: {q: 5}}\nl: [9]\nextra: true\n")
    d, p = read_yaml_profile("rl", child)
    assert p == child
    # nested mappings merge key by key; lists and scalars replace; base itself is dropped
    assert d == {"a": 1, "n": {"x": 1, "y": 3, "deep": {"p": 1, "q": 5}}, "l": [9], "s": "keep", "extra": True}


def test_base_chain_and_path_relative_to_the_file(tmp_path, monkeypatch):
    _write(tmp_path / "root.yaml", "a: 1\nb: 1\nc: 1\n")
    _write(tmp_path / "mid" / "mid.yaml", "base: ../root.yaml\nb: 2\n")
    leaf = _write(tmp_path / "leaf" / "deeper" / "leaf.yaml", "base: ../../mid/mid.yaml\nc: 3\n")
    monkeypatch.chdir(tmp_path / "leaf")  # the base path is the file's, not the working directory's
    assert read_yaml_profile("rl", leaf)[0] == {"a": 1, "b": 2, "c": 3}


def test_base_names_a_shipped_profile_of_the_same_section(tmp_path):
    mine = _write(tmp_path / "mine.yaml", "base: cpu\nprofile: mine\niterations: 7\nnetwork: {latent_dim: 8}\n")
    cfg, cpu = load_rl_config(mine, references={"source": "data"}), load_rl_config("cpu", references={"source": "data"})
    assert cfg.iterations == 7 and cfg.network.latent_dim == 8 and cfg.profile == "mine"
    # everything else is cpu's, nested sections included (network.actor_hidden_dims, sim.physics)
    assert dataclasses.replace(cfg, profile="cpu", iterations=cpu.iterations,
                               network=dataclasses.replace(cfg.network, latent_dim=cpu.network.latent_dim)) == cpu


def test_a_base_cycle_names_the_chain(tmp_path):
    a = _write(tmp_path / "a.yaml", "base: b.yaml\nx: 1\n")
    _write(tmp_path / "b.yaml", "base: a.yaml\ny: 1\n")
    with pytest.raises(ValueError, match=r"cycle .*a\.yaml -> .*b\.yaml -> .*a\.yaml"):
        read_yaml_profile("rl", a)
    me = _write(tmp_path / "me.yaml", "base: me.yaml\n")
    with pytest.raises(ValueError, match="cycle"):
        read_yaml_profile("rl", me)


def test_an_unknown_base_lists_the_known_profiles(tmp_path):
    bad = _write(tmp_path / "bad.yaml", "base: gpu9000\n")
    with pytest.raises(RlConfigError, match=r"bad\.yaml: base: rl config 'gpu9000' not found: not a shipped "
                                            r"profile; known profiles: .*'cpu'"):
        load_rl_config(bad)
    missing = _write(tmp_path / "missing.yaml", "base: nowhere.yaml\n")
    with pytest.raises(ValueError, match=r"missing\.yaml: base: rl config .*nowhere\.yaml not found: no such file"):
        read_yaml_profile("rl", missing)
    wrong = _write(tmp_path / "wrong.yaml", "base: [cpu]\n")
    with pytest.raises(ValueError, match="base: expected a rl profile name or a YAML path"):
        read_yaml_profile("rl", wrong)


def test_path_keys_are_relative_to_their_own_file_and_own_keys_are_not_inherited(tmp_path, monkeypatch):
    _write(tmp_path / "a" / "base.yaml", "name: base\nobj: {mesh: m/x.obj, mass: 1}\nparts: {files: [p.obj, q.stl]}\n")
    child = _write(tmp_path / "b" / "child.yaml", "base: ../a/base.yaml\nobj: {mass: 2}\nown: o.obj\n")
    monkeypatch.chdir(tmp_path)
    d, _ = read_yaml_profile("tasks", child, path_keys=("obj.mesh", "parts.files", "own"), own_keys=("name",))
    a = (tmp_path / "a").resolve()
    assert d == {"obj": {"mesh": str(a / "m" / "x.obj"), "mass": 2}, "own": str((tmp_path / "b" / "o.obj").resolve()),
                 "parts": {"files": [str(a / "p.obj"), str(a / "q.stl")]}}  # the base's name is not the child's
    # without path_keys the values are as written; a value of another type is left for the dataclass builder
    assert read_yaml_profile("tasks", child)[0]["obj"]["mesh"] == "m/x.obj"
    odd = _write(tmp_path / "odd.yaml", "obj: {mesh: 3}\n")
    assert read_yaml_profile("tasks", odd, path_keys=("obj.mesh",))[0] == {"obj": {"mesh": 3}}


def test_unknown_profiles_and_files_raise_the_callers_error(tmp_path):
    with pytest.raises(RlConfigError, match=r"^rl config 'gpu9000' not found: not a shipped profile; "
                                            r"known profiles: \[.*'cpu_nodr'.*'tiny'"):
        read_yaml_profile("rl", "gpu9000", RlConfigError)
    with pytest.raises(FileNotFoundError, match="profiles"):
        read_yaml_profile("prior", "gpu9000", not_found=FileNotFoundError)
    with pytest.raises(ValueError, match=r"rl config .*none\.yaml not found: no such file"):
        read_yaml_profile("rl", tmp_path / "none.yaml")
    with pytest.raises(ValueError, match="expected a mapping at the top level"):
        read_yaml_profile("rl", _write(tmp_path / "list.yaml", "- 1\n- 2\n"))


# ---------------------------------------------------------------------------------------------- merging
def test_deep_merge_and_overrides():
    base = {"a": {"x": 1, "l": [1, 2]}, "s": 1, "m": 5}
    over = {"a": {"l": [3]}, "m": {"now": "a mapping"}}
    out = deep_merge(base, over)
    assert out == {"a": {"x": 1, "l": [3]}, "s": 1, "m": {"now": "a mapping"}}
    assert base == {"a": {"x": 1, "l": [1, 2]}, "s": 1, "m": 5}  # the inputs are left alone
    out["a"]["l"].append(4)
    assert over["a"]["l"] == [3]
    # None overrides are unset options: the file's value stays
    merged = merge_overrides({"a": 1, "b": {"c": 1, "d": 2}}, {"a": None, "b": {"d": 3}})
    assert merged == {"a": 1, "b": {"c": 1, "d": 3}}


# ---------------------------------------------------------------------------------------------- building
@dataclass
class _Inner:
    width: int = 4
    rate: float = 0.5


@dataclass
class _Outer:
    name: str = "x"
    flag: bool = False
    limit: int | None = None
    dims: tuple = (32, 32)
    box: tuple = (0.0, 0.0, 1.0)
    files: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    inner: _Inner = field(default_factory=_Inner)


def test_build_coerces_and_fills_the_defaults():
    cfg = build_dataclass(_Outer, {"flag": True, "limit": None, "dims": [8, 4, 2], "box": [1, 2, 3],
                                   "files": ["a.pt"], "inner": {"rate": 2}}, "t.yaml")
    assert cfg == _Outer(flag=True, dims=(8, 4, 2), box=(1.0, 2.0, 3.0), files=["a.pt"], inner=_Inner(rate=2.0))
    assert isinstance(cfg.inner.rate, float) and isinstance(cfg.box[0], float)
    assert build_dataclass(_Outer, {"limit": 3}, "t").limit == 3


def test_unknown_keys_are_named_dotted():
    with pytest.raises(ValueError, match=r"^t\.yaml: unknown key\(s\) 'inner\.widht'; known in inner: "
                                         r"\['rate', 'width'\]$"):
        build_dataclass(_Outer, {"inner": {"widht": 3}}, "t.yaml")
    with pytest.raises(ValueError, match=r"^t\.yaml: unknown key\(s\) 'colour'; known in the top level: "):
        build_dataclass(_Outer, {"colour": "red"}, "t.yaml")


def test_unknown_dotted_key_of_an_rl_profile(tmp_path):
    bad = _write(tmp_path / "cpu.yaml", "base: cpu\nnetwork: {actor_hidden: [64]}\n")
    with pytest.raises(RlConfigError, match=r"cpu\.yaml: unknown key\(s\) 'network\.actor_hidden'; known in network: "
                                            r"\[.*'actor_hidden_dims'"):
        load_rl_config(bad)


@pytest.mark.parametrize("mapping, match", [
    ({"inner": {"width": "big"}}, r"t: inner\.width: expected an int, got 'big'"),
    ({"inner": {"width": True}}, r"inner\.width: expected an int"),
    ({"inner": {"rate": "fast"}}, r"inner\.rate: expected a number"),
    ({"flag": 1}, r"t: flag: expected a bool, got 1"),
    ({"name": 3}, r"name: expected a string"),
    ({"name": None}, r"name: may not be null"),
    ({"limit": 2.5}, r"limit: expected an int"),
    ({"dims": []}, r"dims: expected a non-empty list of integers"),
    ({"dims": [8, 1.5]}, r"dims: expected a non-empty list of integers"),
    ({"box": [1, 2]}, r"box: expected a list of 3 numbers"),
    ({"files": [1]}, r"files: expected a list of strings"),
    ({"extra": [1]}, r"extra: expected a mapping"),
    ({"inner": 3}, r"t: inner: expected a mapping, got int"),
])
def test_wrong_types_name_the_key_and_the_type(mapping, match):
    with pytest.raises(ValueError, match=match):
        build_dataclass(_Outer, mapping, "t")


def test_stage_errors_are_value_errors_and_name_the_key(tmp_path):
    from dsr.student.config import StudentConfigError, load_student_config
    from dsr.tasks.config import TaskConfigError

    assert issubclass(RlConfigError, ValueError) and issubclass(StudentConfigError, ValueError)
    assert issubclass(TaskConfigError, ValueError)
    with pytest.raises(RlConfigError, match=r"tiny\.yaml: network\.latent_dim: expected an int, got 'big'"):
        load_rl_config("tiny", network={"latent_dim": "big"})
    with pytest.raises(StudentConfigError, match=r"tiny\.yaml: distill\.beta_start: expected a number"):
        load_student_config("tiny", distill={"beta_start": "half"})


# ---------------------------------------------------------------------------------------------- every shipped file
def _load_rl(path: Path):
    # a bank profile needs a bank or a prior checkpoint to validate; a placeholder keeps the file's own source
    cfg = load_rl_config(path.stem, references={"prior_checkpoint": "placeholder.pt"})
    assert cfg.profile == path.stem  # a derived profile names itself, not its base (resume checks compare it)
    return cfg


def _load_student(path: Path):
    from dsr.student.config import load_student_config

    cfg = load_student_config(path.stem)
    assert cfg.profile == path.stem
    return cfg


def _load_prior(path: Path):
    from dsr.prior.config import load_config

    cfg = load_config(path.stem)
    assert cfg.profile == path.stem and cfg == load_config(path)
    return cfg


def _load_data(path: Path):
    from dsr.data.config import load_config

    cfg = load_config(path.stem)
    assert cfg == load_config(path)
    return cfg


def _load_sim(path: Path):
    from dsr.sim.config import load_sim_config

    return load_sim_config(path)


def _load_task(path: Path):
    from dsr.tasks.config import load_task_config

    return load_task_config(path.stem)


LOADERS = {"rl": _load_rl, "student": _load_student, "prior": _load_prior, "data": _load_data, "sim": _load_sim,
           "tasks": _load_task}
#: shipped YAML files that are not stage configs, and why
NOT_STAGE_CONFIGS = {"paper/results.yaml": "the paper's reported numbers, read as plain YAML by dsr.reproduce to "
                                           "print beside ours; not a config of any stage"}


@pytest.mark.parametrize("rel", sorted(str(p.relative_to(CONFIGS)) for p in CONFIGS.rglob("*.yaml")))
def test_every_shipped_config_loads_through_its_stage_loader(rel):
    if rel in NOT_STAGE_CONFIGS:
        pytest.skip(NOT_STAGE_CONFIGS[rel])
    section = rel.split("/")[0]
    assert section in LOADERS, f"configs/{rel}: no stage loader known for configs/{section}/ (add it to LOADERS)"
    cfg = LOADERS[section](CONFIGS / rel)
    assert dataclasses.is_dataclass(cfg)


#: the stages trained with settings, each shipping the three profiles `--profile` names everywhere
PROFILED_STAGES = ("data", "prior", "rl", "student")


@pytest.mark.parametrize("section", PROFILED_STAGES)
def test_tiny_cpu_and_paper_ship_for_every_trained_stage(section):
    from dsr.config_loader import known_profiles

    assert {"tiny", "cpu", "paper"} <= set(known_profiles(section)), f"configs/{section}/"
    for name in ("tiny", "cpu", "paper"):  # each loads and validates through the stage loader
        assert dataclasses.is_dataclass(LOADERS[section](CONFIGS / section / f"{name}.yaml"))


def test_the_pipeline_profiles_name_a_profile_of_every_stage():
    """`dsr demo --profile` and `dsr reproduce --profile` take tiny, cpu and paper, each mapped onto shipped
    profiles of the data, prior and teacher stages (dsr.retrain.PROFILES) and of the student (the same name)."""
    from dsr.config_loader import known_profiles
    from dsr.demo_commands import PIPELINE_PROFILES
    from dsr.retrain import PROFILES

    assert set(PIPELINE_PROFILES) == set(PROFILES) == {"tiny", "cpu", "paper"}
    for name, stages in PROFILES.items():
        assert stages["data"] in known_profiles("data") and stages["prior"] in known_profiles("prior")
        assert stages["teacher"] in known_profiles("rl") and name in known_profiles("rl")
        assert set(stages.get("teacher_per_task", {}).values()) <= set(known_profiles("rl"))
        assert name in known_profiles("student")
