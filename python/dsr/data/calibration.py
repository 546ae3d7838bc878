"""Glove-to-wrist-cube calibration (App. A.1): the fixed rigid transform T_S_to_W from the Manus glove's skeleton
frame S to the ArUco wrist-cube frame W.

Each static sample j gives a fingertip ``p_S[j]`` in S (from the glove), the same physical point ``p_C[j]`` in
the camera frame C, and the cube pose ``T_W_to_C[j]`` (the paper's ^C T_W(j)). The camera point is moved into
the cube frame, ``p_W[j] = T_W_to_C[j]^-1 p_C[j]``, and

    min over R, t of  sum_j rho(|| p_W[j] - (R p_S[j] + t) ||)

is solved in three stages: (1) SVD (Kabsch) on all samples, reflection case handled; (2) outlier rejection by
the residuals of that fit, repeated on the retained set until it no longer changes (``max_rejection_rounds=1``
is the paper's single pass); (3) IRLS with a Huber loss on the inliers. ``method="svd"`` stops after (1) and
``method="huber"`` runs (3) on all samples without (2); both exist to show what the full pipeline buys.

Units: metres. See docs/calibration.md for the frame chain and the sample file formats.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dsr.io_utils import atomic_write_json

__all__ = [
    "CalibrationSamples",
    "CalibrationResult",
    "load_samples",
    "save_samples_json",
    "points_in_wrist_cube",
    "kabsch",
    "huber_irls",
    "calibrate",
    "calibrate_samples",
    "save_calibration",
    "load_calibration",
    "make_transform",
    "invert_transform",
    "check_transforms",
]

METHODS = ("robust", "svd", "huber")


# --------------------------------------------------------------------------------------------------------------
# Homogeneous transforms and validation
# --------------------------------------------------------------------------------------------------------------


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation and (..., 3) translation -> (..., 4, 4) homogeneous transform."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of (..., 4, 4) rigid transforms: T_a_to_b -> T_b_to_a, using R^T (no general matrix inverse)."""
    T = np.asarray(T, dtype=np.float64)
    R_inv = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_transform(R_inv, -np.einsum("...ij,...j->...i", R_inv, T[..., :3, 3]))


def _where(source: str | None, name: str) -> str:
    return f"{source}: field '{name}'" if source else f"'{name}'"


def check_array(x, name: str, shape: tuple, source: str | None = None, allow_nan: bool = False) -> np.ndarray:
    """Coerce to float64 and check the shape; ``None`` in ``shape`` matches any size.

    Raises:
        ValueError: naming ``source`` (a file), the field and the expected shape.
    """
    where = _where(source, name)
    shape_str = "(" + ", ".join("N" if d is None else str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: expected a real array of shape {shape_str} ({exc})") from None
    if arr.ndim != len(shape) or any(d is not None and d != s for d, s in zip(shape, arr.shape)):
        raise ValueError(f"{where}: expected shape {shape_str}, got {arr.shape}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise ValueError(f"{where}: contains NaN or inf (first at index {bad})")
    return arr


def check_transforms(T: np.ndarray, name: str, source: str | None = None, tol: float = 1e-6) -> None:
    """Check that finite entries of (..., 4, 4) are rigid transforms: orthonormal R with det +1, last row 0 0 0 1.

    Transforms containing NaN are skipped (they mark missing detections in recordings).
    """
    T = np.asarray(T)
    flat = T.reshape(-1, 4, 4)
    ok = np.all(np.isfinite(flat), axis=(1, 2))
    if not np.any(ok):
        return
    good = flat[ok]
    R = good[:, :3, :3]
    ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bottom = np.abs(good[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = (ortho > tol) | (det < 0) | (bottom > tol)
    if np.any(bad):
        idx = int(np.flatnonzero(ok)[np.argmax(bad)])
        index = np.unravel_index(idx, T.shape[:-2]) if T.ndim > 2 else ()
        raise ValueError(
            f"{_where(source, name)}: entry {tuple(int(i) for i in index)} is not a rigid transform "
            f"(|R^T R - I| = {ortho[np.argmax(bad)]:.2e}, det R = {det[np.argmax(bad)]:.3f}, "
            f"|last row - [0 0 0 1]| = {bottom[np.argmax(bad)]:.2e}, tolerance {tol:g})"
        )


# --------------------------------------------------------------------------------------------------------------
# Samples
# --------------------------------------------------------------------------------------------------------------


@dataclass
class CalibrationSamples:
    """N static calibration samples.

    Attributes:
        p_S: (N, 3) fingertip positions in the glove skeleton frame S [m].
        p_C: (N, 3) the same points observed in the camera frame C [m].
        T_W_to_C: (N, 4, 4) wrist-cube poses in the camera frame (the paper's ^C T_W(j)).
    """

    p_S: np.ndarray
    p_C: np.ndarray
    T_W_to_C: np.ndarray

    @classmethod
    def validated(cls, p_S, p_C, T_W_to_C, source: str | None = None) -> "CalibrationSamples":
        p_S = check_array(p_S, "p_S", (None, 3), source)
        n = p_S.shape[0]
        p_C = check_array(p_C, "p_C", (n, 3), source)
        T_W_to_C = check_array(T_W_to_C, "T_W_to_C", (n, 4, 4), source)
        check_transforms(T_W_to_C, "T_W_to_C", source)
        return cls(p_S=p_S, p_C=p_C, T_W_to_C=T_W_to_C)

    @property
    def num_samples(self) -> int:
        return int(self.p_S.shape[0])


def load_samples(path: str | Path) -> CalibrationSamples:
    """Read samples from ``.npz`` (keys p_S (N,3), p_C (N,3), T_W_to_C (N,4,4)) or ``.json``.

    The JSON form is ``{"samples": [{"p_S": [x,y,z], "p_C": [x,y,z], "T_W_to_C": [[4 x 4]]}, ...]}``.

    Raises:
        ValueError: a missing field, a wrong shape, NaN, or a non-rigid cube pose, naming the file and field.
    """
    path = Path(path)
    src = str(path)
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{src}: not valid JSON ({exc})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("samples"), list):
            raise ValueError(f"{src}: expected an object with a list field 'samples'")
        fields = {}
        for key in ("p_S", "p_C", "T_W_to_C"):
            values = []
            for j, sample in enumerate(doc["samples"]):
                if not isinstance(sample, dict) or key not in sample:
                    raise ValueError(f"{src}: field 'samples[{j}].{key}' is missing")
                values.append(sample[key])
            fields[key] = values
        shapes = {"p_S": (3,), "p_C": (3,), "T_W_to_C": (4, 4)}
        for key, values in fields.items():
            for j, v in enumerate(values):
                check_array(v, f"samples[{j}].{key}", shapes[key], src, allow_nan=True)
            fields[key] = np.asarray(values, dtype=np.float64).reshape((len(values),) + shapes[key])
        return CalibrationSamples.validated(**fields, source=src)
    if path.suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("p_S", "p_C", "T_W_to_C") if k not in data.files]
            if missing:
                raise ValueError(f"{src}: field '{missing[0]}' is missing (found {sorted(data.files)})")
            return CalibrationSamples.validated(data["p_S"], data["p_C"], data["T_W_to_C"], source=src)
    raise ValueError(f"{src}: unknown sample file type {path.suffix!r} (expected .json or .npz)")


def save_samples_json(path: str | Path, samples: CalibrationSamples) -> Path:
    """Write samples in the JSON form read by :func:`load_samples` (atomically)."""
    doc = {
        "samples": [
            {"p_S": samples.p_S[j], "p_C": samples.p_C[j], "T_W_to_C": samples.T_W_to_C[j]}
            for j in range(samples.num_samples)
        ]
    }
    return atomic_write_json(path, doc)


def points_in_wrist_cube(p_C: np.ndarray, T_W_to_C: np.ndarray) -> np.ndarray:
    """p_W[j] = T_W_to_C[j]^-1 p_C[j] = R^T (p_C - t). p_C (N, 3), T_W_to_C (N, 4, 4) -> (N, 3)."""
    R = T_W_to_C[:, :3, :3]
    return np.einsum("nji,nj->ni", R, p_C - T_W_to_C[:, :3, 3])


# --------------------------------------------------------------------------------------------------------------
# Registration
# --------------------------------------------------------------------------------------------------------------


def check_registration_input(p_src: np.ndarray, p_dst: np.ndarray, collinear_tol: float = 1e-3) -> None:
    """Raise ValueError unless there are >= 3 finite, non-collinear point pairs.

    Collinear means the second singular value of the centred points is below ``collinear_tol`` times the first
    (or the points coincide): then the rotation about the line is undetermined.
    """
    p_src = np.asarray(p_src, dtype=np.float64)
    p_dst = np.asarray(p_dst, dtype=np.float64)
    if p_src.ndim != 2 or p_src.shape[1] != 3 or p_src.shape != p_dst.shape:
        raise ValueError(f"point sets: expected two arrays of the same shape (N, 3), got {p_src.shape} and {p_dst.shape}")
    n = p_src.shape[0]
    if n < 3:
        raise ValueError(f"rigid registration needs at least 3 samples, got {n}")
    for name, p in (("source (p_S)", p_src), ("target (p_W)", p_dst)):
        if not np.all(np.isfinite(p)):
            raise ValueError(f"{name} points contain NaN or inf (first at row {int(np.argwhere(~np.isfinite(p))[0, 0])})")
    for name, p in (("source (p_S)", p_src), ("target (p_W)", p_dst)):
        sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
        if sv[0] <= 1e-12 or sv[1] <= collinear_tol * sv[0]:
            raise ValueError(
                f"{name} points are collinear or coincident (singular values {sv[0]:.3g}, {sv[1]:.3g}, "
                f"{sv[2]:.3g}; need s2 > {collinear_tol:g} s1): the rotation about their line is undetermined"
            )


def kabsch(p_src: np.ndarray, p_dst: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least-squares rigid alignment: argmin over R in SO(3), t of sum_j w_j |p_dst_j - (R p_src_j + t)|^2.

    The SVD of the weighted cross-covariance gives an orthogonal matrix; when that is a reflection (det -1,
    e.g. noisy near-planar data) the singular vector of the smallest singular value is flipped, which gives the
    best proper rotation (Umeyama 1991).

    Args:
        p_src: (N, 3) source points (here p_S).
        p_dst: (N, 3) target points (here p_W).
        weights: (N,) non-negative weights, or None for all ones.
    Returns:
        R (3, 3), t (3,), with p_dst ~ R p_src + t.
    """
    w = np.ones(p_src.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    w_sum = w.sum()
    if not w_sum > 0:
        raise ValueError("kabsch: the weights sum to zero")
    mu_src = w @ p_src / w_sum
    mu_dst = w @ p_dst / w_sum
    H = (p_src - mu_src).T @ ((p_dst - mu_dst) * w[:, None])  # sum_j w_j a_j b_j^T
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = Vt.T @ D @ U.T
    return R, mu_dst - R @ mu_src


def residual_norms(p_src: np.ndarray, p_dst: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N,) |p_dst - (R p_src + t)| [m]."""
    return np.linalg.norm(p_dst - (p_src @ R.T + t), axis=1)


def huber_irls(
    p_src: np.ndarray,
    p_dst: np.ndarray,
    R0: np.ndarray,
    t0: np.ndarray,
    delta: float,
    max_iter: int = 200,
    tol: float = 1e-12,
) -> tuple[np.ndarray, np.ndarray, int, bool, np.ndarray]:
    """IRLS for min sum_j huber_delta(r_j), r_j = |p_dst_j - (R p_src_j + t)|, started at (R0, t0).

    Huber on the residual norm: r^2 / 2 below ``delta``, delta (r - delta / 2) above; its IRLS weight is
    min(1, delta / r). Each iteration is a weighted Kabsch step, which does not increase the Huber cost.

    Returns:
        R (3, 3), t (3,), iterations, converged (step below ``tol`` in both rotation [rad] and translation [m]),
        weights (N,) of the last iteration.
    """
    if not delta > 0:
        raise ValueError(f"huber_delta must be > 0, got {delta}")
    R, t = R0, t0
    weights = np.ones(p_src.shape[0])
    for it in range(1, max_iter + 1):
        r = residual_norms(p_src, p_dst, R, t)
        weights = np.minimum(1.0, delta / np.maximum(r, 1e-300))
        R_new, t_new = kabsch(p_src, p_dst, weights)
        step_rot = np.arccos(np.clip((np.trace(R.T @ R_new) - 1.0) / 2.0, -1.0, 1.0))
        step_pos = np.linalg.norm(t_new - t)
        R, t = R_new, t_new
        if step_rot < tol and step_pos < tol:
            return R, t, it, True, weights
    return R, t, max_iter, False, weights


def huber_cost(r: np.ndarray, delta: float) -> float:
    """sum_j huber_delta(r_j) for residual norms r (N,)."""
    return float(np.sum(np.where(r <= delta, 0.5 * r**2, delta * (r - 0.5 * delta))))


@dataclass
class CalibrationResult:
    """The calibrated T_S_to_W and what produced it.

    Attributes:
        T_S_to_W: (4, 4) maps glove-skeleton points into the wrist-cube frame (the paper's ^W T_S).
        method: "robust" (SVD + rejection + Huber IRLS), "svd" or "huber" (IRLS on all samples).
        inliers: (N,) bool, the samples used in the final fit.
        residuals: (N,) |p_W - T_S_to_W p_S| of every sample under the final transform [m].
        rmse_inliers: RMSE over the inliers [m] (the paper's validation figure).
        rmse_all: RMSE over all samples [m].
        rmse_initial: RMSE over all samples of the initial SVD fit [m].
        details: thresholds, rejection rounds, IRLS iterations and convergence.
    """

    T_S_to_W: np.ndarray
    method: str
    inliers: np.ndarray
    residuals: np.ndarray
    rmse_inliers: float
    rmse_all: float
    rmse_initial: float
    details: dict = field(default_factory=dict)

    @property
    def R_S_to_W(self) -> np.ndarray:
        return self.T_S_to_W[:3, :3]

    @property
    def t_S_to_W(self) -> np.ndarray:
        return self.T_S_to_W[:3, 3]

    def report(self) -> dict:
        """A JSON-ready summary (lists and Python numbers)."""
        return {
            "method": self.method,
            "num_samples": int(self.inliers.size),
            "num_inliers": int(self.inliers.sum()),
            "inlier_indices": np.flatnonzero(self.inliers).tolist(),
            "outlier_indices": np.flatnonzero(~self.inliers).tolist(),
            "rmse_inliers_m": self.rmse_inliers,
            "rmse_all_m": self.rmse_all,
            "rmse_initial_svd_m": self.rmse_initial,
            "residuals_m": self.residuals.tolist(),
            **self.details,
        }


def _rmse(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r**2))) if r.size else float("nan")


def calibrate(
    p_S: np.ndarray,
    p_W: np.ndarray,
    method: str = "robust",
    outlier_threshold: float = 0.01,
    outlier_scale: float = 3.0,
    max_rejection_rounds: int = 10,
    huber_delta: float = 0.003,
    max_iter: int = 200,
    collinear_tol: float = 1e-3,
) -> CalibrationResult:
    """Robust rigid registration p_W ~ R p_S + t (App. A.1).

    Args:
        p_S: (N, 3) fingertips in the glove skeleton frame S [m].
        p_W: (N, 3) the same points in the wrist-cube frame W [m] (see :func:`points_in_wrist_cube`).
        method: "robust" (default), "svd" (Kabsch only) or "huber" (IRLS on all samples, no rejection).
        outlier_threshold: a sample is an outlier when its residual exceeds this [m] ...
        outlier_scale: ... or ``outlier_scale`` times the median residual, whichever is larger. While the fit is
            still pulled by outliers all residuals are inflated; the median term keeps the inliers in, and the
            rejection is repeated on the retained set until it stops changing, so the threshold settles to
            ``outlier_threshold`` once the fit is clean.
        max_rejection_rounds: at most this many fit-and-reject rounds (1 = the single pass on the initial fit).
        huber_delta: the Huber loss's transition [m]; about 2-3 times the measurement noise.
        max_iter: IRLS iteration cap.
        collinear_tol: see :func:`check_registration_input`.
    Raises:
        ValueError: fewer than 3 samples, NaN, collinear points (before or after rejection), bad parameters.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if not outlier_threshold > 0:
        raise ValueError(f"outlier_threshold must be > 0 [m], got {outlier_threshold}")
    if max_rejection_rounds < 1:
        raise ValueError(f"max_rejection_rounds must be >= 1, got {max_rejection_rounds}")
    p_S = np.asarray(p_S, dtype=np.float64)
    p_W = np.asarray(p_W, dtype=np.float64)
    check_registration_input(p_S, p_W, collinear_tol)
    n = p_S.shape[0]

    R0, t0 = kabsch(p_S, p_W)
    r0 = residual_norms(p_S, p_W, R0, t0)
    details: dict = {"huber_delta_m": huber_delta}
    inliers = np.ones(n, dtype=bool)
    R, t = R0, t0

    if method == "robust":
        details.update(outlier_threshold_m=outlier_threshold, outlier_scale=outlier_scale)
        r = r0
        thresholds = []
        for round_index in range(1, max_rejection_rounds + 1):
            threshold = max(outlier_threshold, outlier_scale * float(np.median(r)))
            new_inliers = r <= threshold
            thresholds.append(threshold)
            if new_inliers.sum() < 3:
                raise ValueError(
                    f"outlier rejection kept {int(new_inliers.sum())} of {n} samples (threshold {threshold:.4g} m); "
                    "need at least 3: raise outlier_threshold or check the samples"
                )
            changed = not np.array_equal(new_inliers, inliers) or round_index == 1
            inliers = new_inliers
            if not changed:
                break
            check_registration_input(p_S[inliers], p_W[inliers], collinear_tol)
            R, t = kabsch(p_S[inliers], p_W[inliers])
            r = residual_norms(p_S, p_W, R, t)
        details.update(rejection_rounds=round_index, rejection_thresholds_m=thresholds)

    if method in ("robust", "huber"):
        R, t, iters, converged, weights = huber_irls(p_S[inliers], p_W[inliers], R, t, huber_delta, max_iter)
        details.update(irls_iterations=iters, irls_converged=converged,
                       huber_cost=huber_cost(residual_norms(p_S[inliers], p_W[inliers], R, t), huber_delta),
                       num_downweighted=int(np.sum(weights < 1.0)))

    residuals = residual_norms(p_S, p_W, R, t)
    return CalibrationResult(
        T_S_to_W=make_transform(R, t),
        method=method,
        inliers=inliers,
        residuals=residuals,
        rmse_inliers=_rmse(residuals[inliers]),
        rmse_all=_rmse(residuals),
        rmse_initial=_rmse(r0),
        details=details,
    )


def calibrate_samples(samples: CalibrationSamples, **kwargs) -> CalibrationResult:
    """:func:`calibrate` on samples: first p_W = T_W_to_C^-1 p_C."""
    return calibrate(samples.p_S, points_in_wrist_cube(samples.p_C, samples.T_W_to_C), **kwargs)


# --------------------------------------------------------------------------------------------------------------
# Calibration file
# --------------------------------------------------------------------------------------------------------------


def save_calibration(path: str | Path, result: CalibrationResult, extra: dict | None = None) -> Path:
    """Write ``{"T_S_to_W": 4x4, "report": {...}}`` atomically: the transform never exists without its report."""
    doc = {
        "format": "dsr.calibration.v1",
        "T_S_to_W": result.T_S_to_W,
        "report": {**result.report(), **(extra or {})},
    }
    return atomic_write_json(path, doc)


def load_calibration(path: str | Path) -> np.ndarray:
    """Read T_S_to_W (4, 4) from a file written by :func:`save_calibration` (or a bare ``{"T_S_to_W": ...}``)."""
    src = str(path)
    try:
        doc = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{src}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or "T_S_to_W" not in doc:
        raise ValueError(f"{src}: field 'T_S_to_W' is missing")
    T = check_array(doc["T_S_to_W"], "T_S_to_W", (4, 4), src)
    check_transforms(T, "T_S_to_W", src)
    return T
