"""The teacher (dsr.rl): config validation, the actor's intrinsic encoder, a PPO smoke run with atomic checkpoints
and resume, fine-tuning and its curricula, and the teacher's command line (train, eval, plot)."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from dsr.references import DataSampler
from dsr.rl.config import RlConfigError, load_rl_config, make_sim_config
from dsr.rl.models import TeacherModel
from dsr.rl.train import ablation_groups, latest_checkpoint, ppo_train_cfg, train
from tests.conftest import REPO_ROOT
from tests.conftest import tiny_rl_config as _tiny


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


@pytest.mark.parametrize("profile", sorted(f.stem for f in (REPO_ROOT / "configs" / "rl").glob("*.yaml")))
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


def test_training_smoke_checkpoints_atomically_and_resumes(tmp_path):
    run = tmp_path / "run"
    cfg = _tiny(iterations=2)
    ckpt = train(cfg, run, progress=False)
    assert ckpt.name == "model_1.pt" and (run / "config.yaml").is_file() and (run / "sim_config.yaml").is_file()
    assert not list(run.glob("*.tmp*"))
    rows = (run / "progress.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("iteration,env_steps")
    header = rows[0].split(",")
    for name in ("learning_rate", "value_loss", "surrogate_loss", "entropy", "policy_kl"):  # PPO's state
        col = [float(r.split(",")[header.index(name)]) for r in rows[1:]]
        assert all(np.isfinite(col)), name
    kl = [float(r.split(",")[header.index("policy_kl")]) for r in rows[1:]]
    assert all(k > 0 for k in kl), kl  # every iteration's update moved the policy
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


def test_a_wall_clock_budget_ends_training_with_a_checkpoint_and_the_run_resumes(tmp_path, capsys):
    from dsr.cli import main

    run = tmp_path / "run"
    # the budget is spent by the end of the first iteration: it is checkpointed, progress.csv has its row
    assert main(["rl", "train", "--task", "bowl", "--profile", "tiny", "--iterations", "50", "--num-envs", "4",
                 "--out", str(run), "--no-progress", "--max-wall-s", "0.001"]) == 0
    assert "stopped after iteration 0: the wall-clock budget of 0.001 s is spent" in capsys.readouterr().out
    assert latest_checkpoint(run).name == "model_0.pt"
    rows = (run / "progress.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0"]
    assert "max_wall" not in (run / "config.yaml").read_text()  # a stop condition of the process, not the run's
    # the run resumes without the budget, up to its iterations (the one key a resume may change)
    ckpt = train(load_rl_config(run / "config.yaml", iterations=2), run, progress=False)
    assert ckpt.name == "model_1.pt"
    with pytest.raises(ValueError, match="max_wall_s: expected > 0"):
        train(_tiny(iterations=1), tmp_path / "bad", progress=False, max_wall_s=0.0)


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


def test_training_on_the_warp_kernel_set_matches_the_host_env(tmp_path):
    """device_kernels "warp" builds the device env on the fused Warp kernel set, and its first iteration's
    episodes, returns and reward terms are the host env's (float64 parity, docs/warp_backend.md)."""
    pytest.importorskip("warp")
    from dsr.rl.train import make_env
    from dsr.sim.warp_kernel_set import WarpKernels

    env, _ = make_env(_tiny(device_env="on", device_kernels="warp"), device_env=True)
    assert isinstance(env.kernels, WarpKernels)
    env.close()
    rows = {}
    for name, cfg in (("host", _tiny(iterations=1)), ("warp", _tiny(iterations=1, device_env="on",
                                                                      device_kernels="warp"))):
        train(cfg, tmp_path / name, progress=False)
        lines = (tmp_path / name / "progress.csv").read_text().strip().splitlines()
        rows[name] = dict(zip(lines[0].split(","), lines[1].split(",")))
    for key, a in rows["host"].items():
        if key not in {"wall_s", "collect_s", "learn_s"}:
            np.testing.assert_allclose(float(rows["warp"][key]), float(a), rtol=1e-4, atol=1e-6, err_msg=key)
    with pytest.raises(RlConfigError, match="device_kernels"):
        _tiny(device_kernels="cuda")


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
    from dsr.references import initial_o0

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


def test_plot_takes_an_x_axis_and_progress_csv_files(tmp_path, monkeypatch):
    """`dsr rl plot --x wall_s`: training success against wall-clock minutes (the time-to-success figure), from a
    run folder or a progress.csv file itself."""
    import matplotlib.pyplot as plt

    from dsr.cli import main
    from dsr.rl.plots import plot_training_curves, plot_training_diagnostics

    run = tmp_path / "run"
    run.mkdir()
    (run / "progress.csv").write_text("iteration,env_steps,wall_s,success_rate,reward_per_step\n"
                                      "0,100,60,0.0,1.0\n1,200,120,0.5,2.0\n2,300,240,1.0,3.0\n")
    csv = tmp_path / "hammer_teacher.csv"
    csv.write_text((run / "progress.csv").read_text())
    figures = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figures.append(fig), close(fig)))
    for x, xs, label in (("env_steps", [100, 200, 300], "env steps"), ("iteration", [0, 1, 2], "iteration"),
                         ("wall_s", [1, 2, 4], "wall-clock time [min]")):
        plot_training_curves([run, csv], tmp_path / f"{x}.png", x=x, smooth=1)
        success = figures.pop().axes[1]
        assert success.get_xlabel() == label
        assert [ln.get_label() for ln in success.lines] == ["run", "hammer_teacher"]
        for ln in success.lines:
            assert list(ln.get_xdata()) == xs and list(ln.get_ydata()) == [0.0, 0.5, 1.0]
    plot_training_diagnostics([run / "progress.csv"], tmp_path / "d.png", x="wall_s")
    assert figures.pop().axes[0].get_xlabel() == "wall-clock time [min]"
    with pytest.raises(ValueError, match="x: expected one of"):
        plot_training_curves([run], tmp_path / "bad.png", x="epoch")
    assert main(["rl", "plot", str(run), str(csv), "--x", "wall_s", "--out", str(tmp_path / "cli.png")]) == 0
    assert figures.pop().axes[1].get_xlabel() == "wall-clock time [min]"
    assert (tmp_path / "cli.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        main(["rl", "plot", str(run), "--x", "epoch", "--out", str(tmp_path / "e.png")])


def test_bad_anchor_flag_names_the_key():
    with pytest.raises(RlConfigError, match=r"references\.anchor"):
        load_rl_config("tiny", references={"anchor": "yes"})


def test_fine_tuning_starts_from_the_checkpoint_and_the_randomization_ramp_follows_its_schedule(tmp_path, monkeypatch):
    from dsr.rl.train import TeacherRunner

    src = train(_tiny(iterations=1), tmp_path / "src", progress=False)
    start = torch.load(src, weights_only=False)["actor_state_dict"]
    seen = {}
    real = TeacherRunner.learn

    def spy(self, iterations, **kw):  # the weights the first fine-tuning iteration starts from, and the ramp
        seen["actor"] = {k: v.clone() for k, v in self.runner.alg._raw_actor.state_dict().items()}
        seen["strength"] = [self.randomization_strength(i) for i in range(6)]
        seen["at_start"] = self.env.randomizer.strength
        return real(self, iterations, **kw)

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


def test_a_full_teacher_starts_a_no_dynamics_run_that_acts_exactly_as_it_does(tiny_full_teacher, tmp_path,
                                                                             monkeypatch):
    """Without randomization e is constant, so folding its first-layer response into the bias is exact."""
    from dsr.evaluation.harness import load_policy
    from dsr.rl.train import TeacherRunner

    src, seen, real = tiny_full_teacher, {}, TeacherRunner.learn

    def spy(self, iterations, **kw):
        obs = self.vec_env.get_observations()
        seen["folded"] = self.runner.alg.get_policy()(obs).detach()
        seen["full"] = load_policy(src, self.vec_env)(obs).detach()
        seen["critic"] = (self.runner.alg.critic(obs).detach(), load_critic(src, self)(obs).detach())
        return real(self, iterations, **kw)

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
    from dsr.evaluation.harness import load_policy
    from dsr.rl.train import TeacherRunner

    src, seen, real = tiny_full_teacher, {}, TeacherRunner.learn

    def spy(self, iterations, **kw):
        obs = self.vec_env.get_observations()
        policy = self.runner.alg.get_policy()
        seen["blind"], seen["source"] = policy(obs).detach(), load_policy(src, self.vec_env)(obs).detach()
        moved = obs.clone()
        moved["e"] = obs["e"] + torch.randn_like(obs["e"])
        seen["moved"] = policy(moved).detach()
        seen["critic"] = (self.runner.alg.critic(obs).detach(), self.runner.alg.critic(moved).detach())
        seen["e_std"] = self.runner.alg._raw_actor.obs_normalizer._std[0, :8].clone()
        return real(self, iterations, **kw)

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
    # the same profile starts a w/o dynamics run from the fold at the same e: the blinded Full run's start
    train(_tiny(iterations=1, init_checkpoint=str(src), init_blind_intrinsics=True), tmp_path / "nd",
          ablation="no_dynamics", progress=False)
    assert torch.allclose(seen["blind"], seen["source"], atol=1e-5)


def test_an_actor_learning_rate_of_its_own_moves_the_actor_alone_and_survives_a_resume(tiny_full_teacher,
                                                                                     tmp_path, monkeypatch):
    from dsr.rl.train import TeacherRunner

    seen, real = {}, TeacherRunner.learn

    def spy(self, iterations, **kw):
        alg = self.runner.alg
        seen["groups"] = [(g.get("name"), g["lr"], len(g["params"])) for g in alg.optimizer.param_groups]
        seen["n"] = (len(list(alg.actor.parameters())), len(list(alg.critic.parameters())))
        before = [p.detach().clone() for p in (*alg.actor.parameters(), *alg.critic.parameters())]
        out = real(self, iterations, **kw)
        after = [p.detach() for p in (*alg.actor.parameters(), *alg.critic.parameters())]
        moved = [float((a - b).abs().max()) for a, b in zip(after, before)]
        seen["actor_moved"], seen["critic_moved"] = max(moved[:seen["n"][0]]), max(moved[seen["n"][0]:])
        return out

    monkeypatch.setattr(TeacherRunner, "learn", spy)
    cfg = _tiny(iterations=2, init_checkpoint=str(tiny_full_teacher), critic_warmup_iterations=0,
                ppo={"schedule": "fixed", "actor_learning_rate": 1e-10})
    train(cfg, tmp_path / "run", progress=False)
    n_actor, n_critic = seen["n"]
    groups = [("critic", cfg.ppo.learning_rate, n_critic), ("actor", 1e-10, n_actor)]
    assert seen["groups"] == groups
    assert seen["critic_moved"] > 1e-5 and seen["actor_moved"] < 1e-7  # Adam's step is about lr per update
    train(dataclasses.replace(cfg, iterations=3), tmp_path / "run", progress=False)  # resumes the run
    assert seen["groups"] == groups
    with pytest.raises(RlConfigError, match=r"ppo\.actor_learning_rate.*schedule: fixed"):
        _tiny(ppo={"actor_learning_rate": 1e-5})  # the adaptive schedule sets one rate for every parameter
    with pytest.raises(RlConfigError, match=r"ppo\.actor_learning_rate"):
        _tiny(ppo={"schedule": "fixed", "actor_learning_rate": -1.0})


def test_a_fine_tune_starts_from_a_run_folder_and_init_critic_false_starts_it_as_a_shipped_copy(tiny_full_teacher,
                                                                                            tmp_path, monkeypatch):
    from dsr.assets import strip_checkpoint
    from dsr.rl.train import TeacherRunner, train_teacher

    starts, real = [], TeacherRunner.learn

    def spy(self, iterations, **kw):
        starts.append({k: v.detach().clone() for k, v in self.runner.alg.critic.state_dict().items()})
        return real(self, iterations, **kw)

    monkeypatch.setattr(TeacherRunner, "learn", spy)
    source = torch.load(tiny_full_teacher, map_location="cpu", weights_only=False)["critic_state_dict"]
    same = lambda a, b: a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)  # noqa: E731
    # a run folder stands for its last checkpoint, critic included
    train_teacher("bowl", profile="tiny", num_envs=4, iterations=1, init_from=str(tiny_full_teacher.parent),
                  out=tmp_path / "folder", progress=False, log=lambda *_: None)
    assert same(starts[0], source)
    # init_critic: false leaves the checkpoint's critic: the start of a fine-tune of its stripped (shipped) copy
    stripped = strip_checkpoint(tiny_full_teacher, tmp_path / "teacher.pt", "teacher")
    train(_tiny(iterations=1, init_checkpoint=str(tiny_full_teacher), init_critic=False), tmp_path / "fresh",
          progress=False)
    train(_tiny(iterations=1, init_checkpoint=str(stripped)), tmp_path / "stripped", progress=False)
    assert same(starts[1], starts[2]) and not same(starts[1], source)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"--init-from: .*empty holds no model_\*\.pt checkpoint"):
        train_teacher("bowl", profile="tiny", num_envs=4, init_from=str(tmp_path / "empty"), out=tmp_path / "none",
                      progress=False)


def test_an_encoder_learning_rate_of_its_own_moves_the_intrinsic_encoder_alone(tiny_full_teacher, tmp_path,
                                                                              monkeypatch):
    from dsr.rl.train import TeacherRunner

    seen, real = {}, TeacherRunner.learn

    def spy(self, iterations, **kw):
        alg = self.runner.alg
        seen["groups"] = [(g.get("name"), g["lr"], len(g["params"])) for g in alg.optimizer.param_groups]
        named = dict(alg.actor.named_parameters())
        before = {n: q.detach().clone() for n, q in named.items()}
        out = real(self, iterations, **kw)
        moved = {n: float((named[n].detach() - b).abs().max()) for n, b in before.items()}
        seen["encoder_moved"] = max(v for n, v in moved.items() if n.startswith("intrinsic_encoder."))
        seen["rest_moved"] = max(v for n, v in moved.items() if not n.startswith("intrinsic_encoder."))
        seen["n"] = (len(list(alg.critic.parameters())), len(named),
                     sum(n.startswith("intrinsic_encoder.") for n in named))
        return out

    monkeypatch.setattr(TeacherRunner, "learn", spy)
    cfg = _tiny(iterations=2, init_checkpoint=str(tiny_full_teacher), critic_warmup_iterations=0,
                ppo={"schedule": "fixed", "actor_learning_rate": 1e-10, "encoder_learning_rate": 1e-3})
    train(cfg, tmp_path / "run", progress=False)
    n_critic, n_actor, n_encoder = seen["n"]
    assert n_encoder > 0
    assert seen["groups"] == [("critic", cfg.ppo.learning_rate, n_critic), ("actor", 1e-10, n_actor - n_encoder),
                              ("encoder", 1e-3, n_encoder)]
    assert seen["encoder_moved"] > 1e-5 and seen["rest_moved"] < 1e-7
    train(dataclasses.replace(cfg, iterations=3), tmp_path / "run", progress=False)  # resumes with the three groups
    assert seen["groups"][2] == ("encoder", 1e-3, n_encoder)
    with pytest.raises(RlConfigError, match=r"ppo\.encoder_learning_rate.*actor_learning_rate > 0"):
        _tiny(ppo={"schedule": "fixed", "encoder_learning_rate": 1e-3})
    with pytest.raises(RlConfigError, match=r"ppo\.encoder_learning_rate"):
        _tiny(ppo={"schedule": "fixed", "actor_learning_rate": 1e-5, "encoder_learning_rate": float("nan")})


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


