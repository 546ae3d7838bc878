"""The deployable student (dsr.student): config validation, the input set (no privileged field), the teacher
initialization and input layout, the window-GRU's per-instance episode boundaries, the loss on a fixed batch, a
distillation smoke run from a tiny teacher with resume, evaluation (Table 3, adaptation metrics), and the
DeployableStudent's parity with the training path."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from dsr.rl.models import TeacherModel
from dsr.rl.train import ablation_groups
from dsr.student.config import StudentConfigError, load_student_config
from dsr.student.distill import distillation_loss
from dsr.student.models import PRIVILEGED_GROUPS, STUDENT_DIM, DeployableStudent, StudentPolicy

@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    # the small GRU updates lose many times over to thread contention when the other core is busy
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


DIMS = {"e": 8, "p_hand": 44, "p_arm": 23, "b": 11, "f": 33, "tau_hat": 46, "priv": 57}


def _obs(n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = {k: torch.randn(n, w, generator=g) for k, w in DIMS.items()}
    d["b"] = (torch.rand(n, 11, generator=g) > 0.5).float()
    hist = torch.randn(n, 30 * 67, generator=g)
    d["student"] = torch.cat([d["p_hand"], d["p_arm"], d["tau_hat"], hist], dim=1)
    return TensorDict(d, batch_size=[n])


def _teacher(ablation="full", latent=4, seed=0):
    torch.manual_seed(seed)
    groups = list(ablation_groups(ablation)[0])
    obs = _obs(64, seed=seed + 1)
    m = TeacherModel(obs, {"actor": groups}, "actor", 18, hidden_dims=[32, 16], encoder_hidden_dims=[16],
                     latent_dim=latent, obs_normalization=True,
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 1.0})
    # non-trivial normalizer statistics, so that a wrong column mapping shows
    m.train()
    m.update_normalization(TensorDict({k: obs[k] * (1 + i) + 3 * i for i, k in enumerate(groups)}, batch_size=[64]))
    m.eval()
    return m


@pytest.mark.parametrize("profile", ["cpu", "paper", "tiny"])
def test_profiles_load_with_table_7_grus(profile):
    cfg = load_student_config(profile)
    assert cfg.adaptation.hidden_dim == 32 and cfg.adaptation.num_layers == 2
    assert cfg.adaptation.contact_threshold == 0.5
    if profile == "paper":
        assert cfg.num_envs == 4096


@pytest.mark.parametrize("override, key", [
    ({"num_envs": 0}, "num_envs"), ({"distill": {"lambda_b": -1.0}}, "distill.lambda_b"),
    ({"distill": {"beta_start": 1.5}}, "distill.beta_start"), ({"adaptation": {"b_input": "soft"}}, "b_input"),
    ({"adaptation": {"hidden": 3}}, "hidden"), ({"gru": 1}, "gru"),
    ({"adaptation": {"contact_threshold": 1.0}}, "contact_threshold"),
])
def test_bad_config_names_the_key(override, key):
    with pytest.raises(StudentConfigError, match=key.replace(".", r"\.")):
        load_student_config("tiny", **override)


def test_student_reads_only_the_student_group():
    teacher = _teacher()
    student = StudentPolicy.from_teacher(teacher).eval()
    obs = _obs()
    read = []
    getter = obs.__class__.__getitem__

    class Spy:
        def __getitem__(self, k):
            read.append(k)
            return getter(obs, k)

    a = student.act(Spy())
    assert read == ["student"]
    assert not set(read) & set(PRIVILEGED_GROUPS)
    # the privileged blocks change nothing; the student's own input does
    poked = obs.clone()
    for k in PRIVILEGED_GROUPS:
        poked[k] = poked[k] + 5.0
    assert torch.equal(student.act(poked), a)
    poked["student"][:, -1] += 5.0  # the newest history entry
    assert not torch.allclose(student.act(poked), a)
    # and nothing of the teacher's intrinsic encoder mu(e) is carried
    assert not any("intrinsic_encoder" in k for k in student.state_dict())


class _Oracle(torch.nn.Module):
    def __init__(self, value):
        super().__init__()
        self.value = value.detach()

    def forward(self, window):
        return self.value


@pytest.mark.parametrize("ablation", ["full", "no_contact", "no_dynamics"])
def test_with_oracle_adaptation_the_student_is_the_teacher(ablation):
    """phi_con -> (b, f) and phi_dyn -> z_dyna exactly: the student's action is the teacher's, i.e. the actor is
    the teacher's MLP in the teacher's input layout with the teacher's normalizer."""
    teacher = _teacher(ablation)
    student = StudentPolicy.from_teacher(teacher).eval()
    assert (student.phi_con is not None) == (ablation != "no_contact")
    assert (student.phi_dyn is not None) == (ablation != "no_dynamics")
    obs = _obs()
    if student.phi_con is not None:
        student.phi_con = _Oracle(torch.cat([60.0 * (2 * obs["b"] - 1), obs["f"]], dim=1))
    if student.phi_dyn is not None:
        student.phi_dyn = _Oracle(teacher.z_dyna(obs))
    with torch.no_grad():
        torch.testing.assert_close(student.act(obs), teacher(obs), atol=1e-5, rtol=1e-5)
        # the untrained modules do not reproduce it (the check above can fail)
        fresh = StudentPolicy.from_teacher(teacher).eval()
        assert not torch.allclose(fresh.act(obs), teacher(obs), atol=1e-3)


def test_threshold_input_is_binary_forward_with_a_gradient():
    teacher = _teacher()
    s = StudentPolicy.from_teacher(teacher)
    s.b_input = "threshold"
    obs = _obs()
    x = obs["student"].clone().requires_grad_(True)
    s.forward_all(x)["action"].sum().backward()
    assert x.grad is not None and x.grad[:, 113:].abs().sum() > 0  # the history gets the gradient through b_hat


def test_loss_decreases_on_a_fixed_batch():
    torch.manual_seed(0)
    teacher = _teacher()
    cfg = load_student_config("tiny")
    student = StudentPolicy.from_teacher(teacher, cfg.adaptation)
    obs = _obs(32, seed=3)
    with torch.no_grad():
        batch = {"student": obs["student"], "teacher_action": teacher(obs), "z": teacher.z_dyna(obs),
                 "b": obs["b"], "f": obs["f"].tanh()}
    opt = torch.optim.Adam(student.parameters(), lr=1e-2)
    first, parts0 = distillation_loss(student, batch, cfg)
    assert set(parts0) == {"l_imitate", "l_dyna", "l_b", "l_f"}
    for _ in range(60):
        loss, parts = distillation_loss(student, batch, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
    last, parts = distillation_loss(student, batch, cfg)
    assert float(last.detach()) < 0.5 * float(first.detach())
    # the adaptation targets are learned (the imitation term starts near 0: the actor is the teacher's)
    assert all(parts[k] < 0.7 * parts0[k] for k in ("l_dyna", "l_b", "l_f"))


# -- with the simulator -----------------------------------------------------------------------------------------
def _tiny_rl(**kw):
    from dsr.rl.config import load_rl_config

    base = dict(task="bowl", num_envs=4, sim={"randomization": {"enabled": False}, "max_episode_steps": 6})
    base.update(kw)
    return load_rl_config("tiny", **base)


def test_a_bank_replaces_the_teachers_and_a_missing_one_is_named(tmp_path):
    from dsr.student.distill import env_config

    gone = tmp_path / "trained_elsewhere.npz"
    teacher_cfg = _tiny_rl(references={"source": "bank", "bank": str(gone)})
    with pytest.raises(FileNotFoundError, match="--bank"):
        env_config(teacher_cfg, load_student_config("tiny"))
    from dsr.tasks.registry import task_spec

    here, hammer = tmp_path / "bowl.npz", tmp_path / "hammer.npz"
    np.savez(here, task_text=np.str_(task_spec("bowl").text))
    np.savez(hammer, task_text=np.str_(task_spec("hammer").text))
    cfg = env_config(teacher_cfg, load_student_config("tiny", bank=str(here)))
    assert cfg.references.source == "bank" and cfg.references.bank == str(here.resolve())
    with pytest.raises(FileNotFoundError, match="no such file"):
        env_config(teacher_cfg, load_student_config("tiny", bank=str(tmp_path / "typo.npz")))
    with pytest.raises(ValueError, match="not for the task 'bowl'"):
        env_config(teacher_cfg, load_student_config("tiny", bank=str(hammer)))
    data_cfg = _tiny_rl(references={"source": "data"})
    assert env_config(data_cfg, load_student_config("tiny")).references.source == "data"


def test_histories_and_window_grus_reset_per_environment_at_episode_boundaries():
    from dsr.rl.train import make_env

    torch.manual_seed(0)
    env, vec = make_env(_tiny_rl(), groups=("p_hand", "p_arm", "student"))
    student = StudentPolicy.from_teacher(_teacher()).eval()
    try:
        obs = vec.get_observations()
        for _ in range(2):
            obs, *_ = vec.step(torch.zeros(4, vec.num_actions))
        env.reset(env_ids=[1])  # instance 1 runs out of phase from here on
        obs = vec.get_observations()
        some_but_not_all = False
        for _ in range(10):
            prev = obs
            obs, _, dones, _ = vec.step(0.3 * torch.randn(4, vec.num_actions))
            h = obs["student"][:, 113:].reshape(4, 30, 67)
            cur = torch.cat([obs["p_arm"], obs["p_hand"]], dim=1)
            torch.testing.assert_close(h[:, -1], cur)  # the newest row is the current proprioception
            d = dones.bool()
            for i in range(4):
                if d[i]:  # a new episode: its whole window is its first proprioception
                    torch.testing.assert_close(h[i], cur[i].expand(30, 67))
                else:  # a running one shifted by one step
                    torch.testing.assert_close(h[i, :-1], prev["student"][i, 113:].reshape(30, 67)[1:])
            some_but_not_all |= bool(d.any() and not d.all())
            # the window-GRUs carry nothing across steps or instances: per-row output == batched output
            with torch.no_grad():
                full = student.forward_all(obs["student"])
                for i in range(4):
                    one = student.forward_all(obs["student"][i:i + 1])
                    torch.testing.assert_close(one["z_hat"], full["z_hat"][i:i + 1], atol=1e-6, rtol=1e-5)
                    torch.testing.assert_close(one["b_logit"], full["b_logit"][i:i + 1], atol=1e-6, rtol=1e-5)
                again = student.forward_all(obs["student"])
                assert torch.equal(again["action"], full["action"])
        assert some_but_not_all, "expected steps where some but not all instances ended their episode"
    finally:
        env.close()


@pytest.fixture(scope="module")
def distilled(tmp_path_factory):
    from dsr.rl.train import train
    from dsr.student.distill import distill

    root = tmp_path_factory.mktemp("student")
    teacher = train(_tiny_rl(iterations=1), root / "teacher", progress=False)
    cfg = load_student_config("tiny", num_envs=3, iterations=2)
    ck = distill(cfg, root / "student", teacher=teacher.parent, progress=False)
    return root, teacher, ck


def test_distill_smoke_checkpoints_atomically_and_resumes(distilled):
    from dsr.rl.train import latest_checkpoint
    from dsr.student.distill import distill

    root, teacher, ck = distilled
    run = root / "student"
    assert ck.name == "model_1.pt" and (run / "config.yaml").is_file() and (run / "env_config.yaml").is_file()
    assert not list(run.glob("*.tmp*"))
    rows = (run / "progress.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("iteration,env_steps,wall_s,beta")
    head = rows[0].split(",")
    vals = [dict(zip(head, r.split(","))) for r in rows[1:]]
    assert float(vals[0]["beta"]) == 0.5 and float(vals[1]["beta"]) == 0.25
    assert all(np.isfinite(float(v["l_imitate"])) and np.isfinite(float(v["l_b"])) for v in vals)
    saved = torch.load(ck, weights_only=False)
    assert saved["dsr_kind"] == "student" and saved["iter"] == 1 and saved["dsr_ablation"] == "full"
    assert saved["dsr_student_config"]["teacher"] == str(teacher.resolve())
    before = {k: v.clone() for k, v in saved["student_state_dict"].items()}
    ck2 = distill(load_student_config("tiny", num_envs=3, iterations=3), run, teacher=teacher, progress=False)
    assert ck2.name == "model_2.pt" and latest_checkpoint(run) == ck2
    rows2 = (run / "progress.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows2[1:]] == ["0", "1", "2"]
    after = torch.load(ck2, weights_only=False)["student_state_dict"]
    assert any(not torch.equal(before[k], after[k]) for k in before)
    with pytest.raises(ValueError, match="different config"):
        distill(load_student_config("tiny", num_envs=3, iterations=4, seed=3), run, teacher=teacher, progress=False)


def test_distill_refuses_another_tasks_bank_before_making_the_run_folder(distilled, tmp_path):
    from dsr.student.distill import distill
    from dsr.tasks.registry import task_spec

    _, teacher, _ = distilled
    hammer = tmp_path / "hammer.npz"
    np.savez(hammer, task_text=np.str_(task_spec("hammer").text))
    run = tmp_path / "student"
    with pytest.raises(ValueError, match="hammer"):
        distill(load_student_config("tiny", num_envs=3, iterations=1, bank=str(hammer)), run, teacher=teacher,
                progress=False)
    assert not run.exists()


def test_deployable_student_equals_the_training_path_and_exports(distilled, tmp_path):
    from dsr.evaluation.harness import load_policy
    from dsr.rl.train import make_env
    _, _, ck = distilled
    deploy = DeployableStudent.from_checkpoint(ck)
    assert deploy.input_dim == STUDENT_DIM == 2123 and deploy.task == "bowl" and deploy.ablation == "full"
    env, vec = make_env(_tiny_rl(num_envs=3), groups=("e", "p_hand", "p_arm", "b", "f", "tau_hat", "student"))
    try:
        policy = load_policy(ck, vec)
        obs = vec.get_observations()
        for _ in range(3):
            obs, *_ = vec.step(policy(obs))
        with torch.inference_mode():
            a_train = policy(obs)
            a_deploy = deploy(obs["student"].clone())
        assert a_deploy.shape == (3, deploy.num_actions) == (3, vec.num_actions)
        # the same computation on the same weights (float32 kernels may round differently by buffer alignment)
        torch.testing.assert_close(a_deploy, a_train, atol=1e-6, rtol=1e-6)
        traced = torch.jit.trace(deploy, obs["student"].clone(), check_trace=False)
        torch.testing.assert_close(traced(obs["student"].clone()), a_deploy, atol=1e-6, rtol=1e-6)
        traced.save(str(tmp_path / "student.pt"))
        loaded = torch.jit.load(str(tmp_path / "student.pt"))
        torch.testing.assert_close(loaded(obs["student"].clone()), a_deploy, atol=1e-6, rtol=1e-6)
    finally:
        env.close()
    ort = pytest.importorskip("onnxruntime")
    torch.onnx.export(deploy, (deploy.example_input(1),), str(tmp_path / "student.onnx"), dynamo=False,
                      input_names=["student_obs"], output_names=["action"], opset_version=17,
                      dynamic_axes={"student_obs": {0: "batch"}, "action": {0: "batch"}})
    x = obs["student"].clone()
    out = ort.InferenceSession(str(tmp_path / "student.onnx")).run(None, {"student_obs": x.numpy()})[0]
    np.testing.assert_allclose(out, a_deploy.numpy(), atol=1e-4)


def test_eval_reports_student_adaptation_and_table_3(distilled, tmp_path):
    from dsr.evaluation.harness import evaluate, write_table3

    root, teacher, ck = distilled
    sim = {"max_episode_steps": 6}
    rs = [evaluate(None, None, checkpoint=c, num_envs=2, trials=1, seeds=[0], progress=False, sim=sim)
          for c in (teacher, ck)]
    t, s = rs
    assert (t.stage, t.ablation, s.stage, s.ablation) == ("teacher", "full", "student", "full")
    assert t.adaptation == {} and s.episodes == 2
    assert {"f1_distal", "f1_medial", "f1_proximal", "f1_all", "b_accuracy", "z_mse", "z_rel"} <= set(s.adaptation)
    assert s.adaptation["z_mse"] > 0 and 0 <= s.adaptation["b_accuracy"] <= 1
    md = write_table3(rs, tmp_path / "t3.md", tmp_path / "t3.csv")
    assert "| Teacher | Full (Ours) |" in md and "| Student | Full (Ours) |" in md and "F1 distal" in md
    assert (tmp_path / "t3.csv").read_text().splitlines()[2].startswith("bowl,student,full")


def test_cli_distills_and_evaluates_an_ablation_student(tmp_path, capsys):
    """w/o Dynamics end to end: a tiny no_dynamics teacher, its student (phi_con only), eval with Table 3."""
    from dsr.cli import main
    from dsr.rl.train import train
    from dsr.student.distill import load_student

    teacher = train(_tiny_rl(num_envs=2, iterations=1), tmp_path / "t", ablation="no_dynamics", progress=False)
    out = tmp_path / "s"
    with pytest.raises(ValueError, match="ablation"):
        main(["rl", "distill", "--teacher", str(teacher.parent), "--profile", "tiny", "--out", str(out),
              "--ablation", "full", "--no-progress"])
    assert main(["rl", "distill", "--teacher", str(teacher.parent), "--profile", "tiny", "--iterations", "1",
                 "--num-envs", "2", "--out", str(out), "--ablation", "no_dynamics", "--no-progress"]) == 0
    student, info = load_student(out / "model_0.pt")
    assert info["ablation"] == "no_dynamics" and student.phi_dyn is None and student.phi_con is not None
    assert main(["rl", "eval", str(teacher.parent), str(out), "--num-envs", "2", "--trials", "1", "--seeds", "1",
                 "--out", str(tmp_path / "ev"), "--table3", "--no-progress"]) == 0
    md = (tmp_path / "ev_table3.md").read_text()
    assert "| Teacher | w/o Dynamics |" in md and "| Student | w/o Dynamics |" in md
    assert "| bowl | w/o Dynamics | " in md  # the adaptation row (contact F1; no z error without phi_dyn)


def test_mean_action_ensemble_and_member_checks():
    from dsr.rl.models import MeanActionEnsemble, check_ensemble_members

    obs = torch.arange(12.0).reshape(3, 4)
    ens = MeanActionEnsemble([lambda o: o, lambda o: 3 * o])
    assert torch.equal(ens(obs), 2 * obs)
    with pytest.raises(ValueError, match="at least one"):
        MeanActionEnsemble([])
    def ck(task="bowl", ablation="full", kind=None):
        return {"dsr_config": {"task": task, "action": "task_residual"}, "dsr_ablation": ablation,
                **({"dsr_kind": kind} if kind else {})}

    ok = ("a", ck())
    check_ensemble_members([ok, ("b", ck())])
    for bad, word in [(("b", ck(ablation="no_contact")), "ablation"),
                      (("b", ck(task="hammer")), "task"),
                      (("b", ck(kind="student")), "teacher checkpoints only")]:
        with pytest.raises(ValueError, match=word):
            check_ensemble_members([ok, bad])


def test_ensemble_of_one_teacher_twice_is_that_teacher_and_labels_the_mean(distilled, tmp_path):
    """Identity: the mean of a policy with itself is the policy (same episodes, same metrics); two different
    teachers label with the mean of their actions; a student or another ablation in the ensemble is refused."""
    from dsr.cli import main
    from dsr.evaluation.harness import evaluate
    from dsr.rl.train import train
    from dsr.student.distill import StudentRunner, distill, load_teacher

    root, teacher, ck = distilled
    kw = dict(num_envs=2, trials=1, seeds=[0], progress=False, sim={"max_episode_steps": 6})
    one = evaluate(None, None, checkpoint=teacher, **kw)
    two = evaluate(None, None, checkpoint=teacher, ensemble=[teacher], **kw)
    assert (two.sr, two.ote_m, two.ooe_deg) == (one.sr, one.ote_m, one.ooe_deg)
    assert two.label == "task_residual (mean of 2 teachers)" and " + " in two.checkpoint
    with pytest.raises(ValueError, match="teacher checkpoints only"):
        evaluate(None, None, checkpoint=teacher, ensemble=[ck], **kw)
    with pytest.raises(ValueError, match="two or more"):
        main(["rl", "eval", str(teacher), "--ensemble", "--no-progress"])

    other = train(_tiny_rl(iterations=1, seed=7), tmp_path / "t2", progress=False)
    cfg = load_student_config("tiny", num_envs=3, iterations=1, teacher=str(teacher),
                              teacher_ensemble=[str(other.parent)])
    out = distill(cfg, tmp_path / "s", progress=False)
    saved = torch.load(out, weights_only=False)
    assert saved["teacher_ensemble"] == [str(other)]  # the run folder resolved to its checkpoint
    runner = StudentRunner(load_student_config(tmp_path / "s" / "config.yaml"), teacher, tmp_path / "s2",
                           progress=False)
    obs = runner.vec.get_observations()
    with torch.inference_mode():
        want = (runner.teacher(obs) + load_teacher(other)[0](obs)) / 2
        assert torch.allclose(runner.labeler(obs), want) and not torch.allclose(runner.teacher(obs), want)
    runner.env.close()
    nd = train(_tiny_rl(num_envs=2, iterations=1), tmp_path / "t3", ablation="no_dynamics", progress=False)
    bad = load_student_config("tiny", num_envs=3, iterations=1, teacher_ensemble=[str(nd)])
    with pytest.raises(ValueError, match="ablation"):
        distill(bad, tmp_path / "s3", teacher=teacher, progress=False)
