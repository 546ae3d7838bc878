"""The device kernel set (dsr.sim.device_env.DeviceDexEnv: DexEnv on TorchKernels) against the host kernel set
(DexEnv on HostKernels).

Parity on the same physics: both environments on RolloutBackend (float64), built from the same SimConfig (the
``tiny`` RL profile, bowl, 2 instances, no randomization) with the same references and reference sampler (the
scripted demonstrations), stepped with the same random actions through contacts (from step ~40), time-outs,
terminations (a drop height that ends every step) and automatic resets: observations, rewards, reward terms,
histories and episode returns within 1e-9 (docs/warp_backend.md), dones / time-outs / terminations / successes
equal. On WarpBackend (Warp's CPU device, float32 physics) the same comparison within the Warp tolerances of
docs/warp_backend.md.

The hot path makes no host round trip: a torch function mode fails on Tensor.cpu / numpy / item / tolist (and
counts bool() reads) outside the backend boundary during steps where no instance is done.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode

from dsr.references import DataSampler
from dsr.rl.config import load_rl_config, make_sim_config
from dsr.sim.device_env import OBS_DIMS, DeviceDexEnv
from dsr.sim.env import DexEnv
from dsr.sim.scene import build_scene, contact_settings_from_dict

N = 2
EPISODE = 44  # policy steps: contacts start at ~40 with these references and actions, then an automatic reset
PARITY_STEPS = 48
TOL = 1e-9


def sim_config(**sim):
    cfg = load_rl_config("tiny", task="bowl", num_envs=N, references={"source": "data"},
                         sim={"randomization": {"enabled": False}, "max_episode_steps": EPISODE, **sim})
    return make_sim_config(cfg)


@pytest.fixture(scope="module")
def setup():
    sim = sim_config(physics={"object_deviation_limit": 0.05})
    model, index = build_scene(sim.task, contact=contact_settings_from_dict(sim.contact, "sim.contact"))
    sampler = DataSampler("bowl", sim.physics.policy_dt)
    refs = sampler(np.arange(N), np.random.default_rng(1))
    return sim, model, index, sampler, refs


def make_pair(setup, backends=(None, None), **kw):
    sim, model, index, sampler, refs = setup
    a = DexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, backend=backends[0])
    b = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, backend=backends[1], **kw)
    return a, b


def max_diff(x, y) -> float:
    y = y.detach().cpu().numpy() if isinstance(y, torch.Tensor) else y
    return float(np.max(np.abs(np.asarray(x, dtype=np.float64) - y), initial=0.0))


def run_parity(a, b, steps, rng, scale=1.0):
    """Steps both with the same actions; returns the worst difference per quantity and the events seen."""
    worst, events = {}, {"done": 0, "terminated": 0, "contact_steps": 0}

    def note(k, v):
        worst[k] = max(worst.get(k, 0.0), v)

    for k, v in a.observe().items():
        note(k, max_diff(v, b.observe()[k]))
    for s in range(steps):
        u = scale * rng.uniform(-1.0, 1.0, (N, a.num_actions))
        oa, ra, da, ia = a.step(u)
        ob, rb, db, ib = b.step(torch.as_tensor(u))
        assert set(ob) == set(OBS_DIMS) and all(ob[k].shape == (N, d) for k, d in OBS_DIMS.items())
        for k in OBS_DIMS:
            note(k, max_diff(oa[k], ob[k]))
        note("reward", max_diff(ra, rb))
        note("reward_terms", max_diff(ia["reward_terms"], ib["reward_terms"]))
        note("episode_return", max_diff(ia["episode_return"], ib["episode_return"]))
        note("history", max_diff(a.history(), b.history()))
        note("object_pos_err", max_diff(ia["object_pos_err"], ib["object_pos_err"]))
        note("object_rot_err", max_diff(ia["object_rot_err"], ib["object_rot_err"]))
        note("latch", max_diff(a.latch, b.latch))
        np.testing.assert_array_equal(da, db.cpu().numpy(), err_msg=f"done at step {s}")
        for k in ("time_outs", "terminated", "success", "diverged"):
            np.testing.assert_array_equal(ia[k], ib[k].cpu().numpy(), err_msg=f"{k} at step {s}")
        assert set(ia["conditions"]) == set(ib["conditions"])
        for k in ia["conditions"]:
            np.testing.assert_array_equal(ia["conditions"][k], ib["conditions"][k])
        events["done"] += int(da.sum())
        events["terminated"] += int(ia["terminated"].sum())
        events["contact_steps"] += int(oa["b"].any())
    return worst, events


def test_parity_with_dexenv_on_rollout_backend(setup):
    a, b = make_pair(setup)
    worst, events = run_parity(a, b, PARITY_STEPS, np.random.default_rng(0))
    print({k: f"{v:.1e}" for k, v in worst.items()}, events)
    # the comparison covers contacts, an automatic reset and episode ends (else it could not fail on them)
    assert events["contact_steps"] >= 3 and events["done"] >= N
    bad = {k: v for k, v in worst.items() if not v <= TOL}
    assert not bad, bad
    a.close()
    b.close()


def test_reset_and_sync_free_ik_match_dexenv(setup):
    """reset() with new references, and the sync-free IK (early_exit=False): the same numbers."""
    sim, model, index, sampler, refs = setup
    a, b = make_pair(setup, ik_early_exit=False)
    new = sampler(np.arange(1), np.random.default_rng(7))
    oa, ob = a.reset([1], references=new), b.reset(torch.tensor([1]), references=new)
    assert max(max_diff(oa[k], ob[k]) for k in OBS_DIMS) <= TOL
    worst, _ = run_parity(a, b, 4, np.random.default_rng(3))
    assert max(worst.values()) <= TOL, worst


def test_terminations_and_success_match_dexenv(setup):
    """A drop height above the table ends every episode at every step (terminated, success evaluated on the
    host, automatic reset): the same dones, successes, conditions and observations as DexEnv."""
    _, model, index, sampler, refs = setup
    sim = sim_config(physics={"object_drop_height": 10.0})
    a = DexEnv(sim, refs, model=model, index=index, reference_sampler=sampler)
    b = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler)
    worst, events = run_parity(a, b, 3, np.random.default_rng(4))
    assert events["terminated"] == 3 * N and events["done"] == 3 * N
    assert max(worst.values()) <= TOL, worst


class HostReadGuard(TorchFunctionMode):
    """Fails on a tensor read-back to the host (cpu / numpy / item / tolist) unless ``allowed``; counts bool()."""

    FORBIDDEN = ("cpu", "numpy", "item", "tolist", "__array__", "__int__", "__float__")

    def __init__(self):
        super().__init__()
        self.allowed = False
        self.bools = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        name = getattr(func, "__name__", "")
        if not self.allowed:
            if name in self.FORBIDDEN:
                raise AssertionError(f"host read-back on the hot path: Tensor.{name}")
            if name == "__bool__":
                self.bools += 1
        return func(*args, **(kwargs or {}))


def guard_backend_boundary(env: DeviceDexEnv, guard: HostReadGuard, monkeypatch):
    """The RolloutBackend boundary converts to NumPy by design (a WarpBackend takes tensors): allow it there."""
    for name in ("set_controls", "step", "qpos", "qvel", "sensordata", "diverged"):
        fn = getattr(env.phys, name)

        def wrapped(*args, _fn=fn, **kwargs):
            guard.allowed = True
            try:
                return _fn(*args, **kwargs)
            finally:
                guard.allowed = False

        monkeypatch.setattr(env.phys, name, wrapped)


@pytest.mark.parametrize("early_exit", [True, False])
def test_hot_path_has_no_host_round_trip(setup, monkeypatch, early_exit):
    sim, model, index, sampler, refs = setup
    env = DeviceDexEnv(sim, refs, model=model, index=index, reference_sampler=sampler, ik_early_exit=early_exit)
    guard = HostReadGuard()
    guard_backend_boundary(env, guard, monkeypatch)
    rng = np.random.default_rng(0)
    actions = [torch.as_tensor(rng.uniform(-1, 1, (N, 18))) for _ in range(3)]
    with guard:
        for u in actions:
            _, _, done, _ = env.step(u)
    assert not done.any()
    if not early_exit:
        assert guard.bools == len(actions)  # the one scalar read per step: "is any instance done?"
    # the guard does catch the host path: at the step where the episodes end, success and resets use the host
    env.t[:] = env.episode_length() - 1
    with pytest.raises(AssertionError, match="host read-back"), guard:
        env.step(actions[0])


def test_bad_actions(setup):
    sim, model, index, sampler, refs = setup
    a, b = make_pair(setup)
    for bad in (torch.zeros(N, 17), torch.zeros(N + 1, 18), torch.zeros(18), np.zeros((N, 18, 1))):
        with pytest.raises(ValueError, match="actions"):
            b.step(bad)
    for bad in (torch.zeros(N, 18, dtype=torch.bool), torch.zeros(N, 18, dtype=torch.complex64)):
        with pytest.raises(ValueError, match="actions"):
            b.step(bad)
    # non-finite components count as 0 (DexEnv's rule): same step as DexEnv with the NaNs / infs
    u = np.random.default_rng(5).uniform(-1, 1, (N, 18))
    u[0, 3], u[1, 7], u[1, 0] = np.nan, np.inf, -np.inf
    oa, ra, _, _ = a.step(u)
    ob, rb, _, _ = b.step(torch.as_tensor(u))
    assert max(max_diff(oa[k], ob[k]) for k in OBS_DIMS) <= TOL and max_diff(ra, rb) <= TOL
    assert torch.isfinite(b.ctrl).all()


def test_one_environment_on_two_kernel_sets(setup):
    """DeviceDexEnv is DexEnv on TorchKernels: DexEnv's own step, episode starts, state and info, over the same
    public host side; DexEnv built with the torch kernel set directly is the same environment."""
    import dataclasses
    import functools

    from dsr.sim.device_env import TorchKernels
    from dsr.sim.kernel_set import HostKernels

    sim, model, index, sampler, refs = setup
    a, b = make_pair(setup)
    assert isinstance(a.kernels, HostKernels) and isinstance(b.kernels, TorchKernels)
    assert isinstance(b, DexEnv) and not hasattr(b, "host")
    for name in ("step", "reset", "_start", "_observe_state", "_success", "history", "observe"):
        assert getattr(type(b), name) is getattr(DexEnv, name), name
    c = DexEnv(sim, refs, model=model, index=index, reference_sampler=sampler,
               kernels=functools.partial(TorchKernels, dtype=torch.float64))
    u = np.random.default_rng(9).uniform(-1, 1, (N, 18))
    ia, ib, ic = a.step(u)[3], b.step(torch.as_tensor(u))[3], c.step(torch.as_tensor(u))[3]
    assert set(ia) == set(ib) == set(ic)
    assert all(torch.equal(b.observe()[k], c.observe()[k]) for k in OBS_DIMS)
    other = dataclasses.replace(sim, action=dataclasses.replace(sim.action, representation="joint_residual"))
    with pytest.raises(ValueError, match="representation"):
        DexEnv(other, refs, model=model, index=index, kernels=TorchKernels)


def test_only_task_residual(setup):
    sim, model, index, sampler, refs = setup
    import dataclasses

    other = dataclasses.replace(sim, action=dataclasses.replace(sim.action, representation="joint_residual"))
    with pytest.raises(ValueError, match="representation"):
        DeviceDexEnv(other, refs, model=model, index=index)


def test_rslrl_wrapper_matches_the_numpy_one(setup):
    """The one adapter on both kernel sets: host arrays converted at its boundary, device tensors passed
    through, the same groups, rewards, dones and statistics."""
    from dsr.sim.rslrl import GROUP_DIMS, RslRlVecEnv

    a, b = make_pair(setup)
    va, vb = RslRlVecEnv(a), RslRlVecEnv(b)
    assert not va.native and vb.native and vb.device == b.device
    ga, gb = va.get_observations(), vb.get_observations()
    for k in va.groups:
        assert gb[k].shape == (N, GROUP_DIMS[k]) and gb[k].dtype == torch.float32
        assert max_diff(ga[k].numpy(), gb[k]) <= 1e-6
    u = torch.as_tensor(np.random.default_rng(2).uniform(-1, 1, (N, 18)), dtype=torch.float32)
    oa, ra, da, ea = va.step(u)
    ob, rb, db, eb = vb.step(u)
    assert max(max_diff(oa[k].numpy(), ob[k]) for k in va.groups) <= 1e-5
    assert max_diff(ra.numpy(), rb) <= 1e-5 and torch.equal(da, db) and db.dtype == torch.long
    assert torch.equal(ea["time_outs"], eb["time_outs"])
    sa, sb = va.drain_stats(), vb.drain_stats()
    assert sa["steps"] == sb["steps"] and sa["episodes"] == sb["episodes"]
    assert abs(sa["return_sum"] - sb["return_sum"]) <= 1e-9 and np.allclose(sa["terms_sum"], sb["terms_sum"])


# -- Warp (CPU device): the same comparison on float32 physics, one scene ---------------------------------------
WARP_STEPS = 12


def test_parity_with_dexenv_on_warp_backend(setup, tmp_path, monkeypatch):
    pytest.importorskip("mujoco_warp", reason="mujoco_warp is not installed (pip install '.[warp]')")
    from dsr.sim.warp_backend import WarpBackend

    monkeypatch.chdir(tmp_path)
    sim, model, index, sampler, refs = setup
    m = copy.copy(model)
    m.opt.timestep = sim.physics.policy_dt / sim.physics.substeps  # as DexEnv sets its own copy's
    a, b = make_pair(setup, backends=(WarpBackend(m, N, device="cpu"), WarpBackend(m, N, device="cpu")))
    worst, _ = run_parity(a, b, WARP_STEPS, np.random.default_rng(0))
    print({k: f"{v:.1e}" for k, v in worst.items()})
    # docs/warp_backend.md's DexEnv tolerances (CPU vs Warp physics); here both run Warp physics, and the
    # controls differ only by the float64 torch-vs-C++ rounding before the float32 cast
    assert worst["b"] == 0.0
    assert worst["f"] <= 5e-3
    assert max(worst[k] for k in ("p_arm", "p_hand", "tau_hat", "priv", "history")) <= 2e-3
    assert worst["reward"] <= 2e-3
