"""A physics backend on MuJoCo Warp (``mujoco_warp``, the GPU port of MuJoCo), behind dsr.sim.backend's interface.

``WarpBackend(model, num_envs, device=None)`` puts the same compiled ``mujoco.MjModel`` that
``dsr.sim.scene.build_scene`` makes on a Warp device (a CUDA GPU, or Warp's CPU device for tests) and steps
``num_envs`` worlds in lock step. The state lives on the device as float32 Warp arrays (MuJoCo Warp has no
float64 mode); it is exposed without copies as torch tensors (``qpos_torch()``, ``qvel_torch()``,
``sensordata_torch()``, ``diverged_torch()``, via ``wp.to_torch``: same memory, no host round trip) and, for
the CPU environment path (DexEnv with its C++ kernels), as float64 NumPy arrays (``qpos()`` etc.), copied from
the device at most once per step and only when read.

One ``step(substeps)`` writes substep k's controls into ``d.ctrl`` and calls ``mujoco_warp.step`` for k = 0..S-1;
on CUDA the S substeps are captured once into a CUDA graph and replayed (one launch per policy step).

Per-instance parameters (domain randomization): ``instance_model(i)`` returns a private writable MjModel copy,
as RolloutBackend does; before the next step the fields listed in :data:`SYNCED_FIELDS` (and ``opt.gravity``) of
every instance touched since the last step are gathered and scattered into per-world (batched) arrays of the
Warp model (MuJoCo Warp indexes each batched model field by ``world % batch``). A field that is first
randomized is expanded from its shared (1, ...) array to (N, ...) then. Writes to any other field of an instance
model have no effect: ``unsynced_changes(i)`` lists them (see docs/warp_backend.md).

Contacts: the scenes' ``contact`` sensors (data="found force", reduce="netforce") are implemented by MuJoCo
Warp, so ``sensordata`` has the CPU backend's layout and meaning (dsr.sim.layout, dsr.sim.scene.read_contacts).

Kernel cache: Warp compiles its kernels on first use (tens of seconds on CPU) and caches the binaries in
``wp.config.kernel_cache_dir`` (default ``~/.cache/warp/<version>``; the env var ``DSR_WARP_CACHE`` overrides
it), so later processes load them.
"""
from __future__ import annotations

import functools
import os

import mujoco
import numpy as np

from dsr.sim.backend import PhysicsBackend, _check_reading

__all__ = ["WarpBackend", "SYNCED_FIELDS", "warp_available", "init_warp"]

#: MjModel fields copied per instance into batched Warp model fields (those DomainRandomizer writes, and
#: the contact parameters next to them). ``opt.gravity`` is synced as well.
SYNCED_FIELDS = ("body_mass", "body_inertia", "body_ipos", "geom_friction", "geom_solref", "geom_solimp",
                 "geom_size", "geom_pos", "geom_rbound", "geom_aabb", "geom_margin", "actuator_gainprm",
                 "actuator_biasprm", "dof_damping", "dof_frictionloss", "dof_armature", "jnt_range", "jnt_stiffness",
                 # the constants mj_setConst recomputes after a mass change (DomainRandomizer calls it)
                 "body_invweight0", "dof_invweight0", "body_subtreemass", "actuator_acc0")
#: instance-model fields DomainRandomizer changes that MuJoCo Warp keeps shared (no per-world copy), taken to
#: do not change the dynamics here: dof_length (the length scale mj_setConst gives rotational dofs, used for
#: MuJoCo's constraint-impedance heuristics and kept nominal on the device),
#: body_simple (the CPU backend's "skip body_ipos" shortcut flags; Warp always applies body_ipos), light_poscom0
#: (rendering)
UNSYNCED_OK = ("dof_length", "body_simple", "light_poscom0")

_INITIALIZED = False


def _device_model_fields() -> set:
    """The field names of mujoco_warp's Model (what can reach the device at all)."""
    import dataclasses

    import mujoco_warp as mjw

    return {f.name for f in dataclasses.fields(mjw.Model)}


def warp_available() -> bool:
    """True when ``mujoco_warp`` and ``warp`` import (the optional extra ``warp``)."""
    try:
        import mujoco_warp  # noqa: F401
        import warp  # noqa: F401
    except Exception:
        return False
    return True


def init_warp(cache_dir: str | None = None, quiet: bool = True):
    """Initializes Warp once (kernel cache dir from ``cache_dir`` or $DSR_WARP_CACHE) and returns the module."""
    global _INITIALIZED
    import warp as wp

    if not _INITIALIZED:
        cache_dir = cache_dir or os.environ.get("DSR_WARP_CACHE")
        if cache_dir:
            wp.config.kernel_cache_dir = str(cache_dir)
        wp.config.quiet = quiet
        wp.init()
        _INITIALIZED = True
    return wp


@functools.cache
def _add_scaled_kernel():
    """The Warp kernel dst += scale * src over (N, K) float32 arrays (the "mean" sensor reading's sum)."""
    wp = init_warp()

    @wp.kernel
    def add_scaled(src: wp.array2d(dtype=wp.float32), scale: wp.float32, dst: wp.array2d(dtype=wp.float32)):
        i, j = wp.tid()
        dst[i, j] = dst[i, j] + scale * src[i, j]

    return add_scaled


class WarpBackend(PhysicsBackend):
    """``num_envs`` worlds of one model on MuJoCo Warp.

    Args:
        model: the compiled nominal model (not modified; e.g. ``build_scene(task)[0]``).
        num_envs: N worlds.
        device: a Warp device ("cuda:0", "cpu", ...; None: Warp's default, the first GPU if there is one).
        max_qvel: |qvel| beyond this flags a world as diverged (as RolloutBackend).
        nconmax: contacts per world allocated (the pool holds N * nconmax; a world may use more while others
            use fewer).
        njmax: constraint rows per world (no world may exceed it; overflow is counted in ``last_warnings``).
        use_graph: capture the substeps into a CUDA graph (None: on CUDA devices only).
        sensor_reading: one of dsr.sim.backend.SENSOR_READINGS: the last substep's sensor readings, or their mean
            over a step (accumulated on the device, inside the captured graph).
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, device: str | None = None, max_qvel: float = 1.0e3,
                 nconmax: int = 96, njmax: int = 384, use_graph: bool | None = None, sensor_reading: str = "last"):
        if num_envs < 1:
            raise ValueError(f"num_envs: expected >= 1, got {num_envs}")
        _check_reading(sensor_reading)
        wp = init_warp()
        import mujoco_warp as mjw
        import torch

        self._wp, self._mjw, self._torch = wp, mjw, torch
        self.model = model
        self.num_envs = n = int(num_envs)
        self.nq, self.nv, self.nu, self.na = model.nq, model.nv, model.nu, model.na
        self.nsensordata = model.nsensordata
        self.timestep = float(model.opt.timestep)
        self.max_qvel = float(max_qvel)
        self.device = wp.get_device(device)
        self.torch_device = wp.device_to_torch(self.device)
        self.use_graph = self.device.is_cuda if use_graph is None else bool(use_graph and self.device.is_cuda)
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(model)
            self.d = mjw.make_data(model, nworld=n, nconmax=int(nconmax), njmax=int(njmax))
        t = lambda a: wp.to_torch(a)  # noqa: E731  (shares the memory)
        self._qpos_t, self._qvel_t = t(self.d.qpos), t(self.d.qvel)
        self._ctrl_t, self._time_t = t(self.d.ctrl), t(self.d.time)
        self._act_t = t(self.d.act) if self.na else None
        self._warm_t = t(self.d.qacc_warmstart)
        self._sens_t = t(self.d.sensordata) if self.nsensordata else torch.zeros((n, 0), device=self.torch_device)
        self._sens_mean = None  # wp.array (N, nsensordata): the mean over a step's substeps ("mean" reading)
        self._reading_t = self._sens_t
        self._overflow_t = t(self.d.overflow)
        self._qfrc_applied_t = t(self.d.qfrc_applied)
        self._xfrc_applied_t = t(self.d.xfrc_applied)
        # the initial state: qpos0, qvel 0 (as a fresh MjData, like RolloutBackend)
        self._qpos_t[:] = torch.as_tensor(np.asarray(model.qpos0), dtype=torch.float32, device=self.torch_device)
        self._qvel_t.zero_()
        self._ctrl_buf = None  # wp.array (S, N, nu): substep k's controls, contiguous per substep
        self._ctrl_buf_t = None
        self._graph = None
        self._graph_substeps = -1
        self._steps_run = 0
        self._diverged_t = torch.zeros(n, dtype=torch.bool, device=self.torch_device)
        self.last_warnings = np.zeros(n, dtype=bool)
        self.warning_count = 0
        self.overflow_count = 0  # world steps whose contacts or constraint rows overflowed the buffers
        self.rollout_seconds = 0.0  # wall time inside step(), cumulative (synchronized)
        # host (float64) copies for the CPU environment path, refreshed lazily after each step / reset
        self._host = {"qpos": np.zeros((n, self.nq)), "qvel": np.zeros((n, self.nv)),
                      "sensordata": np.zeros((n, self.nsensordata)), "diverged": np.zeros(n, dtype=bool)}
        self._host_fresh = dict.fromkeys(self._host, False)
        # per-instance models and the batched Warp fields they feed
        self._models: dict[int, mujoco.MjModel] = {}
        self._dirty: set[int] = set()
        self._batched: set[str] = set()
        self.set_sensor_reading(sensor_reading)

    def set_sensor_reading(self, reading: str) -> None:
        """As PhysicsBackend's; "mean" sums each substep's readings on the device, inside the captured graph."""
        _check_reading(reading)
        self.sensor_reading = reading
        if reading == "mean" and self.nsensordata and self._sens_mean is None:
            with self._wp.ScopedDevice(self.device):
                self._sens_mean = self._wp.zeros_like(self.d.sensordata)
        if reading == "last":
            self._sens_mean = None
        self._reading_t = self._sens_t if self._sens_mean is None else self._wp.to_torch(self._sens_mean)
        self._graph = None  # the substeps to capture changed
        self._host_fresh = dict.fromkeys(self._host, False)

    # -- torch views (device, float32, no copy) ----------------------------------------------------------------
    def qpos_torch(self):
        """(N, nq) float32 torch tensor on the device, the backend's own memory (do not write)."""
        return self._qpos_t

    def qvel_torch(self):
        """(N, nv) float32 torch tensor on the device (do not write)."""
        return self._qvel_t

    def sensordata_torch(self):
        """(N, nsensordata) float32 torch tensor on the device: the readings of the last physics step, or their
        mean over the last step's substeps (``sensor_reading``)."""
        return self._reading_t

    def diverged_torch(self):
        """(N,) bool torch tensor on the device."""
        return self._diverged_t

    # -- interface ------------------------------------------------------------------------------------------
    def reset(self, env_ids, qpos, qvel) -> None:
        torch = self._torch
        dev = self.torch_device
        ids = torch.as_tensor(np.asarray(env_ids, dtype=np.int64).reshape(-1) if not torch.is_tensor(env_ids)
                              else env_ids.reshape(-1).long(), device=dev)
        m = int(ids.numel())
        if m == 0:
            return
        qpos = torch.as_tensor(qpos, device=dev).reshape(m, self.nq).to(torch.float32)
        qvel = torch.as_tensor(qvel, device=dev).reshape(m, self.nv).to(torch.float32)
        self._qpos_t[ids] = qpos
        self._qvel_t[ids] = qvel
        self._time_t[ids] = 0.0
        self._warm_t[ids] = 0.0
        self._qfrc_applied_t[ids] = 0.0
        self._xfrc_applied_t[ids] = 0.0
        if self._act_t is not None:
            self._act_t[ids] = 0.0
        if self.nsensordata:
            self._sens_t[ids] = 0.0
            self._reading_t[ids] = 0.0
        self._diverged_t[ids] = False
        self._host_fresh = dict.fromkeys(self._host, False)

    def set_controls(self, ctrl) -> None:
        torch = self._torch
        ctrl = torch.as_tensor(ctrl)
        if ctrl.ndim != 3 or ctrl.shape[0] != self.num_envs or ctrl.shape[2] != self.nu:
            raise ValueError(f"ctrl: expected shape ({self.num_envs}, S, {self.nu}), got {tuple(ctrl.shape)}")
        s = int(ctrl.shape[1])
        if self._ctrl_buf is None or self._ctrl_buf.shape[0] != s:
            self._ctrl_buf = self._wp.zeros((s, self.num_envs, self.nu), dtype=float, device=self.device)
            self._ctrl_buf_t = self._wp.to_torch(self._ctrl_buf)
            self._graph = None
        self._ctrl_buf_t.copy_(ctrl.transpose(0, 1))  # (S, N, nu); converts dtype and device

    def step(self, substeps: int) -> None:
        import time

        s = int(substeps)
        if self._ctrl_buf is None or self._ctrl_buf.shape[0] != s:
            have = 0 if self._ctrl_buf is None else self._ctrl_buf.shape[0]
            raise ValueError(f"substeps: {s} but the controls cover {have} steps")
        t0 = time.perf_counter()
        self._sync_params()
        wp = self._wp
        with wp.ScopedDevice(self.device):
            if self.use_graph and self._steps_run >= 1:  # the first call compiles, outside any capture
                if self._graph is None or self._graph_substeps != s:
                    with wp.ScopedCapture(device=self.device) as cap:
                        self._substeps(s)
                    self._graph, self._graph_substeps = cap.graph, s
                wp.capture_launch(self._graph)
            else:
                self._substeps(s)
        self._steps_run += 1
        self._check()
        if self.device.is_cuda:
            wp.synchronize_device(self.device)
        self.rollout_seconds += time.perf_counter() - t0
        self._host_fresh = dict.fromkeys(self._host, False)

    def _substeps(self, s: int) -> None:
        wp, mjw = self._wp, self._mjw
        if self._sens_mean is not None:
            self._sens_mean.zero_()
        for k in range(s):
            wp.copy(self.d.ctrl, self._ctrl_buf[k])
            mjw.step(self.m, self.d)
            if self._sens_mean is not None:
                wp.launch(_add_scaled_kernel(), dim=self._sens_mean.shape,
                          inputs=[self.d.sensordata, 1.0 / s, self._sens_mean])

    def _check(self) -> None:
        """Divergence (on the device) and buffer overflow (a warning) of the last step."""
        torch = self._torch
        q, v = self._qpos_t, self._qvel_t
        bad = ~torch.isfinite(q).all(dim=1) | ~torch.isfinite(v).all(dim=1)
        bad |= v.abs().amax(dim=1) > self.max_qvel
        if self.nsensordata:
            bad |= ~torch.isfinite(self._reading_t).all(dim=1)
        self._diverged_t.copy_(bad)
        over = (self._overflow_t != 0).cpu().numpy()
        self.last_warnings = over
        self.overflow_count += int(over.sum())
        self.warning_count += int(over.sum())
        if over.any():
            self._overflow_t.zero_()

    def _host_array(self, name: str, src) -> np.ndarray:
        if not self._host_fresh[name]:
            np.copyto(self._host[name], src.detach().cpu().numpy())
            self._host_fresh[name] = True
        return self._host[name]

    def qpos(self) -> np.ndarray:
        return self._host_array("qpos", self._qpos_t)

    def qvel(self) -> np.ndarray:
        return self._host_array("qvel", self._qvel_t)

    def sensordata(self) -> np.ndarray:
        return self._host_array("sensordata", self._reading_t)

    def diverged(self) -> np.ndarray:
        return self._host_array("diverged", self._diverged_t)

    # -- per-instance parameters ----------------------------------------------------------------------------
    def instance_model(self, env_id: int) -> mujoco.MjModel:
        """The private model of world env_id; its SYNCED_FIELDS and opt.gravity reach the device at the next
        step (any other change has no effect: see unsynced_changes)."""
        import copy

        i = int(env_id)
        if not 0 <= i < self.num_envs:
            raise ValueError(f"env_id: expected 0 <= env_id < {self.num_envs}, got {env_id}")
        if i not in self._models:
            self._models[i] = copy.copy(self.model)
        self._dirty.add(i)
        return self._models[i]

    def _batched_field(self, name: str):
        """The torch view of model field ``name`` with one row per world (expanded from the shared row once)."""
        wp, torch = self._wp, self._torch
        owner, attr = (self.m.opt, "gravity") if name == "opt.gravity" else (self.m, name)
        arr = getattr(owner, attr)
        if name not in self._batched:
            if arr.shape[0] != self.num_envs:
                shared = wp.to_torch(arr)
                full = shared[:1].expand(self.num_envs, *shared.shape[1:]).contiguous()
                arr = wp.from_torch(full, dtype=arr.dtype)
                setattr(owner, attr, arr)
                self._graph = None  # the captured graph holds the old array's address
            self._batched.add(name)
        return wp.to_torch(arr)

    def _sync_params(self) -> None:
        if not self._dirty:
            return
        torch = self._torch
        ids = np.array(sorted(self._dirty), dtype=np.int64)
        rows = torch.as_tensor(ids, device=self.torch_device)
        models = [self._models[int(i)] for i in ids]
        for name in SYNCED_FIELDS + ("opt.gravity",):
            if name == "opt.gravity":
                vals = np.stack([np.asarray(mm.opt.gravity) for mm in models])
                nominal = np.asarray(self.model.opt.gravity)[None]
            else:
                vals = np.stack([getattr(mm, name) for mm in models])
                nominal = getattr(self.model, name)[None]
            if name not in self._batched and np.array_equal(vals, np.broadcast_to(nominal, vals.shape)):
                continue  # still the nominal value everywhere: keep the shared array
            dst = self._batched_field(name)
            dst[rows] = torch.as_tensor(vals.reshape(dst[rows].shape), dtype=dst.dtype, device=self.torch_device)
        self._dirty.clear()

    def unsynced_changes(self, env_id: int) -> list[str]:
        """Names of the instance model's array fields that differ from the nominal model but are not synced to
        the device (empty for the fields DomainRandomizer writes)."""
        i = int(env_id)
        if i not in self._models:
            return []
        mm, nom = self._models[i], self.model
        out = []
        device_fields = _device_model_fields()
        for name in dir(nom):
            if name.startswith("_") or name in SYNCED_FIELDS or name in UNSYNCED_OK or name not in device_fields:
                continue  # synced, or a host-only field the device model has no copy of (body_sameframe, ...)
            a = getattr(nom, name, None)
            if isinstance(a, np.ndarray) and a.size and not np.array_equal(a, getattr(mm, name), equal_nan=True):
                out.append(name)
        for name in ("timestep", "impratio", "tolerance", "noslip_iterations", "iterations", "ls_iterations"):
            if getattr(mm.opt, name) != getattr(nom.opt, name):
                out.append(f"opt.{name}")
        return out

    def close(self) -> None:
        self._graph = None
