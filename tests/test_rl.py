"""The teacher (dsr.rl): config validation, the actor's intrinsic encoder, references, a PPO smoke run with
atomic checkpoints and resume, and the evaluation harness."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from dsr.rl.config import RlConfigError, load_rl_config, make_sim_config
from dsr.rl.models import TeacherModel
from dsr.rl.references import DataSampler, to_policy_rate
from dsr.rl.train import ablation_groups, latest_checkpoint, ppo_train_cfg, train


def _tiny(**kw):
    base = dict(task="bowl", num_envs=4, sim={"randomization": {"enabled": False}})
    base.update(kw)
    return load_rl_config("tiny", **base)


@pytest.mark.parametrize("profile", ["cpu", "paper", "tiny"])
def test_profiles_load_and_paper_profile_is_table_5_and_7(profile):
    cfg = load_rl_config(profile, references={"source": "data"})
    if profile == "paper":
        assert cfg.num_envs == 8192 and cfg.network.actor_hidden_dims == (1024, 512, 256, 128)
        assert cfg.network.encoder_hidden_dims == (128, 64) and cfg.network.latent_dim == 16
    p = cfg.ppo
    assert (p.clip_param, p.entropy_coef, p.num_learning_epochs, p.num_mini_batches, p.learning_rate, p.gamma,
            p.lam, p.desired_kl, p.max_grad_norm) == (0.2, 0.005, 5, 8, 5e-4, 0.99, 0.95, 0.01, 1.0)


@pytest.mark.parametrize("override, key", [
    ({"task": "cup"}, "task"), ({"action": "teleport"}, "action"), ({"num_envs": 0}, "num_envs"),
    ({"network": {"latent_dimx": 3}}, "latent_dimx"), ({"ppo": {"gamma": 1.5}}, "ppo.gamma"),
    ({"references": {"source": "bank", "bank": "", "prior_checkpoint": ""}}, "references.bank"),
    ({"sim": {"physics": {"substeps": 0}}}, "substeps"), ({"network": {"actor_hidden_dims": [64, 0]}}, "actor_hidden_dims"),
    ({"references": {"source": "data", "demo_seed": -1}}, "references.demo_seed"),
    ({"references": {"source": "data", "demo_seed": 1.5}}, "references.demo_seed"),
])
def test_bad_config_names_the_key(override, key):
    with pytest.raises(RlConfigError, match=key.replace(".", r"\.")):
        load_rl_config("tiny", **override)


@pytest.mark.parametrize("profile", sorted(f.stem for f in (Path(__file__).parents[1] / "configs" / "rl").glob("*.yaml")))
def test_every_shipped_profile_loads_under_its_own_name(profile):
    cfg = load_rl_config(profile, task="bowl", references={"source": "data"})  # bank profiles need a bank file
    assert cfg.profile == profile and cfg.num_envs >= 1


def test_the_held_out_recipe_profiles():
    """Stage 1 trains on the demonstrations, stage 2 on a data folder, both at std 0.5 without randomization;
    stage 2's entropy bonus is the default scaled by reward_scale (docs/rl.md)."""
    s1, s2 = load_rl_config("cpu_nodr_demos", task="bowl"), load_rl_config("cpu_nodr_finetune", task="bowl")
    default = load_rl_config("cpu_nodr", task="bowl", references={"source": "data"})
    for c in (s1, s2):
        assert c.references.source == "data" and c.network.init_noise_std == 0.5
        assert c.sim["randomization"]["enabled"] is False
    assert s2.ppo.entropy_coef == pytest.approx(default.ppo.entropy_coef * default.reward_scale)
    assert s1.ppo.entropy_coef == default.ppo.entropy_coef and s1.iterations == 1000
    shipped = load_rl_config("cpu_nodr_finetune_shipped", task="bowl")  # stage 2 from the shipped teacher
    assert shipped.init_action_std == 0.65 and shipped.critic_warmup_iterations == 50
    assert (dataclasses.replace(shipped, profile=s2.profile, init_action_std=0.0, critic_warmup_iterations=0)
            == s2)


def test_unknown_profile_lists_the_known_ones():
    with pytest.raises(RlConfigError, match="known profiles"):
        load_rl_config("gpu9000")


def test_sim_config_takes_the_task_episode_and_the_action_file():
    cfg = load_rl_config("tiny", task="hammer", action="joint_residual")
    sim = make_sim_config(cfg)
    assert sim.task == "hammer" and sim.action.representation == "joint_residual"
    assert sim.max_episode_steps == round(8.0 / 0.05) or sim.max_episode_steps > 0
    assert sim.num_envs == cfg.num_envs and sim.seed == cfg.seed


def _obs(n=5):
    dims = {"e": 8, "p_hand": 44, "p_arm": 23, "b": 11, "f": 33, "tau_hat": 46, "priv": 57}
    g = torch.Generator().manual_seed(0)
    return TensorDict({k: torch.randn(n, d, generator=g) for k, d in dims.items()}, batch_size=[n])


def test_teacher_actor_encodes_e_into_z_dyna_and_the_ablation_drops_it():
    obs = _obs()
    groups = {"actor": ["e", "p_hand", "p_arm", "b", "f", "tau_hat"]}
    m = TeacherModel(obs, groups, "actor", 18, hidden_dims=[32], encoder_hidden_dims=[128, 64], latent_dim=16)
    assert m.mlp[0].in_features == 157 + 16  # z_dyna (16) replaces e (8)
    assert m.intrinsic_encoder[0].in_features == 8
    assert m(obs).shape == (5, 18) and m.z_dyna(obs).shape == (5, 16)
    # z_dyna depends on e only
    obs2 = obs.clone()
    obs2["p_hand"] += 1.0
    assert torch.allclose(m.z_dyna(obs), m.z_dyna(obs2))
    obs3 = obs.clone()
    obs3["e"] += 1.0
    assert not torch.allclose(m.z_dyna(obs), m.z_dyna(obs3))
    actor, critic = ablation_groups("no_dynamics")
    m2 = TeacherModel(obs, {"actor": list(actor)}, "actor", 18, hidden_dims=[32])
    assert not hasattr(m2, "intrinsic_encoder") and m2.mlp[0].in_features == 157
    with pytest.raises(ValueError, match="no intrinsics"):
        m2.z_dyna(obs)
    assert "b" not in ablation_groups("no_contact")[0] and "f" not in ablation_groups("no_contact")[1]
    with pytest.raises(ValueError, match="ablation"):
        ablation_groups("no_arms")


def test_ppo_config_maps_table_5():
    c = ppo_train_cfg(load_rl_config("paper", references={"source": "data"}))
    assert c["actor"]["class_name"] == "dsr.rl.models:TeacherModel" and c["actor"]["obs_normalization"]
    assert c["actor"]["distribution_cfg"]["init_std"] == 1.0
    assert c["algorithm"]["use_clipped_value_loss"] and c["algorithm"]["schedule"] == "adaptive"
    assert "priv" in c["obs_groups"]["critic"] and "priv" not in c["obs_groups"]["actor"]


def test_references_are_resampled_to_the_policy_rate():
    s = DataSampler("bowl", 0.05)
    from dsr.data.demos import make_task_demos

    demo = make_task_demos("bowl")[0]
    duration = (demo.num_frames - 1) / demo.meta.fps
    assert s.features[0].shape[0] == int(np.floor(duration * 20 + 1e-9)) + 1
    x = np.stack([s.features[0]] * 2)
    same = to_policy_rate(x, 20.0, 0.05)
    assert same is x or np.array_equal(same, x)
    half = to_policy_rate(x, 20.0, 0.1)
    np.testing.assert_allclose(half[:, 1, :3], x[:, 2, :3], atol=1e-12)  # frame 1 at 10 Hz = frame 2 at 20 Hz
    refs = s(np.arange(3), np.random.default_rng(0))
    assert len(refs) == 3 and all(r.shape[1] == 93 for r in refs)


def test_the_demonstrations_are_data_not_the_run_seed_and_shards_load(tmp_path):
    from dsr.data.augment import augment_demos
    from dsr.data.config import AugmentConfig
    from dsr.data.demos import make_task_demos
    from dsr.data.io import save_shard, save_trajectory
    from dsr.rl.references import make_reference_sampler

    def features(**cfg):
        return make_reference_sampler(load_rl_config("tiny", **cfg), policy_dt=0.05).features

    base = features(seed=0, references={"source": "data"})
    same = features(seed=3, references={"source": "data"})  # another run seed: the same demonstrations
    assert len(base) == len(same) and all(np.array_equal(a, b) for a, b in zip(base, same))
    other = features(seed=0, references={"source": "data", "demo_seed": 1})
    assert not any(a.shape == b.shape and np.allclose(a, b) for a, b in zip(base, other))
    # a folder of single-trajectory files and of shards (dsr data augment) is read whole
    demos = make_task_demos("bowl")
    save_trajectory(tmp_path / "bowl_single.npz", demos[0])
    augmented, _ = augment_demos(demos, AugmentConfig(num_per_task=5, d_range_m=0.05, num_frames=60), seed=0)
    save_shard(tmp_path / "bowl_000.npz", augmented, {"tasks": ["bowl"]})
    folder = DataSampler("bowl", 0.05, tmp_path)
    assert len(folder) == 6  # sorted: the shard bowl_000 (5), then bowl_single
    from dsr.data.features import to_features
    from dsr.data.poses import resample_trajectory

    for got, tr in zip(folder.features[:5], augmented):
        np.testing.assert_allclose(got, to_features(resample_trajectory(tr, fps=20.0)), atol=1e-9)
    np.testing.assert_allclose(folder.features[5], base[0], atol=1e-9)
    (tmp_path / "bowl_zz.npz").write_bytes(b"not a zip")
    from dsr.data.io import DataValidationError

    with pytest.raises(DataValidationError, match="bowl_zz.npz.*readable .npz"):
        DataSampler("bowl", 0.05, tmp_path)


def test_bank_sampler_places_the_object_at_o0(tmp_path):
    from dsr.io_utils import atomic_save_npz
    from dsr.rl.references import BankSampler
    from dsr.rl.train import make_env

    demos = DataSampler("bowl", 1 / 30.0).features[:3]  # 30 fps, as the prior's output
    feats = np.stack([d[:min(len(x) for x in demos)] for d in demos])
    from dsr.rl.references import initial_o0

    o0 = initial_o0("bowl", np.random.default_rng(1), 3)  # differs from the features' first frames
    atomic_save_npz(tmp_path / "bank.npz", o0=o0, features=feats, fps=np.float64(30.0))
    bank = BankSampler(tmp_path / "bank.npz", 0.05)
    assert len(bank) == 3 and bank.features.shape[1] < feats.shape[1]
    cfg = _tiny(references={"source": "bank", "bank": str(tmp_path / "bank.npz")})
    env, vec = make_env(cfg)
    qpos = env.backend.qpos()[:, env.layout.object_qpos_adr[:3]]
    np.testing.assert_allclose(qpos, env.refs.object_pos[:, 0], atol=1e-12)
    # placed at the pose the prior was conditioned on (o0), the reference's later frames untouched
    assert all(np.min(np.abs(o0[:, :3] - p).max(axis=1)) < 1e-12 for p in qpos)
    np.testing.assert_array_equal(bank.features[:, 1:], to_policy_rate(feats, 30.0, 0.05)[:, 1:])
    env.close()


def test_training_smoke_checkpoints_atomically_and_resumes(tmp_path):
    run = tmp_path / "run"
    cfg = _tiny(iterations=2)
    ckpt = train(cfg, run, progress=False)
    assert ckpt.name == "model_1.pt" and (run / "config.yaml").is_file() and (run / "sim_config.yaml").is_file()
    assert not list(run.glob("*.tmp*"))
    rows = (run / "progress.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("iteration,env_steps")
    header = rows[0].split(",")
    for name in ("learning_rate", "value_loss", "surrogate_loss", "entropy"):  # PPO's own state, per iteration
        col = [float(r.split(",")[header.index(name)]) for r in rows[1:]]
        assert all(np.isfinite(col)), name
    assert float(rows[1].split(",")[header.index("learning_rate")]) > 0
    saved = torch.load(ckpt, weights_only=False)
    assert saved["dsr_config"]["task"] == "bowl" and saved["iter"] == 1
    before = {k: v.clone() for k, v in saved["actor_state_dict"].items()}
    # resume: one more iteration continues from the checkpoint (iteration 2), the progress keeps its rows
    ckpt2 = train(_tiny(iterations=3), run, progress=False)
    assert ckpt2.name == "model_2.pt" and latest_checkpoint(run) == ckpt2
    rows2 = (run / "progress.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows2[1:]] == ["0", "1", "2"]
    after = torch.load(ckpt2, weights_only=False)["actor_state_dict"]
    assert any(not torch.equal(before[k], after[k]) for k in before)  # it trained on
    with pytest.raises(ValueError, match="different config"):
        train(_tiny(iterations=4, seed=5), run, progress=False)


def test_zero_init_actor_output_starts_at_the_reference_and_still_learns(tmp_path):
    """network.zero_init_actor_output: the fresh actor's mean action is exactly 0 (for a residual action,
    kinematic retargeting), and the first PPO update moves it off 0."""
    from dsr.rl.train import TeacherRunner, make_env

    cfg = _tiny(iterations=1, network={"zero_init_actor_output": True})
    env, vec = make_env(cfg)
    runner = TeacherRunner(env, vec, cfg, tmp_path / "probe", progress=False)
    runner.zero_actor_output()
    with torch.inference_mode():
        mean = runner.runner.alg.get_policy()(vec.get_observations())
    assert mean.shape == (4, vec.num_actions) and torch.count_nonzero(mean) == 0
    env.close()
    ckpt = train(cfg, tmp_path / "run", progress=False)
    last_bias = [v for k, v in torch.load(ckpt, weights_only=False)["actor_state_dict"].items()
                 if k.startswith("mlp.") and k.endswith(".bias")][-1]
    assert torch.count_nonzero(last_bias) > 0
    with pytest.raises(RlConfigError, match="zero_init_actor_output"):
        _tiny(network={"zero_init_actor_output": "yes"})


def test_critic_warmup_keeps_a_zero_initialized_actor_at_the_reference(tmp_path):
    """critic_warmup_iterations with network.zero_init_actor_output: during the warm-up only the critic learns,
    so the actor's mean action stays exactly 0 (kinematic retargeting) and its std stays at the initial one."""
    cfg = _tiny(iterations=2, critic_warmup_iterations=2, network={"zero_init_actor_output": True})
    ck = torch.load(train(cfg, tmp_path / "run", progress=False), weights_only=False)
    actor = ck["actor_state_dict"]
    last = sorted(k for k in actor if k.startswith("mlp.") and k.endswith(".weight"))
    last_layer = max(last, key=lambda k: int(k.split(".")[1]))
    assert torch.count_nonzero(actor[last_layer]) == 0
    assert torch.count_nonzero(actor[last_layer.replace("weight", "bias")]) == 0
    stds = {k: v.exp() if "log" in k else v for k, v in actor.items() if k.startswith("distribution.")}
    assert stds and all(torch.allclose(v, torch.tensor(cfg.network.init_noise_std)) for v in stds.values())


def test_training_on_the_device_env_matches_the_host_env(tmp_path):
    """device_env "on" (DeviceDexEnv on the rollout backend, torch kernels) trains as DexEnv does: the same seed
    gives the same first iteration's episodes, returns and reward terms (the envs agree to 1e-9, docs/warp_backend.md;
    the learner sees float32 groups either way)."""
    from dsr.rl.train import make_env, uses_device_env
    from dsr.sim.device_env import DeviceDexEnv

    assert uses_device_env(_tiny(backend="warp")) and not uses_device_env(_tiny())
    assert uses_device_env(_tiny(device_env="on")) and not uses_device_env(_tiny(backend="warp", device_env="off"))
    env, _ = make_env(_tiny(device_env="on"), device_env=True)
    assert isinstance(env, DeviceDexEnv)
    env.close()
    host = (tmp_path / "host", _tiny(iterations=1))
    dev = (tmp_path / "dev", _tiny(iterations=1, device_env="on"))
    rows = {}
    for run, cfg in (host, dev):
        train(cfg, run, progress=False)
        lines = (run / "progress.csv").read_text().strip().splitlines()
        rows[run.name] = dict(zip(lines[0].split(","), lines[1].split(",")))
    skip = {"wall_s", "collect_s", "learn_s"}
    for key, a in rows["host"].items():
        if key not in skip:
            np.testing.assert_allclose(float(rows["dev"][key]), float(a), rtol=1e-4, atol=1e-6, err_msg=key)
    with pytest.raises(RlConfigError, match="device_env"):
        _tiny(device_env="gpu")
    with pytest.raises(RlConfigError, match="device_env"):
        _tiny(device_env="on", action="joint_residual")


def test_eval_harness_counts_trials_and_writes_table(tmp_path):
    from dsr.rl.evaluate import evaluate, load_results, write_tables

    r = evaluate("bowl", "kinematic_retargeting", num_envs=3, trials=2, seeds=[0, 1], profile="tiny",
                 progress=False, sim={"randomization": {"enabled": False}})
    assert r.episodes == 3 * 2 * 2 and 0.0 <= r.sr <= 1.0 and len(r.sr_per_seed) == 2
    assert np.isfinite(r.ote_m) and r.ote_m > 0 and np.isfinite(r.ooe_deg)
    assert list(r.conditions) == ["pos", "angle", "upright", "region", "rest"]  # the bowl's criterion
    assert all(0.0 <= v <= 1.0 for v in r.conditions.values()) and r.sr <= min(r.conditions.values())
    (tmp_path / "r.json").write_text(json.dumps([r.to_json()]))
    md = write_tables(load_results([tmp_path / "r.json"]), tmp_path / "t.md", tmp_path / "t.csv")
    assert "Kinematic retargeting" in md and "bowl SR (%)" in md
    assert "| method | pos | angle | upright | region | rest |" in md
    assert (tmp_path / "t.csv").read_text().splitlines()[1].startswith("bowl,kinematic_retargeting")


def test_the_harness_counts_the_distinct_references_it_scored(tmp_path):
    from dsr.data.demos import make_task_demos
    from dsr.data.io import save_trajectory
    from dsr.rl.evaluate import evaluate, write_tables

    demos = make_task_demos("bowl")
    for k in (1, 2):
        folder = tmp_path / f"d{k}"
        for i in range(k):
            save_trajectory(folder / f"bowl_{i}.npz", demos[i])
        r = evaluate("bowl", "kinematic_retargeting", num_envs=3, trials=2, seeds=[0, 1], profile="tiny",
                     progress=False, references={"source": "data", "data": str(folder)},
                     sim={"randomization": {"enabled": False}})
        assert r.episodes == 12 and r.distinct_references == k  # 12 episodes, but only k different ones
    assert "12 episodes on 2 distinct references" in write_tables([r], tmp_path / "t.md")


def test_tables_refuse_two_results_for_one_cell_and_the_cli_keeps_them_apart(tmp_path):
    """Two teachers of one representation on one task: the writers raise instead of keeping the last one
    silently; distinct_labels (what `dsr rl eval` applies) gives each its own row."""
    from dsr.rl.evaluate import EvalResult, distinct_labels, write_table3, write_tables

    def result(run, sr):
        return EvalResult(task="bowl", method="task_residual", label="task_residual", stage="teacher",
                          ablation="full", sr=sr, ote_m=0.1, ooe_deg=1.0, episodes=400, num_envs=100, trials=2,
                          seeds=[0, 1], checkpoint=f"runs/{run}/model_599.pt")

    a, b = result("bowl_s0", 0.088), result("bowl_std05", 0.448)
    with pytest.raises(ValueError, match="two results.*bowl_s0.*bowl_std05"):
        write_tables([a, b], tmp_path / "t.md")
    with pytest.raises(ValueError, match="stage, adaptation and task"):
        write_table3([a, b], tmp_path / "t3.md")
    md = write_tables(distinct_labels([a, b]), tmp_path / "t.md")
    assert "task_residual (bowl_s0/model_599) | 8.8 |" in md and "task_residual (bowl_std05/model_599) | 44.8 |" in md
    one = distinct_labels([result("bowl_s0", 0.5)])
    assert one[0].label == "task_residual"  # a label nobody else has is left as it is


def test_cli_train_eval_plot(tmp_path, capsys):
    from dsr.cli import main

    run = tmp_path / "r"
    assert main(["rl", "train", "--task", "bowl", "--profile", "tiny", "--iterations", "1", "--num-envs", "2",
                 "--out", str(run), "--no-progress"]) == 0
    with pytest.raises(ValueError, match="--resume"):
        main(["rl", "train", "--task", "bowl", "--profile", "tiny", "--out", str(run), "--no-progress"])
    assert main(["rl", "eval", str(run), "--num-envs", "2", "--trials", "1", "--seeds", "1", "--out",
                 str(tmp_path / "ev"), "--no-progress"]) == 0
    assert "Task-space residual (ours)" in (tmp_path / "ev.md").read_text()
    # --data: every method on a demonstration folder; a missing folder or another source is refused up front
    assert main(["data", "demos", "--out", str(tmp_path / "d"), "--task", "bowl"]) == 0
    assert main(["rl", "eval", str(run), "--data", str(tmp_path / "d" / "demos"), "--num-envs", "2", "--trials", "1",
                 "--seeds", "1", "--out", str(tmp_path / "evd"), "--no-progress"]) == 0
    assert "Task-space residual (ours)" in (tmp_path / "evd.md").read_text()
    with pytest.raises(ValueError, match="--data: expected a folder"):
        main(["rl", "eval", str(run), "--data", str(tmp_path / "nope"), "--no-progress"])
    with pytest.raises(ValueError, match="--data: .* not --references bank"):
        main(["rl", "eval", str(run), "--data", str(tmp_path / "d"), "--references", "bank", "--no-progress"])
    # --bank means the bank source: a run trained on other references is scored on the bank's (here one), not its own
    from dsr.io_utils import atomic_save_npz
    from dsr.rl.references import initial_o0

    demo = DataSampler("bowl", 1 / 30.0).features[2]
    bank = tmp_path / "bank.npz"
    atomic_save_npz(bank, o0=initial_o0("bowl", np.random.default_rng(1), 1), features=demo[None],
                    fps=np.float64(30.0))
    for extra, name in (([], "own"), (["--bank", str(bank)], "bank")):
        assert main(["rl", "eval", str(run), *extra, "--num-envs", "4", "--trials", "1", "--seeds", "1",
                     "--out", str(tmp_path / name), "--no-progress"]) == 0
    own, banked = (json.loads((tmp_path / f"{n}.json").read_text())[0] for n in ("own", "bank"))
    assert int(banked["distinct_references"]) == 1 < int(own["distinct_references"])
    with pytest.raises(ValueError, match="--bank: expected a bank .npz file"):
        main(["rl", "eval", str(run), "--bank", str(tmp_path / "none.npz"), "--no-progress"])
    with pytest.raises(ValueError, match="--bank: .* not --references data"):
        main(["rl", "eval", str(run), "--bank", str(bank), "--references", "data", "--no-progress"])
    # one run twice for one Table 3 cell: refused before anything is evaluated or written
    with pytest.raises(ValueError, match="--table3: .* both the teacher 'full' of bowl"):
        main(["rl", "eval", str(run), str(run / "model_0.pt"), "--table3", "--out", str(tmp_path / "t3"),
              "--no-progress"])
    assert not (tmp_path / "t3.json").exists()
    with pytest.raises(ValueError, match="--threads: expected an integer >= 1"):
        main(["rl", "eval", str(run), "--threads", "0", "--no-progress"])
    with pytest.raises(ValueError, match="--seeds: expected an integer >= 1, got 0"):
        main(["rl", "eval", str(run), "--seeds", "0", "--no-progress"])
    before = torch.get_num_threads()
    assert main(["rl", "eval", str(run), "--threads", "2", "--num-envs", "2", "--trials", "1", "--seeds", "1",
                 "--no-progress"]) == 0 and torch.get_num_threads() == 2
    torch.set_num_threads(before)
    assert main(["rl", "plot", str(run), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 1000
    assert main(["rl", "plot", str(run), str(run), "--labels", "a", "b", "--diagnostics",
                 "--out", str(tmp_path / "d.png")]) == 0
    assert (tmp_path / "d.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="labels: expected 2, got 1"):
        main(["rl", "plot", str(run), str(run), "--labels", "a", "--diagnostics", "--out", str(tmp_path / "e.png")])


def _rigid(x, R, p, frames):
    """Features x (T, 93) with the wrist and object poses of ``frames`` moved by the world transform (R, p)."""
    from dsr import kernels
    from dsr.data.features import FEATURE_SLICES as FS

    y = x.copy()
    for k in ("wrist", "object"):
        rot = kernels.rot6d_to_matrix(np.ascontiguousarray(x[frames, FS[f"{k}_rot6d"]]))
        y[frames, FS[f"{k}_pos"]] = x[frames, FS[f"{k}_pos"]] @ R.T + p
        y[frames, FS[f"{k}_rot6d"]] = kernels.matrix_to_rot6d(np.ascontiguousarray(R @ rot))
    return y


def test_anchor_to_rest_undoes_a_rigid_drift_of_the_sample_from_the_hand_arrival_on():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from dsr import kernels
    from dsr.rl.references import anchor_to_rest, task_object_radius

    demo = DataSampler("bowl", 0.05).features[0]
    radius = task_object_radius("bowl")
    unchanged = anchor_to_rest(demo[None], radius)[0]  # the demo's object rests until the grasp
    np.testing.assert_allclose(unchanged[25:], demo[25:], atol=1e-9)

    @settings(max_examples=15, deadline=None)
    @given(st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3), st.floats(-0.3, 0.3))
    def check(shift, yaw):
        R = kernels.axis_angle_to_matrix(np.array([[0.0, 0.0, yaw]]))[0]
        p = np.array(shift) + demo[0, 9:12] - R @ demo[0, 9:12]
        drifted = _rigid(demo, R, p, slice(1, None))  # frame 0 stays at o0, as the samplers set it
        fixed = anchor_to_rest(drifted[None], radius)[0]
        from dsr.data.features import FEATURE_SLICES as FS
        from dsr.sim.reference import FINGERTIP_KEYPOINTS

        rot = kernels.rot6d_to_matrix(np.ascontiguousarray(demo[:, FS["wrist_rot6d"]]))
        tips = np.einsum("tij,tkj->tki", rot, demo[:, FS["keypoints"]].reshape(-1, 25, 3)[:, FINGERTIP_KEYPOINTS])
        tips += demo[:, None, FS["wrist_pos"]]
        t_a = int(np.argmax(np.linalg.norm(tips - demo[:, None, FS["object_pos"]], axis=2).min(1) < radius + 0.05))
        np.testing.assert_allclose(fixed[t_a:], demo[t_a:], atol=1e-9)  # the sample's grasp onto the real object
        np.testing.assert_allclose(fixed[:t_a + 1, FS["object_pos"]], demo[:t_a + 1, FS["object_pos"]], atol=1e-12)
        np.testing.assert_array_equal(fixed[:, FS["keypoints"]], drifted[:, FS["keypoints"]])

    check()
    with pytest.raises(ValueError, match="features"):
        anchor_to_rest(demo, radius)


def test_bad_anchor_flag_names_the_key():
    with pytest.raises(RlConfigError, match=r"references\.anchor"):
        load_rl_config("tiny", references={"anchor": "yes"})


def test_evaluation_scores_whole_episodes_and_merges_sim_sections():
    from dsr.rl.evaluate import _eval_sim_overrides

    base = {"physics": {"object_deviation_limit": 0.1, "substeps": 6}, "randomization": {"enabled": True}}
    out = _eval_sim_overrides(base, {"randomization": {"enabled": False}, "max_episode_steps": 7})
    assert out["physics"] == {"object_deviation_limit": 0.0, "substeps": 6}
    assert out["randomization"] == {"enabled": False} and out["max_episode_steps"] == 7
    assert base["physics"]["object_deviation_limit"] == 0.1  # the run's own config is left alone


def test_fine_tuning_starts_from_the_checkpoint_and_the_randomization_ramp_follows_its_schedule(tmp_path, monkeypatch):
    from dsr.rl.train import TeacherRunner

    src = train(_tiny(iterations=1), tmp_path / "src", progress=False)
    start = torch.load(src, weights_only=False)["actor_state_dict"]
    seen = {}
    real = TeacherRunner.learn

    def spy(self, iterations):  # the weights the first fine-tuning iteration starts from, and the ramp
        seen["actor"] = {k: v.clone() for k, v in self.runner.alg._raw_actor.state_dict().items()}
        seen["strength"] = [self.randomization_strength(i) for i in range(6)]
        seen["at_start"] = self.env.randomizer.strength
        return real(self, iterations)

    monkeypatch.setattr(TeacherRunner, "learn", spy)
    cfg = _tiny(iterations=1, init_checkpoint=str(src), randomization_ramp_start=1, randomization_ramp_iterations=2,
                sim={"randomization": {"enabled": True}})
    train(cfg, tmp_path / "ft", progress=False)
    assert all(torch.equal(seen["actor"][k], start[k]) for k in start)
    assert seen["strength"] == [0.0, 0.0, 0.5, 1.0, 1.0, 1.0] and seen["at_start"] == 0.0
    with pytest.raises(RlConfigError, match="init_checkpoint"):
        _tiny(init_checkpoint=str(tmp_path / "missing.pt"))
    with pytest.raises(RlConfigError, match="randomization_ramp_iterations"):
        _tiny(randomization_ramp_iterations=-1)


def test_a_shipped_teacher_fine_tunes_with_a_fresh_critic_a_new_std_and_a_frozen_actor_warm_up(tmp_path, monkeypatch):
    from dsr.assets import strip_checkpoint
    from dsr.rl.train import TeacherRunner

    src = train(_tiny(iterations=1), tmp_path / "src", progress=False)
    shipped = strip_checkpoint(src, tmp_path / "shipped.pt", "teacher")
    assert "critic_state_dict" not in torch.load(shipped, weights_only=False)
    seen = []
    real = TeacherRunner.set_curricula

    def spy(self, iteration):  # the actor that each iteration's rollouts and update start from
        real(self, iteration)
        alg = self.runner.alg
        seen.append(({k: v.clone() for k, v in alg._raw_actor.state_dict().items() if "normalizer" not in k},
                     {k: v.clone() for k, v in alg._raw_critic.state_dict().items() if "normalizer" not in k}))

    monkeypatch.setattr(TeacherRunner, "set_curricula", spy)
    cfg = _tiny(iterations=4, init_checkpoint=str(shipped), init_action_std=0.3, critic_warmup_iterations=2)
    train(cfg, tmp_path / "ft", progress=False)
    actors, critics = zip(*seen)  # set_curricula(0) before iteration 0, then (i + 1) after iteration i
    assert torch.allclose(actors[0]["distribution.std_param"], torch.full_like(actors[0]["distribution.std_param"], 0.3))
    assert all(torch.equal(actors[2][k], actors[0][k]) for k in actors[0])  # frozen through iterations 0-1
    assert not all(torch.equal(critics[2][k], critics[0][k]) for k in critics[0])  # the critic learned
    assert not all(torch.equal(actors[4][k], actors[2][k]) for k in actors[0])  # the actor thawed at 2
    with pytest.raises(RlConfigError, match="init_action_std"):
        _tiny(init_action_std=float("nan"))
    with pytest.raises(RlConfigError, match="critic_warmup_iterations"):
        _tiny(critic_warmup_iterations=-1)
    with pytest.raises(ValueError, match="ablation"):
        train(_tiny(iterations=1, init_checkpoint=str(shipped)), tmp_path / "nc", ablation="no_contact",
              progress=False)


@pytest.fixture(scope="module")
def tiny_full_teacher(tmp_path_factory):
    """A 2-iteration Full teacher without randomization (the source of the fold and blind tests)."""
    return train(_tiny(iterations=2), tmp_path_factory.mktemp("full") / "src", progress=False)


def test_a_full_teacher_starts_a_no_dynamics_run_that_acts_exactly_as_it_does(tiny_full_teacher, tmp_path,
                                                                             monkeypatch):
    """Without randomization e is constant, so folding its first-layer response into the bias is exact."""
    from dsr.rl.evaluate import load_policy
    from dsr.rl.train import TeacherRunner

    src, seen, real = tiny_full_teacher, {}, TeacherRunner.learn

    def spy(self, iterations):
        obs = self.vec_env.get_observations()
        seen["folded"] = self.runner.alg.get_policy()(obs).detach()
        seen["full"] = load_policy(src, self.vec_env)(obs).detach()
        seen["critic"] = (self.runner.alg.critic(obs).detach(), load_critic(src, self)(obs).detach())
        return real(self, iterations)

    def load_critic(path, runner):  # the source's critic on this run's environment
        import contextlib
        import io

        from rsl_rl.runners import OnPolicyRunner

        from dsr.rl.train import ppo_train_cfg

        ck = torch.load(path, weights_only=False)
        with contextlib.redirect_stdout(io.StringIO()):
            full = OnPolicyRunner(runner.vec_env, ppo_train_cfg(runner.cfg, "full"), log_dir=None, device="cpu")
        full.alg.critic.load_state_dict(ck["critic_state_dict"])
        return full.alg.critic

    monkeypatch.setattr(TeacherRunner, "learn", spy)
    train(_tiny(iterations=1, init_checkpoint=str(src)), tmp_path / "nd", ablation="no_dynamics", progress=False)
    ck = torch.load(latest_checkpoint(tmp_path / "nd"), weights_only=False)
    assert ck["dsr_ablation"] == "no_dynamics"
    assert not any(k.startswith("intrinsic_encoder.") for k in ck["actor_state_dict"])
    assert seen["folded"].shape == seen["full"].shape
    assert torch.allclose(seen["folded"], seen["full"], atol=1e-5)
    assert torch.allclose(*seen["critic"], atol=1e-4)
    with pytest.raises(ValueError, match="ablation"):  # the other ablation has no exact fold
        train(_tiny(iterations=1, init_checkpoint=str(src)), tmp_path / "nc", ablation="no_contact", progress=False)


def test_fold_intrinsics_matches_the_full_network_and_checks_the_shape_of_e():
    from rsl_rl.modules import MLP

    from dsr.rl.models import fold_intrinsics

    torch.manual_seed(0)
    mlp, encoder = MLP(3 + 4 + 2, 5, [6], "elu"), MLP(4, 3, [8], "elu")
    mean, std = torch.randn(1, 10), torch.rand(1, 10) + 0.5
    state = {"obs_normalizer._mean": mean, "obs_normalizer._var": std ** 2, "obs_normalizer._std": std,
             "obs_normalizer.count": torch.tensor(7)}
    state.update({f"mlp.{k}": v for k, v in mlp.state_dict().items()})
    state.update({f"intrinsic_encoder.{k}": v for k, v in encoder.state_dict().items()})
    x = torch.randn(20, 10)
    e = torch.randn(4)
    x[:, 3:7] = e  # e is columns 3-6 of the observation
    n = (x - mean) / (std + 1e-2)
    full = mlp(torch.cat([n[:, :3], encoder(n[:, 3:7]), n[:, 7:]], dim=-1))
    folded = fold_intrinsics(state, e, (3, 7), encoder)
    small = MLP(6 + 3 - 3, 5, [6], "elu")
    small.load_state_dict({k[4:]: v for k, v in folded.items() if k.startswith("mlp.")})
    keep = [c for c in range(10) if not 3 <= c < 7]
    nk = (x[:, keep] - folded["obs_normalizer._mean"]) / (folded["obs_normalizer._std"] + 1e-2)
    assert torch.allclose(small(nk), full, atol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        fold_intrinsics(state, torch.zeros(3), (3, 7), encoder)


def test_a_blinded_full_teacher_ignores_e_and_acts_as_its_source_at_the_initial_e(tiny_full_teacher, tmp_path,
                                                                                 monkeypatch):
    from dsr.rl.evaluate import load_policy
    from dsr.rl.train import TeacherRunner

    src, seen, real = tiny_full_teacher, {}, TeacherRunner.learn

    def spy(self, iterations):
        obs = self.vec_env.get_observations()
        policy = self.runner.alg.get_policy()
        seen["blind"], seen["source"] = policy(obs).detach(), load_policy(src, self.vec_env)(obs).detach()
        moved = obs.clone()
        moved["e"] = obs["e"] + torch.randn_like(obs["e"])
        seen["moved"] = policy(moved).detach()
        seen["critic"] = (self.runner.alg.critic(obs).detach(), self.runner.alg.critic(moved).detach())
        seen["e_std"] = self.runner.alg._raw_actor.obs_normalizer._std[0, :8].clone()
        return real(self, iterations)

    monkeypatch.setattr(TeacherRunner, "learn", spy)
    train(_tiny(iterations=1, init_checkpoint=str(src), init_blind_intrinsics=True), tmp_path / "blind",
          progress=False)
    assert torch.allclose(seen["blind"], seen["source"], atol=1e-5)
    assert torch.allclose(seen["moved"], seen["blind"], atol=1e-6)
    assert torch.allclose(*seen["critic"], atol=1e-6)
    assert torch.all(seen["e_std"] == 1.0)  # randomization off: no range, unit scale
    train(_tiny(iterations=1, init_checkpoint=str(src), init_blind_intrinsics=True,
                sim={"randomization": {"enabled": True}}), tmp_path / "blind_dr", progress=False)
    lo, hi = load_rl_config("tiny").sim.get("randomization", {}).get("object_mass", (0.1, 1.0))
    assert seen["e_std"][0].item() == pytest.approx((hi - lo) / np.sqrt(12.0), rel=1e-6)  # Table 9's mass range
    assert torch.allclose(seen["moved"], seen["blind"], atol=1e-6)
    with pytest.raises(ValueError, match="init_blind_intrinsics"):
        train(_tiny(iterations=1, init_checkpoint=str(src), init_blind_intrinsics=True), tmp_path / "nd",
              ablation="no_dynamics", progress=False)


def test_the_penalty_curriculum_reweights_the_reward_on_its_schedule(tmp_path, monkeypatch):
    import dataclasses

    from dsr.kernels.reward import RewardParams
    from dsr.rl.train import TeacherRunner, make_env

    # the env's reward with w_penalty 0 is the full reward minus 0.1 (p_col + p_reg), term for term the same
    # (the device env too: its torch reward follows the same call)
    cfg = _tiny(num_envs=3)
    envs = [make_env(cfg)[0], make_env(cfg)[0], make_env(cfg, device_env=True)[0]]
    for e in envs[1:]:
        e.set_reward_params(dataclasses.replace(RewardParams(), w_penalty=0.0))
    rng = np.random.default_rng(0)
    for _ in range(25):
        a = rng.uniform(-1, 1, (3, envs[0].num_actions))
        (_, full, _, info_full), (_, free, _, info_free) = (e.step(a) for e in envs[:2])
        np.testing.assert_allclose(info_free["reward_terms"], info_full["reward_terms"], atol=1e-12)
        t = info_full["reward_terms"]
        np.testing.assert_allclose(free, full - 0.1 * (t[:, 4] + t[:, 5]), atol=1e-9)
        np.testing.assert_allclose(envs[2].step(torch.as_tensor(a))[1].numpy(), free, atol=1e-9)
    seen = []
    real = TeacherRunner.set_curricula

    def spy(self, iteration):
        real(self, iteration)
        seen.append((iteration, self.env.reward_fn.params.w_penalty))

    monkeypatch.setattr(TeacherRunner, "set_curricula", spy)
    train(_tiny(iterations=4, penalty_ramp_start=1, penalty_ramp_iterations=2), tmp_path / "r", progress=False)
    assert seen == [(0, 0.0), (1, 0.0), (2, 0.05), (3, 0.1), (4, 0.1)]
    rows = (tmp_path / "r" / "progress.csv").read_text().splitlines()
    assert len(rows) == 5  # the logged reward_per_step uses each iteration's weights (TeacherRunner._record)
    with pytest.raises(RlConfigError, match="penalty_ramp_iterations"):
        _tiny(penalty_ramp_iterations=-2)


def test_randomize_only_samples_its_terms_and_pins_the_rest_to_the_nominal_model(tiny_full_teacher):
    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.sensitivity import nominal_parameters, randomize_only
    from dsr.rl.train import make_env
    from dsr.sim.randomization import PARAM_NAMES

    nominal = nominal_parameters(tiny_full_teacher)
    assert nominal["object_scale"] == 1.0 and nominal["object_mass"] > 0
    base = torch.load(tiny_full_teacher, map_location="cpu", weights_only=False)["dsr_config"]
    for terms in ((), ("object_mass", "robot_static_friction")):
        d = {**base, "num_envs": 6, "sim": {**base["sim"], "randomization": randomize_only(terms, nominal)}}
        env, _ = make_env(rl_config_from_dict(d, "test"))
        p = env.randomizer.params
        for name in PARAM_NAMES:
            varies = np.ptp(np.asarray(p[name]).reshape(6, -1), axis=0).max() > 0
            assert varies == (name in terms), name
            if name not in terms:
                np.testing.assert_allclose(p[name], np.broadcast_to(env.randomizer.nominal[name], p[name].shape))
        if not terms:  # every range pinned: the instance models are the nominal model
            m = env.backend.instance_model(3)
            np.testing.assert_array_equal(m.body_mass, env.model.body_mass)
            np.testing.assert_array_equal(m.geom_friction, env.model.geom_friction)
        env.close()
    with pytest.raises(ValueError, match="unknown Table 9 terms.*object_weight"):
        randomize_only(("object_weight",), nominal)


def test_cli_sensitivity_writes_a_row_per_group(tiny_full_teacher, tmp_path, monkeypatch):
    from dsr.cli import main

    out = tmp_path / "sens"
    assert main(["rl", "sensitivity", str(tiny_full_teacher), "--groups", "object_mass,gravity", "--num-envs", "2",
                 "--trials", "1", "--out", str(out), "--no-progress"]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())
    assert [r["label"] for r in rows] == ["nominal", "object_mass", "gravity", "all"]
    assert all(r["episodes"] == 2 for r in rows)
    md = out.with_suffix(".md").read_text()
    assert "| object_mass |" in md and out.with_suffix(".png").stat().st_size > 0
    assert out.with_suffix(".csv").read_text().splitlines()[0] == "label,sr,ote_m,ooe_deg,episodes"
    # the same override in dsr rl eval reaches the instance models' contact sides
    from dsr.rl import evaluate as ev

    seen, real = {}, ev._eval_sim_overrides
    monkeypatch.setattr(ev, "_eval_sim_overrides", lambda base, sim: seen.setdefault("sim", real(base, sim)))
    assert main(["rl", "eval", str(tiny_full_teacher), "--randomization", "on", "--contact-combine", "average",
                 "--num-envs", "2", "--trials", "1", "--seeds", "1", "--no-progress"]) == 0
    assert seen["sim"]["randomization"] == {**seen["sim"]["randomization"], "enabled": True, "contact_combine": "average"}
    with pytest.raises(ValueError, match="--groups: unknown term groups.*masss"):
        main(["rl", "sensitivity", str(tiny_full_teacher), "--groups", "masss", "--no-progress"])


def test_term_sensitivity_pins_every_term_outside_its_row_and_can_sample_table9s_ranges(tiny_full_teacher,
                                                                                      monkeypatch):
    from dsr.rl import evaluate as ev
    from dsr.rl.sensitivity import term_sensitivity
    from dsr.sim.config import PARAM_NAMES

    seen = []
    monkeypatch.setattr(ev, "evaluate", lambda *a, label="", sim=None, **k: seen.append((label, sim["randomization"])))
    for table9, extra, expect in ((False, {}, None), (True, {}, [0.1, 1.0]), (True, {"object_mass": [0.3, 0.35]}, [0.3, 0.35])):
        seen.clear()
        term_sensitivity(tiny_full_teacher, groups=["object_mass"], progress=False, table9_ranges=table9,
                         sim={"randomization": {"contact_combine": "average", **extra}})
        rows = dict(seen)
        assert list(rows) == ["nominal", "object_mass", "all"]
        assert all(r["enabled"] and r["contact_combine"] == "average" for r in rows.values())
        # the row's own terms: the run's ranges (left to the run's config), Table 9's, or the caller's explicit ones
        assert rows["object_mass"].get("object_mass") == expect
        for p in set(PARAM_NAMES) - {"object_mass"}:  # every other term pinned: a zero-width range
            assert rows["object_mass"][p][0] == rows["object_mass"][p][1]
        assert rows["nominal"]["object_mass"][0] == rows["nominal"]["object_mass"][1]


def test_select_checkpoint_picks_the_best_validation_score(tmp_path, monkeypatch):
    """select_checkpoint: the highest SR wins, then the lower OTE, then the earlier iteration; every checkpoint
    is scored on the given references, in iteration order."""
    import dsr.rl.evaluate as ev

    run = tmp_path / "run"
    run.mkdir()
    for i in (0, 50, 100, 150):
        (run / f"model_{i}.pt").write_bytes(b"")
    score = {0: (0.5, 0.02), 50: (0.8, 0.03), 100: (0.8, 0.01), 150: (0.8, 0.01)}
    seen = []

    def fake_evaluate(task, method, checkpoint=None, references=None, **kw):
        i = int(Path(checkpoint).stem.split("_")[1])
        seen.append((i, references))
        sr, ote = score[i]
        return ev.EvalResult(task="bowl", method="task_residual", sr=sr, ote_m=ote, ooe_deg=1.0, episodes=10,
                             num_envs=10, trials=1, seeds=[0], sr_per_seed=[sr], checkpoint=str(checkpoint))

    monkeypatch.setattr(ev, "evaluate", fake_evaluate)
    refs = {"source": "data", "data": "VAL"}
    best, scores = ev.select_checkpoint(run, refs, progress=False)
    assert best == run / "model_100.pt"
    assert [i for i, _ in seen] == [0, 50, 100, 150] and all(r == refs for _, r in seen)
    assert [s.sr for s in scores] == [0.5, 0.8, 0.8, 0.8]
    with pytest.raises(FileNotFoundError, match="no model_"):
        ev.select_checkpoint(tmp_path, refs)


def test_cli_select_scores_every_checkpoint_and_writes_selection(tmp_path):
    from dsr.cli import main

    run = tmp_path / "r"
    train(_tiny(iterations=2, save_interval=1), run, progress=False)
    assert main(["data", "demos", "--out", str(tmp_path / "d"), "--task", "bowl"]) == 0
    val = str(tmp_path / "d" / "demos")
    assert main(["rl", "select", str(run), "--data", val, "--num-envs", "2", "--no-progress"]) == 0
    sel = json.loads((run / "selection.json").read_text())
    assert [Path(s["checkpoint"]).name for s in sel["scores"]] == ["model_0.pt", "model_1.pt"]
    assert Path(sel["best"]).name in ("model_0.pt", "model_1.pt") and sel["references"]["data"] == val
    assert max(s["sr"] for s in sel["scores"]) == next(s["sr"] for s in sel["scores"] if s["checkpoint"] == sel["best"])
    with pytest.raises(ValueError, match="give the validation references"):
        main(["rl", "select", str(run), "--no-progress"])
    with pytest.raises(ValueError, match="expected a teacher run folder"):
        main(["rl", "select", str(tmp_path / "nope"), "--data", val, "--no-progress"])
    with pytest.raises(ValueError, match="--trials: expected an integer >= 1, got 0"):
        main(["rl", "select", str(run), "--data", val, "--trials", "0", "--no-progress"])
