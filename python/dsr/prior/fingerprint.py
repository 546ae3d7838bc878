"""The fingerprint of a prior's training demonstrations, stored in every prior checkpoint (``demo_fingerprint``),
so that held-out data can be checked to come from the same demonstrations (``compare_fingerprints``; the
fidelity report, ``dsr prior fidelity``, does)."""
from __future__ import annotations

import hashlib
import json

import numpy as np

from dsr.data.features import FEATURE_SLICES as FS

__all__ = ["demo_signatures", "demo_fingerprint", "compare_fingerprints"]

#: keypoint resolution of a demonstration's signature [m]: far below the data's noise, far above float error
_SIGNATURE_RESOLUTION_M = 1e-5


def demo_signatures(x: np.ndarray, tasks: list) -> dict:
    """{task: sorted distinct signatures} of the demonstrations behind augmented trajectories (N, T, 93).

    Augmentation moves a demonstration rigidly and re-times its reach, but its last frame's hand keypoints (wrist
    frame) are the demonstration's own, so they identify the demonstration whatever the draw."""
    kp = np.round(np.asarray(x)[:, -1, FS["keypoints"]] / _SIGNATURE_RESOLUTION_M).astype(np.int64)
    out: dict = {}
    for task, row in zip(tasks, kp):
        out.setdefault(task, set()).add(hashlib.sha256(row.tobytes()).hexdigest()[:16])
    return {t: sorted(s) for t, s in sorted(out.items())}


def demo_fingerprint(x: np.ndarray, tasks: list) -> dict:
    """{"tasks": demo_signatures, "sha256": digest of them}: stored in every prior checkpoint."""
    sigs = demo_signatures(x, tasks)
    return {"tasks": sigs, "sha256": hashlib.sha256(json.dumps(sigs, sort_keys=True).encode()).hexdigest()}


def compare_fingerprints(trained: dict | None, data_sigs: dict) -> dict:
    """Whether held-out data comes from the checkpoint's training demonstrations.

    Returns {"known": bool (the checkpoint records a fingerprint), "same_demonstrations": bool, "foreign": {task:
    number of the data's demonstrations the checkpoint was not trained on}, "untrained_tasks": [...]}."""
    if not trained:
        return {"known": False, "same_demonstrations": False, "foreign": {}, "untrained_tasks": []}
    tr = trained["tasks"]
    foreign = {t: len(set(s) - set(tr.get(t, []))) for t, s in data_sigs.items() if t in tr}
    untrained = sorted(t for t in data_sigs if t not in tr)
    return {"known": True, "same_demonstrations": not untrained and not any(foreign.values()),
            "foreign": {t: n for t, n in foreign.items() if n}, "untrained_tasks": untrained}
