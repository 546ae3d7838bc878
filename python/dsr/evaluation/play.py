"""Render one rollout of a teacher (or of kinematic retargeting) to mp4 with MuJoCo's offscreen renderer.

Rendering needs an OpenGL context without a screen: ``MUJOCO_GL=egl`` (Mesa's EGL, software rasterized on a
machine without a GPU) is tried first, then ``osmesa``. Where neither works, ``render_available()`` says why and
``play`` raises ``RuntimeError`` with that reason. Frames are encoded with PyAV (H.264, yuv420p).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

__all__ = ["render_available", "play", "rollout_frames", "write_mp4"]


def render_available() -> tuple[bool, str]:
    """(works, which backend or why not), trying MUJOCO_GL as set, then egl, then osmesa, in subprocesses."""
    import subprocess
    import sys

    probe = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\".1\"/>"
             "</worldbody></mujoco>'); r = mujoco.Renderer(m, 16, 16); d = mujoco.MjData(m); "
             "r.update_scene(d); r.render()")
    tried = []
    for gl in dict.fromkeys([os.environ.get("MUJOCO_GL"), "egl", "osmesa"]):
        if not gl:
            continue
        env = {**os.environ, "MUJOCO_GL": gl}
        r = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
        if r.returncode == 0:
            os.environ["MUJOCO_GL"] = gl  # for this process's later import of the renderer
            return True, gl
        tried.append(f"{gl}: {(r.stderr.strip().splitlines() or ['failed'])[-1]}")
    return False, "; ".join(tried)


def write_mp4(frames: list[np.ndarray], path, fps: float) -> Path:
    """(H, W, 3) uint8 frames -> H.264 mp4, written to a temporary file and renamed."""
    import av

    from dsr.io_utils import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    with atomic_path(path, suffix=".tmp.mp4") as tmp, av.open(str(tmp), mode="w") as c:
        s = c.add_stream("libx264", rate=int(round(fps)))
        s.width, s.height, s.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
        for f in frames:
            fr = av.VideoFrame.from_ndarray(np.ascontiguousarray(f[: s.height, : s.width]), format="rgb24")
            for pkt in s.encode(fr):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)
    return path


def rollout_frames(env, vec_env, policy, steps: int, width: int = 480, height: int = 360, instance: int = 0):
    """Runs ``steps`` policy steps and renders instance ``instance`` after each: (frames, infos)."""
    import mujoco

    renderer = mujoco.Renderer(env.model, height, width)
    data = mujoco.MjData(env.model)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = (0.45, 0.0, 0.15)
    cam.distance, cam.azimuth, cam.elevation = 1.5, 135.0, -25.0
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 1  # the robot's primitive collision geoms are its only geometry without Menagerie meshes
    opt.sitegroup[:] = 0
    frames, infos = [], []
    obs = vec_env.get_observations()
    for _ in range(steps):
        with torch.inference_mode():
            a = policy(obs) if policy is not None else torch.zeros(env.num_envs, vec_env.num_actions)
        obs, _, _, _ = vec_env.step(a)
        infos.append(vec_env.last_info)
        data.qpos[:] = env.backend.qpos()[instance]
        mujoco.mj_forward(env.model, data)
        renderer.update_scene(data, cam, opt)
        frames.append(renderer.render().copy())
    renderer.close()
    return frames, infos


def play(run, out, seed: int = 0, steps: int | None = None) -> str:
    """Renders one episode of a run's last checkpoint (a run folder or a .pt) to ``out`` (mp4)."""
    ok, how = render_available()
    if not ok:
        raise RuntimeError(f"play: no offscreen OpenGL context ({how}); install Mesa's EGL (libegl-mesa0) or OSMesa")
    from dsr.evaluation.harness import load_policy
    from dsr.rl.config import rl_config_from_dict
    from dsr.rl.train import latest_checkpoint, make_env

    p = Path(run)
    ckpt = latest_checkpoint(p) if p.is_dir() else p
    ck = torch.load(ckpt, map_location="cpu", weights_only=False)
    d = dict(ck["dsr_config"])
    d.update(num_envs=1, seed=seed)
    cfg = rl_config_from_dict(d, "play")
    env, vec = make_env(cfg, run_dir=ckpt.parent)
    policy = load_policy(ckpt, vec)
    n = steps or int(env.episode_length()[0])
    frames, infos = rollout_frames(env, vec, policy, n)
    env.close()
    write_mp4(frames, out, fps=1.0 / env.dt)
    done = [i for i, inf in enumerate(infos) if inf["time_outs"][0] or inf["terminated"][0]]
    success = bool(infos[done[0]]["success"][0]) if done else False
    return f"wrote {out} ({len(frames)} frames, {how} rendering): success {success}"
