"""Per-instance reference trajectories tau_hat: any (T, 93) array in the dsr.data.features layout, decoded once
when it is assigned, so that a policy step only indexes precomputed arrays.

Frame rate: one reference frame per policy step (20 Hz). Fingertips are keypoints 4, 9, 14, 19 (the tips of the
thumb, index, middle and ring fingers in the dsr25 layout, wrist frame).
"""
from __future__ import annotations

import numpy as np

from dsr import kernels
from dsr.data.features import FEATURE_SLICES
from dsr.data.hand import FINGERTIP_KEYPOINTS
from dsr.data.schema import FEATURE_DIM

__all__ = ["ReferenceBank", "FINGERTIP_KEYPOINTS"]



class ReferenceBank:
    """Decoded references of N instances, padded to the longest (frames past the end repeat the last one).

    Arrays (N, T, ...): wrist_pos (3), wrist_quat (4 wxyz), wrist_rot6d (6), object_pos (3), object_quat (4),
    object_rot6d (6), tips_wrist (12, wrist frame), tips_world (12); length (N,) int. With ``keep_features``
    also ``features`` (N, T, 93), the assigned arrays themselves (padded the same way), which a mid-episode
    re-query splices (dsr.sim.requery); None without.
    """

    def __init__(self, num_envs: int, max_len: int = 1, keep_features: bool = False):
        self.num_envs = int(num_envs)
        self.length = np.ones(self.num_envs, dtype=np.int64)
        self.keep_features = bool(keep_features)
        self.features = None
        self._alloc(max(1, int(max_len)))

    # the decoded fields, packed side by side in one (N, T, 50) buffer: a policy step's frame() is then one
    # gather of 50 contiguous numbers per instance instead of eight scattered ones (the bank is large, so the
    # scattered reads were cache and TLB misses)
    _FIELDS = {"wrist_pos": 3, "wrist_quat": 4, "wrist_rot6d": 6, "object_pos": 3, "object_quat": 4,
               "object_rot6d": 6, "tips_wrist": 12, "tips_world": 12}

    def _alloc(self, t: int, keep: bool = False):
        n = self.num_envs
        width = sum(self._FIELDS.values())
        packed = np.zeros((n, t, width))
        self._columns = {}
        start = 0
        for name, d in self._FIELDS.items():
            self._columns[name] = slice(start, start + d)
            start += d
        if keep:
            old = self._packed
            packed[:, :old.shape[1]] = old
            packed[:, old.shape[1]:] = old[:, -1:]
        self._packed = packed
        if self.keep_features:
            feats = np.zeros((n, t, FEATURE_DIM))
            if keep and self.features is not None:
                old_f = self.features
                feats[:, :old_f.shape[1]] = old_f
                feats[:, old_f.shape[1]:] = old_f[:, -1:]
            self.features = feats
        for name, cols in self._columns.items():
            view = packed[:, :, cols]  # the (N, T, d) field, a view: writes through indexing reach the buffer
            if not keep:
                if name.endswith("quat"):
                    view[..., 0] = 1.0
                if name.endswith("rot6d"):
                    view[..., 0] = view[..., 4] = 1.0
            setattr(self, name, view)
        self.max_len = t

    @property
    def packed(self) -> np.ndarray:
        """(N, T, 50) every decoded field side by side, in ``columns`` order (the bank's own buffer: do not
        write; a longer reference replaces it with a larger one)."""
        return self._packed

    @property
    def columns(self) -> dict:
        """Field name -> the slice of its columns in ``packed`` (and in a ``frame()`` row)."""
        return dict(self._columns)

    def assign(self, env_ids, refs) -> None:
        """refs: (M, T, 93) array or a list of M (T_i, 93) arrays for instances env_ids (M,)."""
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        if isinstance(refs, np.ndarray) and refs.ndim == 3:
            refs = list(refs)
        if len(refs) != ids.size:
            raise ValueError(f"references: expected {ids.size} trajectories, got {len(refs)}")
        arrs = [np.asarray(r, dtype=np.float64) for r in refs]
        for k, a in enumerate(arrs):
            if a.ndim != 2 or a.shape[1] != FEATURE_DIM or a.shape[0] < 1 or not np.isfinite(a).all():
                raise ValueError(f"references[{k}]: expected a finite (T, {FEATURE_DIM}) array, got {a.shape}")
        t_max = max(a.shape[0] for a in arrs)
        if t_max > self.max_len:
            self._alloc(t_max, keep=True)
        # pad each to max_len by repeating its last frame, then decode all frames in single batched calls
        T = self.max_len
        stack = np.empty((ids.size, T, FEATURE_DIM))
        for k, a in enumerate(arrs):
            stack[k, :a.shape[0]] = a
            stack[k, a.shape[0]:] = a[-1]
        flat = stack.reshape(-1, FEATURE_DIM)
        wr = np.ascontiguousarray(flat[:, FEATURE_SLICES["wrist_rot6d"]])
        orr = np.ascontiguousarray(flat[:, FEATURE_SLICES["object_rot6d"]])
        R_w = kernels.rot6d_to_matrix(wr)
        R_o = kernels.rot6d_to_matrix(orr)
        kp = flat[:, FEATURE_SLICES["keypoints"]].reshape(-1, 25, 3)[:, FINGERTIP_KEYPOINTS]  # (M T, 4, 3)
        w_pos = flat[:, FEATURE_SLICES["wrist_pos"]]
        tips_world = np.einsum("nij,nkj->nki", R_w, kp) + w_pos[:, None]
        shape = (ids.size, T)
        self.wrist_pos[ids] = w_pos.reshape(*shape, 3)
        self.wrist_quat[ids] = kernels.matrix_to_quat(R_w).reshape(*shape, 4)
        self.wrist_rot6d[ids] = kernels.matrix_to_rot6d(R_w).reshape(*shape, 6)
        self.object_pos[ids] = flat[:, FEATURE_SLICES["object_pos"]].reshape(*shape, 3)
        self.object_quat[ids] = kernels.matrix_to_quat(R_o).reshape(*shape, 4)
        self.object_rot6d[ids] = kernels.matrix_to_rot6d(R_o).reshape(*shape, 6)
        self.tips_wrist[ids] = kp.reshape(*shape, 12)
        self.tips_world[ids] = tips_world.reshape(*shape, 12)
        self.length[ids] = [a.shape[0] for a in arrs]
        if self.features is not None:
            self.features[ids] = stack

    def frame(self, t: np.ndarray) -> dict:
        """t (N,) int step of every instance (clamped to its length) -> dict of (N, ...) arrays at that frame
        (column views of one fresh (N, 50) array: row-strided, not C-contiguous)."""
        t = np.minimum(np.asarray(t, dtype=np.int64), self.length - 1)
        T = self._packed.shape[1]
        flat = self._packed.reshape(self.num_envs * T, -1)
        block = flat.take(np.arange(self.num_envs) * T + t, axis=0)
        return {name: block[:, cols] for name, cols in self._columns.items()}
