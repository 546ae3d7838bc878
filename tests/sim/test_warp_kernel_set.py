"""The Warp kernel set (dsr.sim.warp_kernel_set.WarpKernels, ``DeviceDexEnv(..., kernels="warp")``) on Warp's
CPU device against DexEnv (the host C++ kernels) and against the torch kernel set, on the same physics
(RolloutBackend, float64), with tests/sim/test_device_env.py's configuration (the ``tiny`` RL profile, 2
instances, no randomization, scripted references, random actions through contacts, time-outs, terminations
and an automatic reset), for two tasks (bowl; hammer, whose success tracker has strike events).

Tolerances:
- float64 kernels: those of the torch kernel set (1e-9 on every observation block, reward, term, history and
  return): the same operations in the same order as dsr.torch_kernels (measured ~1e-13).
- float32 kernels against float64 DexEnv: the arm IK stops anywhere inside its convergence ball (|e_pos| <
  1e-5 m, |e_rot| < 1e-4 rad), and the 7-joint arm is redundant: warm-started from their own previous
  solutions, the two precisions settle at points of the solution set that drift apart along its null space
  (measured 1.3e-3 rad on the bowl's references, with the arm targets' wrist positions within 1e-7 m). So the
  arm targets' wrist pose (FK) is held to the IK's tolerance, and ``ctrl`` and the joint blocks to 2e-3 rad; the
  float64 physics turns such a target difference into joint velocity differences of up to ~ dq / dt_physics
  (8.3 ms): ``priv`` (it holds the joint velocities) within 2e-2 (measured 8.6e-3); the contact blocks within
  1e-3; the penalty term's contact forces within 2e-2 N and the other terms within 5e-3 (measured 2.5e-3); the
  reward within 5e-3 relative (measured 2.3e-3); contact bits, dones and successes equal.

Compile time: the first run compiles the kernels (the controls kernel ~16 s per precision with Warp's bundled
clang on 2 shared cores; 85 s for both Warp test files); later runs load them from the kernel cache
(~/.cache/warp, $DSR_WARP_CACHE).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("warp", reason="warp-lang is not installed (pip install '.[warp]')")

from dsr import kernels  # noqa: E402
from dsr.references import DataSampler  # noqa: E402
from dsr.rl.config import load_rl_config, make_sim_config  # noqa: E402
from dsr.sim.device_env import OBS_DIMS, DeviceDexEnv  # noqa: E402
from dsr.sim.scene import build_scene, contact_settings_from_dict  # noqa: E402
from tests.sim.test_device_env import (EPISODE, N, PARITY_STEPS, TOL, HostReadGuard,  # noqa: E402
                                       guard_backend_boundary, make_pair, max_diff, run_parity)

F32 = {"ctrl": 2e-3, "p_arm": 2e-3, "p_hand": 1e-3, "tau_hat": 2e-3, "f": 1e-3, "priv": 2e-2, "e": 1e-6,
       "history": 2e-3, "object_pos_err": 1e-4, "object_rot_err": 1e-4, "latch": 0.0, "b": 0.0,
       "arm_target_wrist_pos": 2e-5, "arm_target_wrist_rot": 2e-4}


@pytest.fixture(scope="module", params=["bowl", "hammer"])
def task_setup(request):
    cfg = load_rl_config("tiny", task=request.param, num_envs=N, references={"source": "data"},
                         sim={"randomization": {"enabled": False}, "max_episode_steps": EPISODE,
                              "physics": {"object_deviation_limit": 0.05}})
    sim = make_sim_config(cfg)
    model, index = build_scene(sim.task, contact=contact_settings_from_dict(sim.contact, "sim.contact"))
    sampler = DataSampler(request.param, sim.physics.policy_dt)
    return sim, model, index, sampler, sampler(np.arange(N), np.random.default_rng(1))


def test_float64_matches_dexenv(task_setup):
    a, b = make_pair(task_setup, kernels="warp")
    worst, events = run_parity(a, b, PARITY_STEPS, np.random.default_rng(0))
    print(task_setup[0].task, {k: f"{v:.1e}" for k, v in worst.items()}, events)
    assert events["contact_steps"] >= 3 and events["done"] >= N
    bad = {k: v for k, v in worst.items() if not v <= TOL}
    assert not bad, bad


def test_float32_matches_dexenv(task_setup):
    a, b = make_pair(task_setup, kernels="warp", dtype=torch.float32)
    assert b.obs["p_arm"].dtype == torch.float32 and b.ctrl.dtype == torch.float32
    rng = np.random.default_rng(0)
    worst, reward_rel, terms = {}, 0.0, np.zeros(6)
    for k, v in a.observe().items():
        worst[k] = max_diff(v, b.observe()[k])
    for s in range(PARITY_STEPS):
        u = rng.uniform(-1.0, 1.0, (N, a.num_actions))
        oa, ra, da, ia = a.step(u)
        ob, rb, db, ib = b.step(torch.as_tensor(u, dtype=torch.float32))
        for k, v in [(k, max_diff(oa[k], ob[k])) for k in OBS_DIMS] + [
                ("ctrl", max_diff(a.ctrl, b.ctrl)), ("history", max_diff(a.history(), b.history())),
                ("latch", max_diff(a.latch, b.latch)),
                ("object_pos_err", max_diff(ia["object_pos_err"], ib["object_pos_err"])),
                ("object_rot_err", max_diff(ia["object_rot_err"], ib["object_rot_err"]))]:
            worst[k] = max(worst.get(k, 0.0), v)
        reward_rel = max(reward_rel, max_diff(ra, rb) / max(1.0, float(np.abs(ra).max())))
        terms = np.maximum(terms, np.abs(ia["reward_terms"] - ib["reward_terms"].double().numpy()).max(0))
        # the arm targets' wrist poses agree to the IK's tolerance wherever their joints drift in the null space
        p_a, q_a = a.arm.fk(np.asarray(a.ctrl)[:, -1, a.kernels.act_arm])
        p_b, q_b = a.arm.fk(b.ctrl.double().numpy()[:, -1, b.kernels.act_arm])
        rot = kernels.geodesic_angle(kernels.quat_to_matrix(q_a), kernels.quat_to_matrix(q_b))
        worst["arm_target_wrist_pos"] = max(worst.get("arm_target_wrist_pos", 0.0), float(np.abs(p_a - p_b).max()))
        worst["arm_target_wrist_rot"] = max(worst.get("arm_target_wrist_rot", 0.0), float(np.max(rot)))
        np.testing.assert_array_equal(da, db.numpy(), err_msg=f"done at step {s}")
        for k in ("time_outs", "terminated", "success"):
            np.testing.assert_array_equal(ia[k], ib[k].numpy(), err_msg=f"{k} at step {s}")
    print(task_setup[0].task, {k: f"{v:.1e}" for k, v in worst.items()}, f"reward {reward_rel:.1e}", terms)
    bad = {k: v for k, v in worst.items() if not v <= F32[k]}
    assert not bad, bad
    assert reward_rel <= 5e-3
    assert terms[4] <= 2e-2 and np.delete(terms, 4).max() <= 5e-3  # p_col [N]; the others


def test_matches_the_torch_kernel_set(task_setup):
    """Controls, rewards and observations of the two device kernel sets, float64, step by step."""
    sim, model, index, sampler, refs = task_setup
    b = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, kernels="warp")
    c = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, kernels="torch")
    rng = np.random.default_rng(2)
    worst = {}
    for _ in range(12):
        u = torch.as_tensor(rng.uniform(-1.0, 1.0, (N, 18)))
        ob, rb, _, ib = b.step(u)
        oc, rc, _, ic = c.step(u)
        for k, v in [(k, max_diff(oc[k], ob[k])) for k in OBS_DIMS] + [
                ("ctrl", max_diff(c.ctrl, b.ctrl)), ("arm_warm", max_diff(c.arm_warm, b.arm_warm)),
                ("reward", max_diff(rc, rb)), ("terms", max_diff(ic["reward_terms"], ib["reward_terms"]))]:
            worst[k] = max(worst.get(k, 0.0), v)
    print(sim.task, {k: f"{v:.1e}" for k, v in worst.items()})
    assert max(worst.values()) <= TOL, worst


def test_hot_path_is_sync_free(task_setup, monkeypatch):
    """No host read-back during a step without a done instance, and one bool() read: 'is any instance done?'."""
    sim, model, index, sampler, refs = task_setup
    env = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, kernels="warp")
    guard = HostReadGuard()
    guard_backend_boundary(env, guard, monkeypatch)
    rng = np.random.default_rng(0)
    actions = [torch.as_tensor(rng.uniform(-1, 1, (N, 18))) for _ in range(3)]
    with guard:
        for u in actions:
            _, _, done, _ = env.step(u)
    assert not done.any() and guard.bools == len(actions)


def test_kernel_set_choice_errors(task_setup, monkeypatch):
    import sys

    sim, model, index, sampler, refs = task_setup
    with pytest.raises(ValueError, match="kernels"):
        DeviceDexEnv(sim, refs, model=model, index=index, kernels="jax")
    with pytest.raises(ValueError, match="dtype"):
        DeviceDexEnv(sim, refs, model=model, index=index, kernels="warp", dtype=torch.float16)
    monkeypatch.setitem(sys.modules, "warp", None)  # warp-lang missing
    with pytest.raises(ImportError, match="warp-lang"):
        DeviceDexEnv(sim, refs, model=model, index=index, kernels="warp")


def test_fused_state_matches_dexenv_composition_on_non_finite_state(task_setup, monkeypatch):
    """WarpKernels.observe_state against DexEnv's own composition (``_state_and_blocks`` on the torch kernel set)
    on a state with NaN / inf entries in row 0 (a diverging world): the same finite blocks and state, and a
    non-finite divergence check."""
    sim, model, index, sampler, refs = task_setup
    b = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, kernels="warp")
    c = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, kernels="torch")
    u = torch.as_tensor(np.random.default_rng(4).uniform(-1.0, 1.0, (N, 18)))
    b.step(u)
    c.step(u)
    for env in (b, c):
        qpos, qvel, sens = env.phys.qpos, env.phys.qvel, env.phys.sensordata

        def bad(read, col):
            def wrapped():
                x = read()
                x[0, col], x[0, col + 1] = float("nan"), float("inf")
                return x
            return wrapped

        monkeypatch.setattr(env.phys, "qpos", bad(qpos, 0))
        monkeypatch.setattr(env.phys, "qvel", bad(qvel, 3))
        monkeypatch.setattr(env.phys, "sensordata", bad(sens, 0))
    fr = c.kernels.frame(c.t + 1)
    st_b, blocks_b = b.kernels.observe_state(b.kernels.frame(b.t + 1), b.joint_target, b.latch, b.t)
    st_c, blocks_c = c._state_and_blocks(fr)
    assert set(blocks_b) == set(OBS_DIMS) and all(blocks_b[k].shape == (N, d) for k, d in OBS_DIMS.items())
    assert all(torch.isfinite(v).all() for v in blocks_b.values())
    assert max(max_diff(blocks_c[k], blocks_b[k]) for k in OBS_DIMS) <= TOL
    q = torch.nan_to_num(c.phys.qpos())  # the kernel set's proprioception alone, on the finite state
    pb, pc = b.kernels.proprioception(q, fr["wrist_quat"]), c.kernels.proprioception(q, fr["wrist_quat"])
    assert set(pb) == set(pc) and max(max_diff(pc[k], pb[k]) for k in pc) <= TOL
    for k, v in st_b.items():
        if k == "check":
            assert not torch.isfinite(v[0]) and torch.isfinite(v[1:]).all()
            continue
        assert v.shape == st_c[k].shape, k
        assert max_diff(st_c[k], v) <= TOL, k
