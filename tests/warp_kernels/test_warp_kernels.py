"""Warp kernels (dsr.warp_kernels) against the torch kernels (dsr.torch_kernels) on Warp's CPU device: the fused
controls kernel against the torch kernel set's own actions + controls code (TorchKernels.actions / .controls)
on random actions (non-finite and out-of-range components included), random residual / interpolator states and
reference frames, rows pushed against the arm's joint limits (the IK's locking passes), both rotation
compositions, shuffled actuator columns; the arm IK, the hand IK and the reward kernel on their own.

Tolerances: float64 kernels against float64 torch within 1e-9 (the same operations in the same order; measured
~1e-13). float32 kernels against float64 torch: the residual and quintic round at float32's 6e-8 relative; the
arm IK stops anywhere inside its convergence ball (|e_pos| < 1e-5 m, |e_rot| < 1e-4 rad), so the float32 and
float64 solutions differ by up to ~|J^+| x tol (measured <= 3e-5 rad); 2e-4 rad is held.

Compile time: the first run compiles every kernel with Warp's bundled clang (~16 s per precision for the controls
kernel on 2 shared cores, a few s for the others); later runs load them from the kernel cache
(~/.cache/warp or $DSR_WARP_CACHE) in well under a second.
"""
import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

wp = pytest.importorskip("warp", reason="warp-lang is not installed (pip install '.[warp]')")

from dsr.kernels.arm import ArmIkSettings  # noqa: E402
from dsr.kernels.residual import ResidualParams  # noqa: E402
from dsr.sim.device_env import TorchKernels  # noqa: E402
from dsr.torch_kernels.arm import TorchArmKinematics  # noqa: E402
from dsr.torch_kernels.hand import TorchHandKinematics  # noqa: E402
from dsr.torch_kernels.quintic import TorchQuinticInterpolator  # noqa: E402
from dsr.torch_kernels.residual import TorchResidualIntegrator  # noqa: E402
from dsr.torch_kernels.reward import TorchTeacherReward  # noqa: E402
from dsr.warp_kernels import require_warp  # noqa: E402
from dsr.warp_kernels._common import as_warp, real_of, reals  # noqa: E402

N, S, DT = 48, 6, 0.05
TOL64, TOL32 = 1e-9, 2e-4
HOME = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])  # the description's q_home
DTYPES = {"float64": (torch.float64, TOL64), "float32": (torch.float32, TOL32)}


@pytest.fixture(scope="module")
def models():
    require_warp()
    return TorchArmKinematics.wrist(), TorchHandKinematics()


def random_problem(arm, hand, rng, steps=3):
    """States, reference frames and actions for ``steps`` policy steps of N rows (float64 CPU tensors)."""
    g = arm.geometry
    # around the home pose, away from the singular configurations (where a DLS iteration that does not converge
    # amplifies rounding differences from one iteration to the next)
    q_arm = np.clip(HOME + rng.normal(0.0, 0.4, (N, 7)), g.q_min + 0.1, g.q_max - 0.1)
    q_arm[: N // 4, 0] = g.q_max[0]  # warm starts on a limit, the references near it (some steps push beyond)
    q_arm[N // 4: N // 2, 6] = g.q_min[6]
    q_ref = q_arm + rng.normal(0.0, 0.05, (N, 7))
    q_ref[: N // 4, 0] = g.q_max[0] - 0.01
    q_ref[N // 4: N // 2, 6] = g.q_min[6] + 0.01
    lo, hi = hand.q_min.numpy(), hand.q_max.numpy()
    q_hand = rng.uniform(lo, hi, (N, 16))
    t = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64))  # noqa: E731
    wrist_pos, wrist_quat = arm.fk(t(q_arm))
    tips = hand.fk(t(q_hand)).reshape(N, 12)
    frames = []
    for k in range(steps):
        p, qt = arm.fk(t(q_ref + k * rng.normal(0.0, 0.02, (N, 7))))
        tp = hand.fk(t(q_hand + rng.normal(0.0, 0.1, (N, 16)))).reshape(N, 12)
        block = torch.cat([p, qt, tp, t(rng.normal(size=(N, 5)))], 1)  # a frame row with other columns beside
        frames.append({"wrist_pos": block[:, 0:3], "wrist_quat": block[:, 3:7], "tips_wrist": block[:, 7:19]})
    actions = []
    for _ in range(steps):
        u = rng.uniform(-1.5, 1.5, (N, 18))
        u[0, 3], u[1, 7], u[2, 0] = np.nan, np.inf, -np.inf
        actions.append(t(u))
    state = dict(u_filtered=t(rng.uniform(-0.5, 0.5, (N, 18))), delta=t(rng.uniform(-0.02, 0.02, (N, 18))),
                 positions=torch.cat([wrist_pos, tips], 1), quat=wrist_quat, v0=t(rng.normal(0.0, 0.1, (N, 15))),
                 w0=t(rng.normal(0.0, 0.3, (N, 3))), arm_warm=t(q_arm))
    return state, frames, actions


def torch_side(arm, hand, state, params, dtype, cols):
    """The torch kernel set's own actions + controls code on a stand-in ``self`` holding these states."""
    ig = TorchResidualIntegrator(N, params, dtype=dtype)
    ig.u_filtered.copy_(state["u_filtered"])
    ig.delta.copy_(state["delta"])
    it = TorchQuinticInterpolator(N, 15, DT, S, dtype=dtype)
    it.positions.copy_(state["positions"])
    it.quat_wxyz.copy_(state["quat"])
    it.v0.copy_(state["v0"])
    it.w0.copy_(state["w0"])
    return SimpleNamespace(num_envs=N, num_actions=18, device=torch.device("cpu"), dtype=dtype,
                           env=SimpleNamespace(substeps=S), integrator=ig, interp=it, arm=arm, hand=hand,
                           ik_settings=ArmIkSettings(max_iterations=20), ik_early_exit=True,
                           act_arm=torch.as_tensor(cols[:7]), act_hand=torch.as_tensor(cols[7:]))


@pytest.mark.parametrize("composition", ["world", "local"])
@pytest.mark.parametrize("precision", list(DTYPES))
def test_controls_kernel_matches_the_torch_kernel_set(models, precision, composition):
    from dsr.warp_kernels.arm import arm_constants
    from dsr.warp_kernels.controls import controls_kernel
    from dsr.warp_kernels.hand import hand_constants
    from dsr.warp_kernels.quintic import quintic_constants
    from dsr.warp_kernels.residual import residual_constants

    arm, hand = models
    dtype, tol = DTYPES[precision]
    real, T = real_of(dtype), reals(real_of(dtype))
    rng = np.random.default_rng(3)
    state, frames, actions = random_problem(arm, hand, rng)
    params = ResidualParams(rotation_composition=composition, dt=DT)
    cols = rng.permutation(23)  # the actuator columns, shuffled: arm cols[:7], hand cols[7:]
    ref = torch_side(arm, hand, state, params, torch.float64, cols)
    # the Warp side: its own copies of the states, in its precision
    w = {k: v.to(dtype).clone() for k, v in state.items()}
    nonfinite = torch.ones(N, dtype=torch.bool)
    ctrl_w = torch.zeros((N, S, 23), dtype=dtype)
    ctrl_t = torch.zeros((N, S, 23), dtype=torch.float64)
    consts = [residual_constants(real, params, "cpu"), quintic_constants(real, DT, S, "cpu"),
              arm_constants(real, arm.geometry, ArmIkSettings(max_iterations=20)), hand_constants(real, None, "cpu")]
    i32 = lambda x: wp.array(np.asarray(x, np.int32), dtype=wp.int32, device="cpu")  # noqa: E731
    kernel = controls_kernel(real)
    q_t = state["arm_warm"].clone()
    for u, fr in zip(actions, frames):
        q_t = TorchKernels.controls(ref, TorchKernels.actions(ref, u), fr, None, ctrl_t, q_t, None)
        frw = {k: v.to(dtype) for k, v in fr.items()}
        wp.launch(kernel, dim=N, device="cpu", inputs=[
            as_warp(u.to(dtype)), as_warp(frw["wrist_pos"], T.vec3), as_warp(frw["wrist_quat"], T.vec4),
            as_warp(frw["tips_wrist"]), as_warp(w["u_filtered"]), as_warp(w["delta"]), as_warp(nonfinite),
            as_warp(w["positions"]), as_warp(w["quat"], T.vec4), as_warp(w["v0"]), as_warp(w["w0"], T.vec3),
            as_warp(w["arm_warm"]), as_warp(ctrl_w), i32(cols[:7]), i32(cols[7:]), *consts])
        diff = (ctrl_w.double() - ctrl_t).abs().max().item()
        print(f"{precision} {composition}: controls differ by {diff:.1e}")
        assert diff <= tol, f"controls differ by {diff:.1e}"
    assert not nonfinite.any() and torch.isfinite(ctrl_w).all()
    assert (w["arm_warm"].double() - q_t).abs().max().item() <= tol
    ig, it = ref.integrator, ref.interp
    for got, want in ((w["u_filtered"], ig.u_filtered), (w["delta"], ig.delta), (w["positions"], it.positions),
                      (w["quat"], it.quat_wxyz), (w["v0"], it.v0), (w["w0"], it.w0)):
        np.testing.assert_allclose(got.double().numpy(), want.numpy(), atol=1e-12 if dtype == torch.float64
                                   else 2e-6 * max(1.0, want.abs().max().item()), rtol=0)
    # the limit rows reached their limits during the steps
    g = arm.geometry
    assert (ctrl_t[: N // 4, :, cols[0]] == float(g.q_max[0])).any()
    assert (ctrl_t[N // 4: N // 2, :, cols[6]] == float(g.q_min[6])).any()


@pytest.mark.parametrize("precision", list(DTYPES))
def test_arm_ik_kernel_matches_torch(models, precision, monkeypatch):
    """Targets partly beyond the joint limits, a quarter of the warm starts on the limits: every row for 0-3
    updates (the locking passes included), the rows the torch IK converges on for 20.

    A row that does not converge (an unreachable target with a joint locked, where the DLS iteration oscillates)
    amplifies the rounding differences of two implementations by x2-x5 per update (measured); such rows are held
    to the limits only."""
    import dsr.torch_kernels.arm as torch_arm
    from dsr.warp_kernels.arm import arm_constants, ik_kernel

    arm, _ = models
    dtype, tol = DTYPES[precision]
    real, T = real_of(dtype), reals(real_of(dtype))
    rng = np.random.default_rng(5)
    g, n = arm.geometry, 256
    q_goal = np.clip(HOME + rng.normal(0.0, 0.5, (n, 7)), g.q_min - 0.3, g.q_max + 0.3)
    pos, quat = arm.fk(torch.as_tensor(q_goal))
    q_init = torch.as_tensor(np.clip(q_goal + rng.normal(0.0, 0.2, (n, 7)), g.q_min, g.q_max))
    q_init[: n // 4] = torch.as_tensor(np.where(q_goal[: n // 4] > HOME, g.q_max, g.q_min))  # on the limits
    solves = []
    damped_step = torch_arm._damped_step
    monkeypatch.setattr(torch_arm, "_damped_step", lambda *a: solves.append(1) or damped_step(*a))
    for it in (0, 1, 2, 3, 20):
        s = ArmIkSettings(max_iterations=it)
        solves.clear()
        want = arm.ik(pos, quat, q_init, s)
        out = torch.empty((n, 7), dtype=dtype)
        wp.launch(ik_kernel(real), dim=n, device="cpu", inputs=[
            arm_constants(real, g, s), as_warp(pos.to(dtype), T.vec3), as_warp(quat.to(dtype), T.vec4),
            as_warp(q_init.to(dtype)), as_warp(out)])
        assert it == 0 or len(solves) > it  # more solves than updates: re-solves without locked joints
        err = (out.double() - want.q).abs().max(dim=1).values
        rows = want.converged if it == 20 else torch.ones(n, dtype=torch.bool)
        assert rows.float().mean() > 0.6
        bound = tol if dtype == torch.float64 else (tol if it == 20 else 1e-5 * (it + 1))
        assert err[rows].max().item() <= bound, (it, err[rows].max().item())
        lo, hi = torch.as_tensor(g.q_min).to(dtype), torch.as_tensor(g.q_max).to(dtype)
        assert torch.all(out >= lo) and torch.all(out <= hi)


@pytest.mark.parametrize("precision", list(DTYPES))
def test_hand_ik_kernel_matches_torch(models, precision):
    from dsr.warp_kernels.hand import hand_constants, ik_kernel

    _, hand = models
    dtype, tol = DTYPES[precision]
    real, T = real_of(dtype), reals(real_of(dtype))
    rng = np.random.default_rng(6)
    lo, hi = hand.q_min.numpy(), hand.q_max.numpy()
    tips = hand.fk(torch.as_tensor(rng.uniform(lo - 0.3, hi + 0.3, (512, 16))))
    tips = tips + torch.as_tensor(rng.normal(0.0, 0.01, tips.shape)) * (torch.arange(512) % 2)[:, None, None]
    want, _ = hand.ik(tips)
    out = torch.empty((512, 16), dtype=dtype)
    wp.launch(ik_kernel(real), dim=512, device="cpu",
              inputs=[hand_constants(real, None, "cpu"), as_warp(tips.to(dtype).contiguous(), T.vec3), as_warp(out)])
    assert (out.double() - want).abs().max().item() <= (1e-12 if dtype == torch.float64 else tol)


def test_reward_kernel_matches_torch(models):
    """Random inputs, some rows latched / bad / with contacts and forces, non-unit quaternions (float64)."""
    from dsr.warp_kernels.reward import reward_constants, reward_kernel

    real, T = wp.float64, reals(wp.float64)
    rng = np.random.default_rng(7)
    n = 64
    t = lambda *s: torch.as_tensor(rng.normal(size=s))  # noqa: E731
    x = dict(object_pos=t(n, 3) * 0.1, object_quat_wxyz=t(n, 4), ref_object_pos=t(n, 3) * 0.1,
             ref_object_quat_wxyz=t(n, 4), fingertip_pos=t(n, 4, 3) * 0.1, ref_fingertip_pos=t(n, 4, 3) * 0.1,
             wrist_pos=t(n, 3), wrist_quat_wxyz=t(n, 4), ref_wrist_pos=t(n, 3), ref_wrist_quat_wxyz=t(n, 4),
             palm_pos=t(n, 3) * 0.1, object_center=t(n, 3) * 0.1, object_radius=t(n).abs() * 0.1,
             contact=(t(n, 11) > 0.3).double(), hand_contact_forces=t(n, 5, 3), arm_contact_forces=t(n, 2, 3),
             joint_vel=t(n, 23))
    latch = torch.as_tensor(rng.integers(0, 2, n), dtype=torch.uint8)
    bad = torch.as_tensor(rng.random(n) < 0.2)
    params = dataclasses.replace(TorchTeacherReward().params, delta=0.15)
    total_t, terms_t, latch_t = TorchTeacherReward(params).compute(**x, latch=latch.clone())
    latch_t = torch.where(bad, latch, latch_t)
    total_t, terms_t = torch.where(bad, 0.0, total_t), torch.where(bad[:, None], 0.0, terms_t)
    total, terms, latch_w = torch.empty(n, dtype=torch.float64), torch.empty((n, 6), dtype=torch.float64), latch.clone()
    v3, v4 = T.vec3, T.vec4
    kinds = [v3, v4, v3, v4, v3, v3, v3, v4, v3, v4, v3, v3, None, None, v3, v3, None]
    wp.launch(reward_kernel(real), dim=n, device="cpu", inputs=[
        *[as_warp(v, k) for v, k in zip(x.values(), kinds)], as_warp(bad), as_warp(latch_w), as_warp(total),
        as_warp(terms), reward_constants(real, params)])
    assert torch.equal(latch_w, latch_t) and latch_t.any() and (~latch_t.bool()).any()
    assert (total - total_t).abs().max().item() <= TOL64
    assert (terms - terms_t).abs().max().item() <= TOL64


def test_missing_warp_is_a_clear_error(monkeypatch):
    import sys

    from dsr.warp_kernels import _common

    monkeypatch.setitem(sys.modules, "warp", None)  # `import warp` raises ImportError
    with pytest.raises(ImportError, match="warp-lang"):
        _common.require_warp()
    assert not _common.warp_available()
