"""Random search of the arm base placement maximizing wrist reachability over the five tasks (docs/sim_model.md).

    PYTHONPATH=python python scripts/base_placement_search.py [num_samples] [seed]

(reachability.py is imported from this folder, which Python puts first on the path when it runs this script.)
"""
import sys
import time

import numpy as np
from reachability import base_pose, summarize, task_trajectories, wrist_reachability

from dsr.data.demos import TASK_NAMES

n_samples = int(sys.argv[1]) if len(sys.argv) > 1 else 60
rng = np.random.default_rng(int(sys.argv[2]) if len(sys.argv) > 2 else 0)
coarse = [tr for t in TASK_NAMES for tr in task_trajectories(t, num_random=2, corners=True)]
by = [tr.meta.extra["task"] for tr in coarse]


def score(p):
    s = summarize(wrist_reachability(coarse, base_pose(**p), frame_step=3, restarts=7), by)
    return min(v["frac_reached"] for v in s.values()), s


results = []
cands = [dict(x=0.0, y=0.0, z=0.0, yaw_deg=0.0, tilt_deg=0.0)]
for _ in range(n_samples):
    cands.append(dict(x=float(rng.uniform(-0.35, 0.15)), y=float(rng.uniform(-0.45, 0.25)),
                      z=float(rng.choice([0.0, 0.05, 0.1, 0.15])), yaw_deg=float(rng.uniform(-60, 60)),
                      tilt_deg=float(rng.choice([0.0, 0.0, 15.0, 30.0, -15.0]))))
t0 = time.time()
for p in cands:
    m, s = score(p)
    results.append((m, p, s))
    print(f"{m:.3f} " + " ".join(f"{k[:5]}={v['frac_reached']:.2f}/{v['pos_err_max']:.2f}" for k, v in s.items()),
          {k: round(v, 3) for k, v in p.items()}, f"{time.time() - t0:.0f}s", flush=True)
results.sort(key=lambda r: -r[0] - 1e-3 * np.mean([v["frac_reached"] for v in r[2].values()]))
print("best:")
for m, p, s in results[:8]:
    print(f"{m:.3f}", {k: round(v, 3) for k, v in p.items()})
