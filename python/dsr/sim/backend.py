"""The physics backend: a narrow interface between the batched environment and a simulator.

The environment only ever talks to a ``PhysicsBackend``: it resets a subset of instances to given (qpos, qvel),
hands over the controls of the next ``substeps`` physics steps of every instance at once, steps, and reads the
state arrays (qpos (N, nq), qvel (N, nv)) and the sensor readings (N, nsensordata), plus a per-instance "diverged"
mask. The readings are those of the last substep, or with ``sensor_reading="mean"`` their mean over the substeps
of the last ``step`` (``SENSOR_READINGS``). Everything the environment observes (contact zone forces included)
comes from the state and the sensors, so that a GPU backend (MuJoCo Warp) can implement the same five calls.

``RolloutBackend`` is the CPU implementation on ``mujoco.rollout``: one threaded C++ call per policy step rolls
every instance forward ``substeps`` steps with its own open-loop controls, using persistent per-thread MjData and
a persistent thread pool. There is no Python loop over instances on the hot path. Per-instance models (for
domain randomization) are private copies of the nominal model made on demand (``instance_model``).

Divergence: MuJoCo resets an MjData whose accelerations blow up (warning BADQACC) and goes on from qpos0, so a
diverged instance shows up as a time that did not advance by ``substeps * timestep``, or a non-finite or huge
state. Such instances are flagged in ``diverged`` and the environment resets only those.
"""
from __future__ import annotations

import abc
import time

import mujoco
import mujoco.rollout
import numpy as np

__all__ = ["SENSOR_READINGS", "PhysicsBackend", "RolloutBackend"]

#: What ``sensordata()`` reports of a ``step`` of S substeps. "last": the readings of its last physics step.
#: "mean": their mean over its S physics steps: for a contact sensor, the contact impulse over the policy step
#: divided by its duration. Contacts under a steady grip chatter from one substep to the next (MuJoCo's soft
#: contacts), so the last substep alone samples that chatter: on held-out hammer rollouts a zone's state flips on
#: 4.7 % of policy steps with "last" and 2.0 % with "mean" (docs/experiments.md, "The contact state of a policy
#: step").
SENSOR_READINGS = ("last", "mean")

_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
_CTRL = mujoco.mjtState.mjSTATE_CTRL.value


def _check_reading(reading: str) -> None:
    if reading not in SENSOR_READINGS:
        raise ValueError(f"sensor_reading: expected one of {list(SENSOR_READINGS)}, got {reading!r}")


class PhysicsBackend(abc.ABC):
    """N independent instances of one model (same sizes); arrays are float64, instance-major."""

    num_envs: int
    nq: int
    nv: int
    nu: int
    nsensordata: int
    timestep: float

    @abc.abstractmethod
    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Sets instances env_ids (M,) int to qpos (M, nq), qvel (M, nv), zero actuation state and time."""

    @abc.abstractmethod
    def set_controls(self, ctrl: np.ndarray) -> None:
        """ctrl (N, S, nu): the controls of the next S physics steps of every instance (copied)."""

    @abc.abstractmethod
    def step(self, substeps: int) -> None:
        """Advances every instance ``substeps`` physics steps with the controls set last."""

    @abc.abstractmethod
    def qpos(self) -> np.ndarray:
        """(N, nq) after the last step (a view; do not write)."""

    @abc.abstractmethod
    def qvel(self) -> np.ndarray:
        """(N, nv) after the last step (a view; do not write)."""

    #: one of SENSOR_READINGS: what ``sensordata`` reports of a step (``set_sensor_reading``)
    sensor_reading: str = "last"

    def set_sensor_reading(self, reading: str) -> None:
        """Makes ``sensordata`` report ``reading`` (one of SENSOR_READINGS) from the next ``step`` on. A backend
        that does not override this reads the last substep only.

        Raises:
            ValueError: an unknown reading, or one this backend cannot give.
        """
        _check_reading(reading)
        if reading != "last":
            raise ValueError(f"{type(self).__name__} reads its sensors at the last substep only, not {reading!r} "
                             f"(sim.observation.contact_reading: expected 'last' with this backend)")
        self.sensor_reading = reading

    @abc.abstractmethod
    def sensordata(self) -> np.ndarray:
        """(N, nsensordata) of the last ``step`` as ``sensor_reading`` says (zeros right after a reset)."""

    @abc.abstractmethod
    def diverged(self) -> np.ndarray:
        """(N,) bool: instances whose last step diverged (MuJoCo warning or non-finite/huge state)."""

    @abc.abstractmethod
    def instance_model(self, env_id: int) -> mujoco.MjModel:
        """The (private, writable) model of one instance, for per-instance parameters."""

    def close(self) -> None:  # noqa: B027 - optional
        """Releases threads and buffers."""


class RolloutBackend(PhysicsBackend):
    """CPU backend on ``mujoco.rollout.Rollout`` (persistent pool of ``nthread`` threads, one MjData each).

    Args:
        model: the compiled nominal model (not modified).
        num_envs: N.
        nthread: worker threads (0: run on the calling thread).
        max_qvel: |qvel| beyond this flags an instance as diverged.
        chunk_size: instances per pool task (None: mujoco's default, max(1, N / (10 nthread))).
        sensor_reading: one of SENSOR_READINGS: the last substep's sensor readings, or their mean over a step.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, nthread: int = 1, max_qvel: float = 1.0e3,
                 chunk_size: int | None = None, sensor_reading: str = "last"):
        if num_envs < 1:
            raise ValueError(f"num_envs: expected >= 1, got {num_envs}")
        self.set_sensor_reading(sensor_reading)
        self.model = model
        self.num_envs = int(num_envs)
        self.nthread = int(nthread)
        self.nq, self.nv, self.nu, self.na = model.nq, model.nv, model.nu, model.na
        self.nsensordata = model.nsensordata
        self.timestep = float(model.opt.timestep)
        self.max_qvel = float(max_qvel)
        self.nstate = mujoco.mj_stateSize(model, _FULLPHYSICS)
        self._models: list[mujoco.MjModel] = [model] * self.num_envs
        self._private = np.zeros(self.num_envs, dtype=bool)
        self._datas = [mujoco.MjData(model) for _ in range(max(1, self.nthread))]
        self._pool = mujoco.rollout.Rollout(nthread=self.nthread)
        n = self.num_envs
        data = mujoco.MjData(model)
        self._state = np.empty((n, self.nstate))
        mujoco.mj_getState(model, data, self._state[0], _FULLPHYSICS)
        self._state[:] = self._state[0]
        self._warmstart = np.zeros((n, self.nv))
        self._ctrl = np.zeros((n, 1, self.nu))
        self._out_state = np.empty((n, 1, self.nstate))
        self._out_sensor = np.zeros((n, 1, max(self.nsensordata, 0)))
        self._sensor_reading = np.zeros((n, self.nsensordata))
        self._diverged = np.zeros(n, dtype=bool)
        self._chunk_size = chunk_size if chunk_size is not None else max(1, n // (max(1, self.nthread) * 10))
        self.warning_count = 0  # instance steps that raised a MuJoCo warning (reset by MuJoCo), cumulative
        self.last_warnings = np.zeros(self.num_envs, dtype=bool)
        self.rollout_seconds = 0.0  # wall time inside mujoco.rollout, cumulative (for throughput accounting)
        self._qpos = self._state[:, 1:1 + self.nq]
        self._qvel = self._state[:, 1 + self.nq:1 + self.nq + self.nv]

    # -- interface ------------------------------------------------------------------------------------------
    def reset(self, env_ids, qpos, qvel) -> None:
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        qpos = np.asarray(qpos, dtype=np.float64).reshape(ids.size, self.nq)
        qvel = np.asarray(qvel, dtype=np.float64).reshape(ids.size, self.nv)
        rows = self._state[ids]
        rows[:, 0] = 0.0
        rows[:, 1:1 + self.nq] = qpos
        rows[:, 1 + self.nq:1 + self.nq + self.nv] = qvel
        rows[:, 1 + self.nq + self.nv:] = 0.0  # act, history, plugin state
        self._state[ids] = rows
        self._sensor_reading[ids] = 0.0
        self._warmstart[ids] = 0.0
        self._diverged[ids] = False

    def set_controls(self, ctrl) -> None:
        ctrl = np.asarray(ctrl, dtype=np.float64)
        if ctrl.ndim != 3 or ctrl.shape[0] != self.num_envs or ctrl.shape[2] != self.nu:
            raise ValueError(f"ctrl: expected shape ({self.num_envs}, S, {self.nu}), got {ctrl.shape}")
        if ctrl.shape != self._ctrl.shape:
            self._ctrl = np.empty_like(ctrl)
        np.copyto(self._ctrl, ctrl)

    def step(self, substeps: int) -> None:
        s = int(substeps)
        if self._ctrl.shape[1] != s:
            raise ValueError(f"substeps: {s} but the controls cover {self._ctrl.shape[1]} steps")
        n = self.num_envs
        if self._out_state.shape[1] != s:
            self._out_state = np.empty((n, s, self.nstate))
            self._out_sensor = np.zeros((n, s, self.nsensordata))
        t_expected = self._state[:, 0] + s * self.timestep
        t0 = time.perf_counter()
        self._pool.rollout(self._models, self._datas, initial_state=self._state, control=self._ctrl,
                           control_spec=_CTRL, skip_checks=True, nstep=s, initial_warmstart=self._warmstart,
                           state=self._out_state, sensordata=self._out_sensor, chunk_size=self._chunk_size)
        self.rollout_seconds += time.perf_counter() - t0
        np.copyto(self._state, self._out_state[:, -1])
        if s >= 2:
            # the solver's warm start for the next call: the last step's acceleration, from its two velocities
            # (the state output has no qacc; a cold start costs the first substep extra solver iterations)
            v = slice(1 + self.nq, 1 + self.nq + self.nv)
            np.subtract(self._out_state[:, -1, v], self._out_state[:, -2, v], out=self._warmstart)
            self._warmstart *= 1.0 / self.timestep
            np.nan_to_num(self._warmstart, copy=False, posinf=0.0, neginf=0.0)
        if self.nsensordata:
            if self.sensor_reading == "mean":
                np.mean(self._out_sensor, axis=1, out=self._sensor_reading)
            else:
                np.copyto(self._sensor_reading, self._out_sensor[:, -1])
        # MuJoCo resets an instance whose acceleration blew up (a BADQACC warning) and carries on from qpos0 at
        # time 0: its clock did not advance by s steps. (The thread MjData's warning counters cannot say which
        # instance raised them, so the clock is the per-instance record.)
        warned = np.abs(self._state[:, 0] - t_expected) > 0.5 * self.timestep
        self.last_warnings = warned
        self.warning_count += int(warned.sum())
        bad = warned.copy()
        bad |= ~np.isfinite(self._state).all(axis=1)
        bad |= np.abs(self._qvel).max(axis=1, initial=0.0) > self.max_qvel
        if self.nsensordata:
            bad |= ~np.isfinite(self._sensor_reading).all(axis=1)
        self._diverged = bad

    def qpos(self) -> np.ndarray:
        return self._qpos

    def qvel(self) -> np.ndarray:
        return self._qvel

    def sensordata(self) -> np.ndarray:
        return self._sensor_reading

    def set_sensor_reading(self, reading: str) -> None:
        _check_reading(reading)
        self.sensor_reading = reading

    def substep_sensordata(self) -> np.ndarray:
        """(N, S, nsensordata): the readings of each of the last ``step``'s S substeps (a view; do not write),
        whatever ``sensor_reading`` says."""
        return self._out_sensor

    def diverged(self) -> np.ndarray:
        return self._diverged

    def instance_model(self, env_id: int) -> mujoco.MjModel:
        i = int(env_id)
        if not self._private[i]:
            self._models[i] = _copy_model(self.model)
            self._private[i] = True
        return self._models[i]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.copy(model)
