"""The task registry (dsr.tasks.registry): every configs/tasks/*.yaml is a task, a task of one's own is a YAML file
in a DSR_TASKS_DIR folder, bad task files name the file and the key; objects from meshes (the example mug): the
scene, its mass and inertia, its rest on the desk, the generic pick-and-place demonstration and the tiny pipeline
end to end (docs/tasks.md)."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dsr import kernels  # noqa: E402
from dsr.sim.scene import build_scene  # noqa: E402
from dsr.tasks import TASK_NAMES, TASKS, TaskConfigError, load_task_config, registry  # noqa: E402
from dsr.paths import config_dir  # noqa: E402
from dsr.tasks.success import SuccessTracker  # noqa: E402
from tests.conftest import REPO_ROOT  # noqa: E402

TASKS_DIR = config_dir("tasks")  # the installed package's copy, or the checkout's in an editable install
FIVE = ("bottle", "hammer", "watering_can", "book", "bowl")


def box_obj(path: Path, lo, hi) -> Path:
    """A closed, outward-oriented box mesh [lo, hi] (metres) as an OBJ file."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[(hi if (k >> i) & 1 else lo)[i] for i in range(3)] for k in range(8)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in v]
    for a, b, c, d in quads:
        lines += [f"f {a + 1} {b + 1} {c + 1}", f"f {a + 1} {c + 1} {d + 1}"]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def task_yaml(path: Path, object_lines: str, extra: str = "") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"text: pick and place the thing\nobject:\n{object_lines}demo: {{script: pick_place}}\n"
                    f"target: {{region_center: [0.50, 0.23, 0.0], region_half: [0.18, 0.09, 0.0]}}\n"
                    f"success: {{upright_tol_deg: 15.0, max_speed: 0.2}}\n{extra}")
    return path


@pytest.fixture
def user_tasks(tmp_path, monkeypatch):
    """A DSR_TASKS_DIR folder (empty; the test writes its tasks, then calls registry.reload()); the registry is
    rebuilt from configs/tasks/ alone afterwards."""
    folder = tmp_path / "mytasks"
    folder.mkdir()
    monkeypatch.setenv(registry.TASKS_DIR_ENV, str(folder))
    yield folder
    monkeypatch.delenv(registry.TASKS_DIR_ENV)
    registry.reload()


# ---------------------------------------------------------------------------------------------- the registry
def test_the_registry_reads_every_task_file_and_keeps_the_benchmark_order():
    assert set(TASKS) == {p.stem for p in TASKS_DIR.glob("*.yaml")}
    assert TASK_NAMES == FIVE and tuple(TASKS)[:5] == FIVE  # benchmark_index order, then the others by name
    assert "mug" in TASKS and "mug" not in TASK_NAMES  # the example is registered, never part of `all`
    for name, cfg in TASKS.items():
        assert cfg.name == name and Path(cfg.path) == TASKS_DIR / f"{name}.yaml"
        assert cfg == load_task_config(name)
        assert cfg.text and cfg.object_name and (cfg.object.shape is None) != (cfg.object.mesh is None)
        assert cfg.demo.script is not None  # every shipped task has scripted demonstrations
    # the seed streams of the five are their places in the benchmark (the demonstrations' seeds depend on it)
    assert [TASKS[t].seed_stream for t in FIVE] == [0, 1, 2, 3, 4]
    assert TASKS["mug"].benchmark_index is None and TASKS["mug"].seed_stream not in range(5)
    from dsr.data import demos

    assert demos.TASK_NAMES == FIVE


def test_unknown_task_names_the_folders():
    with pytest.raises(TaskConfigError, match=r"'teapot'.*DSR_TASKS_DIR"):
        registry.task_spec("teapot")


def test_a_task_of_ones_own_needs_a_yaml_file_and_no_code(user_tasks, tmp_path):
    from dsr.cli import main
    from dsr.data.io import load_trajectory
    from dsr.rl.config import load_rl_config

    box_obj(user_tasks / "meshes" / "brick.obj", [-0.03, -0.04, 0.0], [0.03, 0.04, 0.05])
    task_yaml(user_tasks / "brick.yaml", "  mesh: meshes/brick.obj\n  mass: 0.25\n")
    # a task may reuse a shipped one: its keys, the mesh included (relative to mug.yaml), with its own on top
    (user_tasks / "heavy_mug.yaml").write_text("base: mug\nobject: {mass: 0.6}\n")
    # or a built-in primitive shape with the generic demonstration
    task_yaml(user_tasks / "slab.yaml", "  shape: book\n  mass: 0.3\n")
    registry.reload()
    assert tuple(registry.TASKS)[:5] == FIVE and {"brick", "heavy_mug", "slab"} <= set(registry.TASKS)
    assert registry.TASK_NAMES == FIVE
    heavy = load_task_config("heavy_mug")
    assert heavy.object.mass == 0.6 and heavy.object.mesh == TASKS["mug"].object.mesh
    assert heavy.text == TASKS["mug"].text and heavy.seed_stream != TASKS["mug"].seed_stream
    model, idx = build_scene("brick")
    assert model.body_mass[idx.object_body_id] == pytest.approx(0.25)
    assert load_rl_config("tiny", task="brick").task == "brick"
    # the command line knows the task: scripted demonstrations that meet the task's own criterion
    assert main(["data", "demos", "--task", "brick", "--out", str(tmp_path / "data")]) == 0
    demos = [load_trajectory(f) for f in sorted((tmp_path / "data" / "demos" / "brick").glob("*.npz"))]
    assert len(demos) == 7 and demos[0].meta.task_text == "pick and place the thing"
    assert demos[0].meta.object_name == "brick"
    for task in ("brick", "slab"):
        assert_scripted_demonstrations_succeed(task)


def test_a_name_in_two_folders_and_a_missing_folder_are_errors(user_tasks, monkeypatch):
    (user_tasks / "bowl.yaml").write_text((TASKS_DIR / "bowl.yaml").read_text().replace("benchmark_index: 4",
                                                                                        "benchmark_index: 9"))
    with pytest.raises(TaskConfigError, match=re.escape(str(user_tasks / "bowl.yaml")) + r": task 'bowl' is "
                                              r"already defined by .*bowl\.yaml"):
        registry.reload()
    (user_tasks / "bowl.yaml").rename(user_tasks / "bowl2.yaml")  # the same benchmark index as bowl's
    (user_tasks / "bowl2.yaml").write_text((TASKS_DIR / "bowl.yaml").read_text().replace("task: bowl\n", ""))
    with pytest.raises(TaskConfigError, match=r"bowl2\.yaml: benchmark_index: 4 is already the index of 'bowl'"):
        registry.reload()
    monkeypatch.setenv(registry.TASKS_DIR_ENV, str(user_tasks / "nowhere"))
    with pytest.raises(TaskConfigError, match="DSR_TASKS_DIR: .*nowhere.*no such folder"):
        registry.reload()


@pytest.mark.parametrize("object_lines, message", [
    ("  mesh: cube.obj\n  colour: red\n", r"unknown key\(s\) 'object\.colour'"),
    ("  mesh: missing.obj\n", r"object\.mesh: mesh file .*missing\.obj not found"),
    ("  mesh: cube.ply\n", r"object\.mesh: expected an OBJ or STL file"),
    ("  mesh: cube.obj\n  mass: -0.3\n", r"object\.mass: must be > 0"),
    ("  mesh: [cube.obj, 3]\n", r"object\.mesh: expected a mesh file"),
    ("  mesh: cube.obj\n  shape: book\n", r"object: expected exactly one of object\.shape .* got both"),
    ("  mass: 0.3\n", r"object: expected exactly one of object\.shape .* got neither"),
    ("  shape: teapot\n", r"object\.shape: expected one of"),
    ("  mesh: cube.obj\n  symmetry_axis: [0, 0]\n", r"object\.symmetry_axis: expected a list of 3 numbers"),
    ("  mesh: cube.obj\n  symmetry_axis: [0, 0, 0]\n", r"object\.symmetry_axis: expected a non-zero axis"),
])
def test_bad_task_files_name_the_file_and_the_key(tmp_path, object_lines, message):
    box_obj(tmp_path / "cube.obj", [-0.02] * 2 + [0.0], [0.02] * 3)
    (tmp_path / "cube.ply").write_text("ply\n")
    p = task_yaml(tmp_path / "thing.yaml", object_lines)
    with pytest.raises(TaskConfigError, match=re.escape(str(p)) + ": " + message):
        registry.read_task_file(p)


@pytest.mark.parametrize("text, key", [
    ("object: {mesh: cube.obj}\n", "text"),
    ("text: a\nobject: {mesh: cube.obj}\ndemo: {script: dance}\n", r"demo\.script"),
    ("text: a\nobject: {mesh: cube.obj}\ndemo: {place_offset: [0.1, 0.2, 0.3]}\n", r"demo\.place_offset"),
    ("text: a\nobject: {mesh: cube.obj}\nbenchmark_index: -1\n", "benchmark_index"),
    ("text: a\nobject: {mesh: cube.obj}\nbenchmark_index: 1.5\n", "benchmark_index"),
    ("task: other\ntext: a\nobject: {mesh: cube.obj}\n", "task"),
    ("text: a\nobject: {mesh: cube.obj}\narm_start_near: [0.1, 0.2]\n", "arm_start_near"),
    ("text: a\nobject: {mesh: cube.obj}\narm_start_near: [0, 0, 0, .nan, 0, 0, 0]\n", "arm_start_near"),
])
def test_bad_task_keys_outside_the_object_name_the_key(tmp_path, text, key):
    box_obj(tmp_path / "cube.obj", [-0.02] * 2 + [0.0], [0.02] * 3)
    p = tmp_path / "thing.yaml"
    p.write_text(text)
    with pytest.raises(TaskConfigError, match=re.escape(str(p)) + ": " + key):
        registry.read_task_file(p)


def test_a_mesh_mujoco_cannot_load_names_the_yaml_and_the_mesh(tmp_path):
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n")  # no volume: no hull
    cfg = registry.read_task_file(task_yaml(tmp_path / "flat.yaml", "  mesh: flat.obj\n"))
    with pytest.raises(ValueError, match=re.escape(str(tmp_path / "flat.yaml")) + r": object\.mesh: MuJoCo could "
                                         r"not load .*flat\.obj"):
        build_scene(cfg)


def test_all_means_the_five(tmp_path):
    from dsr.cli import main

    assert main(["data", "demos", "--out", str(tmp_path)]) == 0
    assert {p.name for p in (tmp_path / "demos").iterdir() if p.is_dir()} == set(FIVE)


def test_a_mesh_path_is_relative_to_the_file_that_sets_it(tmp_path, monkeypatch):
    box_obj(tmp_path / "a" / "meshes" / "cube.obj", [-0.02] * 2 + [0.0], [0.02] * 3)
    base = task_yaml(tmp_path / "a" / "base.yaml", "  mesh: meshes/cube.obj\n")
    child = tmp_path / "b" / "child.yaml"
    child.parent.mkdir()
    child.write_text(f"base: {Path('..') / 'a' / base.name}\nobject: {{mass: 0.9}}\n")
    monkeypatch.chdir(tmp_path / "b")  # not the working directory's either
    cfg = registry.read_task_file(child)
    assert cfg.name == "child" and cfg.object.mass == 0.9
    assert cfg.object.mesh == (str((tmp_path / "a" / "meshes" / "cube.obj").resolve()),)


# ---------------------------------------------------------------------------------------------- mesh objects
def test_the_mug_scene_loads_with_the_yaml_mass_and_rests_on_the_desk():
    cfg = load_task_config("mug")
    model, idx = build_scene("mug")
    b = idx.object_body_id
    assert model.body_mass[b] == pytest.approx(cfg.object.mass, rel=1e-9)
    assert np.all(model.geom_type[idx.object_geom_ids] == mujoco.mjtGeom.mjGEOM_MESH)
    assert np.all(model.body_inertia[b] > 0)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    p0 = data.qpos[idx.object_qpos_adr].copy()
    assert p0[2] == pytest.approx(0.0, abs=1e-6)  # the mug's bottom is its frame origin: it stands at z = 0
    for _ in range(int(round(1.0 / model.opt.timestep))):  # one second
        mujoco.mj_step(model, data)
    assert [int(w.number) for w in data.warning] == [0] * len(data.warning)
    p = data.qpos[idx.object_qpos_adr]
    np.testing.assert_allclose(p[:3], p0[:3], atol=2e-3)  # neither falls through the desk nor jumps
    tilt = np.degrees(kernels.geodesic_angle(kernels.quat_to_matrix(p[None, 3:]), kernels.quat_to_matrix(p0[None, 3:])))
    assert tilt[0] < 1.0
    assert np.linalg.norm(data.qvel[idx.object_qvel_adr]) < 1e-2
    # the bounding sphere about the object frame contains every vertex of the mesh
    g = idx.object_geom_ids[0]
    mesh = model.geom_dataid[g]
    v = model.mesh_vert[model.mesh_vertadr[mesh]:model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
    R = kernels.quat_to_matrix(model.geom_quat[g][None].astype(np.float64))[0]
    assert np.linalg.norm(v @ R.T + model.geom_pos[g], axis=1).max() <= idx.object_bounding_radius


def test_mesh_mass_and_inertia_come_from_the_mesh_and_parts_share_the_mass_by_volume(tmp_path):
    from dsr.tasks.objects import mesh_object

    a, b, c, m = 0.10, 0.06, 0.04, 0.5
    whole = box_obj(tmp_path / "box.obj", [-a / 2, -b / 2, 0.0], [a / 2, b / 2, c])
    left = box_obj(tmp_path / "left.obj", [-a / 2, -b / 2, 0.0], [a / 5, b / 2, c])  # 70 % of the volume
    right = box_obj(tmp_path / "right.obj", [a / 5, -b / 2, 0.0], [a / 2, b / 2, c])
    expected = np.sort(m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]))
    assert mesh_object([left, right]).mass_fractions == pytest.approx((0.7, 0.3))
    for files in ([whole], [left, right]):
        lines = "  mesh: [" + ", ".join(f.name for f in files) + f"]\n  mass: {m}\n"
        cfg = registry.read_task_file(task_yaml(tmp_path / "box_task.yaml", lines))
        model, idx = build_scene(cfg)
        body = idx.object_body_id
        assert model.body_mass[body] == pytest.approx(m, rel=1e-9)
        np.testing.assert_allclose(np.sort(model.body_inertia[body]), expected, rtol=1e-6)
        np.testing.assert_allclose(model.body_ipos[body], [0.0, 0.0, c / 2], atol=1e-9)
        np.testing.assert_allclose(idx.object_rest_pos, [0.0, 0.0, 0.0], atol=1e-9)
    # scaled: the rest height and the bounds scale with it
    scaled = mesh_object(box_obj(tmp_path / "low.obj", [-0.02, -0.02, -0.01], [0.02, 0.02, 0.03]), scale=2.0)
    np.testing.assert_allclose(scaled.rest_pos, [0.0, 0.0, 0.02], atol=1e-7)
    np.testing.assert_allclose(scaled.bounds, [[-0.04, -0.04, -0.02], [0.04, 0.04, 0.06]], atol=1e-7)


def test_a_randomized_scale_scales_the_mesh_it_collides_with():
    from tests.sim.test_randomization_physics import randomized_instance

    nominal, layout = build_scene("mug")
    instance, _ = randomized_instance("mug", "mujoco", "object_scale", 1.2)
    mesh = nominal.geom_dataid[layout.object_geom_ids[0]]
    a, n = nominal.mesh_vertadr[mesh], nominal.mesh_vertnum[mesh]
    np.testing.assert_allclose(instance.mesh_vert[a:a + n], 1.2 * nominal.mesh_vert[a:a + n], rtol=1e-6)
    data = mujoco.MjData(instance)  # the bigger mug still stands on the desk (its bottom is its frame origin)
    mujoco.mj_resetDataKeyframe(instance, data, 0)
    z0 = data.qpos[layout.object_qpos_adr[2]]
    for _ in range(120):
        mujoco.mj_step(instance, data)
    assert abs(data.qpos[layout.object_qpos_adr[2]] - z0) < 2e-3


def test_the_example_mesh_is_the_scripts_output(tmp_path):
    subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "make_example_mesh.py"), "--out",
                    str(tmp_path / "mug.obj")], capture_output=True, check=True)
    shipped = (TASKS_DIR / "meshes" / "mug.obj").read_bytes()
    assert (tmp_path / "mug.obj").read_bytes() == shipped and len(shipped) < 16_000
    assert 200 <= sum(ln.startswith(b"f ") for ln in shipped.splitlines()) <= 600


# ---------------------------------------------------------------------------------------------- demonstrations
def assert_scripted_demonstrations_succeed(task: str) -> None:
    """The task's seven scripted demonstrations start in its initial region and meet its criterion."""
    from dsr.data.demos import make_task_demos

    cfg = load_task_config(task)
    demos = make_task_demos(task, num=7)
    T = max(d.num_frames for d in demos)
    P = np.stack([np.concatenate([d.object_pos, np.repeat(d.object_pos[-1:], T - d.num_frames, 0)]) for d in demos], 1)
    R = np.stack([np.concatenate([d.object_rot, np.repeat(d.object_rot[-1:], T - d.num_frames, 0)]) for d in demos], 1)
    n = P.shape[1]
    tr = SuccessTracker(cfg, n)
    tr.reset()
    q = kernels.matrix_to_quat(np.ascontiguousarray(R[-1]))
    zero = np.zeros((n, 3))
    assert tr.evaluate(P[-1], q, zero, P[-1], q).all(), tr.conditions(P[-1], q, zero, P[-1], q)
    assert not tr.evaluate(P[-1] + [0.2, 0, 0], q, zero, P[-1], q).any()
    assert np.all((P[0, :, 0] >= cfg.init.x[0]) & (P[0, :, 0] <= cfg.init.x[1]))
    assert np.all((P[0, :, 1] >= cfg.init.y[0]) & (P[0, :, 1] <= cfg.init.y[1]))
    assert np.all(P[:, :, 2] >= -1e-9)  # never below the table


def test_the_mugs_generic_pick_and_place_demonstrations_succeed_and_carry_it():
    from dsr.data import demos

    assert_scripted_demonstrations_succeed("mug")
    tr = demos.make_task_demos("mug", num=1)[0]
    g0, g1 = tr.meta.extra["grasp_frames"]
    cfg = load_task_config("mug")
    assert tr.object_pos[g0:g1, 2].max() == pytest.approx(cfg.demo.lift_height, abs=0.015)
    # the planned pinch: the fingers on the mug's far side, the thumb on its near side, about its axis
    (op, _), (wp, wR), *_, tips = demos._script("mug", np.random.default_rng(0))
    contact = tips[1] @ wR.T + wp  # the planned contacts in the canonical frame
    assert contact[0, 0] < op[0] < contact[1:, 0].min()
    assert np.all(np.abs(contact[:, 2] - 0.05) < 1e-6)  # at grasp_center (float32 mesh vertices)



def test_a_task_without_a_script_says_where_its_demonstrations_come_from(user_tasks):
    from dsr.data.demos import make_task_demos

    (user_tasks / "quiet.yaml").write_text("base: mug\ndemo: {script: null}\n")
    registry.reload()
    with pytest.raises(ValueError, match=r"quiet\.yaml: demo\.script: .*no scripted demonstration.*dsr data import"):
        make_task_demos("quiet")


def test_the_tiny_pipeline_runs_on_the_mug_end_to_end(tmp_path, fake_text_cache):
    """demos -> augment -> a 1-epoch tiny prior -> its bank -> a 1-iteration tiny teacher -> eval."""
    import json

    from dsr.cli import main

    data, prior, rl = tmp_path / "data", tmp_path / "prior", tmp_path / "rl"
    bank = tmp_path / "bank.npz"
    assert main(["data", "demos", "--task", "mug", "--out", str(data)]) == 0
    assert main(["data", "augment", "--task", "mug", "--out", str(data), "--num-per-task", "4"]) == 0
    assert main(["prior", "train", "--data", str(data), "--out", str(prior), "--config", "tiny", "--epochs", "1",
                 "--methods", "mmfp", "--no-progress"]) == 0
    ckpt = prior / "mmfp" / "checkpoint.pt"
    assert main(["rl", "bank", "--prior", str(ckpt), "--task", "mug", "--num", "8", "--out", str(bank)]) == 0
    assert main(["rl", "train", "--task", "mug", "--profile", "tiny", "--iterations", "1", "--references", "bank",
                 "--bank", str(bank), "--out", str(rl), "--no-progress"]) == 0
    assert main(["rl", "eval", str(rl), "--num-envs", "2", "--trials", "1", "--seeds", "1", "--bank", str(bank),
                 "--no-progress", "--out", str(tmp_path / "eval")]) == 0
    (res,) = json.loads((tmp_path / "eval.json").read_text())
    assert res["task"] == "mug" and res["episodes"] == 2 and 0.0 <= res["sr"] <= 1.0
    assert set(res["conditions"]) == {"pos", "angle", "upright", "region", "rest"}
    assert "mug SR (%)" in (tmp_path / "eval.md").read_text()
