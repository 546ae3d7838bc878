"""Contact-settings study: physics steps/s in the grasp regime beside a lift-and-hold test, per setting.

For each candidate ``ContactSettings`` (solver, cone, condim, impratio, iterations) on the bottle scene (the
Pringles can, here standing upright on the table), a scripted grasp runs with new targets at 20 Hz (6 physics
steps of 1/120 s per target):

  reach a pre-grasp 10 cm behind the can (1.5 s) -> approach to the grasp pose (1 s) -> close the hand
  (0.7 s) -> lift 10 cm (1 s) -> hold 3 s.

The arm targets come from the C++ DLS IK of the wrist (``dsr.kernels.ArmKinematics.wrist``), the hand targets
from the C++ hand IK (``HandKinematics.ik``) of fingertip points placed around the can (index/middle/ring
wrapped to the far side, the thumb from below, all squeezed 1.5 cm into the surface so that the PD
actuators press). Reported per setting: physics steps/s in the grasp regime (from the closing of the hand to the end of the
hold; only ``mj_step`` is timed; the whole script's figure is ``all_steps_per_s``),
whether the grasp holds (the can ends 8-12 cm above its rest height, within 10 cm of the palm, and slips
less than 2 cm), the drop over the 3 s hold [mm] (the can's height relative to the wrist, start minus end of
the hold), the number of MuJoCo warnings and the solver iterations of the last step of each target (mean).
A setting *keeps the grasp* when it holds with a drop under ``KEEP_DROP_MM``.

steps/s is per thread CPU time of ``mj_step`` (``time.thread_time``), which is less sensitive than wall-clock
time to the other jobs of a shared machine; on an idle machine the two agree.

    PYTHONPATH=python python benchmarks/contact_settings.py [--quick] [--repeats 3] [--render out.png]

"""
from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from dsr import kernels
from dsr.sim.scene import ContactSettings, build_scene

PHYSICS_DT = 1.0 / 120.0
SUBSTEPS = 6  # physics steps per 20 Hz target
CAN_RADIUS = 0.0375
CAN_HALF_HEIGHT = 0.115
TIP_RADIUS = 0.012
TIE = 0.10  # steps/s within 10 % of each other are not told apart on a shared machine
KEEP_DROP_MM = 5.0  # a grasp that slips more than this in the 3 s hold does not keep the can
SQUEEZE = 0.015  # [m] fingertip targets inside the can's surface
CAN_XY = np.array([0.55, 0.0])

# The wrist frame for a side grasp of the upright can: palm (+x) toward +x world, fingers (+z) toward +y world,
# so the can's axis is along the wrist's -y (the thumb side points down).
R_GRASP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
CAN_IN_WRIST = np.array([0.0111 + CAN_RADIUS + 0.002, 0.0, 0.06])  # can axis point in the wrist frame [m]


def grasp_targets(hand: kernels.HandKinematics) -> np.ndarray:
    """(16,) hand joint targets of the grasp: fingertips around the can axis (wrist frame), squeezed inside."""
    xc, _, zc = CAN_IN_WRIST
    rr = CAN_RADIUS + TIP_RADIUS - SQUEEZE

    def on_can(theta_deg: float, y: float) -> np.ndarray:  # theta from the wrist +z toward +x, about the can axis
        t = np.deg2rad(theta_deg)
        return np.array([xc + rr * np.sin(t), y, zc + rr * np.cos(t)])

    tips = np.stack([on_can(35.0, 0.055), on_can(95.0, 0.0435), on_can(95.0, 0.0), on_can(95.0, -0.0435)])
    q, _ = hand.ik(tips)
    return q


#: Script phases [s]: reach the pre-grasp, approach, close the hand, lift, hold.
T_REACH, T_APPROACH, T_CLOSE, T_LIFT, T_HOLD = 1.5, 1.0, 0.7, 1.0, 3.0
HOLD_START_S = T_REACH + T_APPROACH + T_CLOSE + T_LIFT
SCRIPT_S = HOLD_START_S + T_HOLD
#: The open hand of the approach: fingers straight, the thumb folded beside the palm (out of the can's way).
THUMB_OPEN = np.array([0.263, -0.1, 0.8, 1.6])


def wrist_path(t: float, start: tuple, can_centre: np.ndarray):
    """Wrist target (pos (3,), quat wxyz (4,)) at script time t [s], from the start pose (pos, quat)."""
    grasp = can_centre - R_GRASP @ CAN_IN_WRIST
    pre = grasp + np.array([-0.10, 0.0, 0.03])
    lift = grasp + np.array([0.0, 0.0, 0.10])
    q_grasp = kernels.matrix_to_quat(R_GRASP)
    if t < T_REACH:
        s = _smooth(t / T_REACH)
        return start[0] + s * (pre - start[0]), kernels.quat_slerp(start[1], q_grasp, np.array([s]))
    t -= T_REACH
    if t < T_APPROACH:
        s = _smooth(t / T_APPROACH)
        return pre + s * (grasp - pre), q_grasp
    t -= T_APPROACH + T_CLOSE
    if t < 0:
        return grasp, q_grasp
    s = _smooth(t / T_LIFT)
    return grasp + s * (lift - grasp), q_grasp


def _smooth(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)


def lift_and_hold(contact: ContactSettings, render: str | None = None, trace: bool = False) -> dict:
    """Run the scripted grasp once; returns steps/s, held, drop_mm, lift_mm, warnings."""
    import mujoco

    model, idx = build_scene("bottle", contact=contact)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    # stand the can upright at CAN_XY
    data.qpos[idx.object_qpos_adr] = [CAN_XY[0], CAN_XY[1], CAN_HALF_HEIGHT, 1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    arm = kernels.ArmKinematics.wrist()
    hand = kernels.HandKinematics.from_description()
    q_arm = data.qpos[idx.arm_qpos_adr].copy()
    q_open = data.qpos[idx.hand_qpos_adr].copy()
    q_open[:4] = THUMB_OPEN
    q_close = grasp_targets(hand)
    start = arm.fk(q_arm)
    can_centre = np.array([CAN_XY[0], CAN_XY[1], CAN_HALF_HEIGHT])
    rest_z = CAN_HALF_HEIGHT
    n_targets = int(round(SCRIPT_S / (SUBSTEPS * PHYSICS_DT)))
    step_time = grasp_time = 0.0
    steps = grasp_steps = 0
    solver_iters = 0
    hold_rel = []
    for k in range(n_targets):
        t = k * SUBSTEPS * PHYSICS_DT
        p, quat = wrist_path(t, start, can_centre)
        res = arm.ik(p, np.reshape(quat, 4), q_arm)
        q_arm = res.q
        s = _smooth((t - T_REACH - T_APPROACH) / T_CLOSE)
        q_hand = q_open + s * (q_close - q_open)
        data.ctrl[idx.actuator_ids] = np.concatenate([q_arm, q_hand])
        t0 = time.thread_time()
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
        dt = time.thread_time() - t0
        step_time += dt
        if t >= T_REACH + T_APPROACH:  # the hand touches the can from here on
            grasp_time += dt
            grasp_steps += SUBSTEPS
        solver_iters += int(data.solver_niter[0])
        steps += SUBSTEPS
        if trace and k % 10 == 0:
            print(f"  t={t:4.2f} obj={np.round(data.qpos[idx.object_qpos_adr], 3)} wrist={np.round(data.site_xpos[idx.site_wrist], 3)}"
                  f" ncon={data.ncon} hand_err={np.abs(data.qpos[idx.hand_qpos_adr] - q_hand).max():.2f}")
        if t >= HOLD_START_S - 1e-9:
            hold_rel.append(data.qpos[idx.object_qpos_adr[2]] - data.site_xpos[idx.site_wrist][2])
    obj_z = float(data.qpos[idx.object_qpos_adr[2]])
    finite = bool(np.all(np.isfinite(data.qpos)))
    warnings = int(sum(w.number for w in data.warning))
    lift = obj_z - rest_z
    drop = float(hold_rel[0] - hold_rel[-1]) if hold_rel else float("nan")
    near = float(np.linalg.norm(data.qpos[idx.object_qpos_adr[:3]] - data.site_xpos[idx.site_palm]))
    if render:
        _render(model, data, render)
    held = bool(finite and 0.08 <= lift <= 0.12 and near < 0.1 and abs(drop) < 0.02)
    return {"steps_per_s": grasp_steps / grasp_time, "all_steps_per_s": steps / step_time, "held": held, "lift_mm": 1e3 * lift, "drop_mm": 1e3 * drop,
            "warnings": warnings, "solver_iters": solver_iters / n_targets}


def _render(model, data, path: str) -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    import matplotlib.pyplot as plt

    with mujoco.Renderer(model, 480, 640) as r:
        cam = mujoco.MjvCamera()
        cam.lookat[:] = [0.52, 0.0, 0.22]
        cam.distance, cam.azimuth, cam.elevation = 0.75, -150.0, -20.0
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 1
        r.update_scene(data, cam, opt)
        plt.imsave(path, r.render())


def candidates(quick: bool) -> list[tuple[str, ContactSettings]]:
    """One factor at a time around MuJoCo's defaults (Newton, pyramidal, condim 3, impratio 1, 100 iterations),
    the elliptic reference (impratio 10, condim 4) and iteration caps on the promising combinations."""
    rep = dataclasses.replace
    base = ContactSettings(solver="Newton", cone="pyramidal", condim=3, impratio=1.0, iterations=100, ls_iterations=50)
    out = [("base: Newton pyr c3 imp1 it100", base)]
    out += [(f"solver={s}", rep(base, solver=s)) for s in ("CG", "PGS")]
    out += [("cone=elliptic", rep(base, cone="elliptic"))]
    out += [(f"condim={c}", rep(base, condim=c)) for c in (4, 6)]
    out += [(f"impratio={r:g}", rep(base, impratio=r)) for r in (3.0, 10.0)]
    ref = rep(base, cone="elliptic", impratio=10.0, condim=4)
    out += [("elliptic imp10 c4 (reference)", ref), ("elliptic imp10 c3", rep(ref, condim=3))]
    for it in (3, 5, 10, 20):
        ls = min(it, 50)
        out += [(f"base iterations={it}", rep(base, iterations=it, ls_iterations=ls))]
        out += [(f"pyr imp10 iterations={it}", rep(base, impratio=10.0, iterations=it, ls_iterations=ls))]
        out += [(f"elliptic imp10 c3 iterations={it}", rep(ref, condim=3, iterations=it, ls_iterations=ls))]
    out += [("impratio=10, no robot self-collision", rep(base, impratio=10.0, self_collision=False))]
    if quick:
        out = [o for o in out if o[0].startswith(("base:", "elliptic imp10 c4", "impratio=10"))]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the base and the elliptic reference")
    ap.add_argument("--repeats", type=int, default=10, help="runs per setting (the best steps/s is reported)")
    ap.add_argument("--render", default=None, help="PNG of the final frame with the chosen setting")
    args = ap.parse_args(argv)
    print(f"bottle scene, timestep {ContactSettings().timestep:.5f} s, targets at 20 Hz; steps/s = best of "
          f"{args.repeats} runs (thread CPU time of mj_step)")
    print(f"{'setting':<36} {'grasp/s':>8} {'all/s':>7} {'held':>5} {'lift mm':>8} {'drop mm':>8} {'iters':>6} {'warn':>5}")
    cands = candidates(args.quick)
    runs = {name: [] for name, _ in cands}
    for _ in range(args.repeats):  # round-robin, so that load changes of a shared machine hit every setting
        for name, cs in cands:
            runs[name].append(lift_and_hold(cs))
    rows = []
    for name, cs in cands:
        rs = runs[name]
        best = max(r["steps_per_s"] for r in rs)
        best_all = max(r["all_steps_per_s"] for r in rs)
        r = rs[0]
        keeps = all(x["held"] and abs(x["drop_mm"]) < KEEP_DROP_MM for x in rs)
        rows.append((name, cs, best, keeps))
        print(f"{name:<36} {best:8.0f} {best_all:7.0f} {str(r['held']):>5} {r['lift_mm']:8.1f} {r['drop_mm']:8.2f} "
              f"{r['solver_iters']:6.1f} {r['warnings']:5d}{'' if keeps else '  (does not keep the grasp)'}", flush=True)
    # dropping robot self-collision is a modelling choice (fingers would pass through each other), not a contact
    # setting: it is measured for information and left out of the choice
    kept = [row for row in rows if row[3] and row[1].self_collision]
    if kept:
        top = max(row[2] for row in kept)
        # figures within TIE of the fastest are ties (timing noise); among them the larger iteration cap wins
        ties = [row for row in kept if row[2] >= (1.0 - TIE) * top]
        name, cs, best, _ = max(ties, key=lambda row: (row[1].iterations, row[2]))
        print(f"fastest setting that keeps the grasp (ties within {TIE:.0%} go to the larger iteration cap): "
              f"{name}: {best:.0f} steps/s\n  {cs}")
        if args.render:
            lift_and_hold(cs, render=args.render)
    else:
        print("no setting keeps the grasp")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
