"""The torque a policy's hand joints ask for while the object is lifted, at pinned hand frictions
(dsr.evaluation.grip.grip_torque_demand): which joints already squeeze at their force limit.

    python scripts/grip_torque.py CHECKPOINT OUT --bank BANK [--frictions 1.0 0.8 0.6] [--num-envs 100]

Writes OUT.json and OUT.md (a row per friction, a column per hand joint).
"""
import argparse
import json
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("out", help="writes OUT.json and OUT.md")
    ap.add_argument("--bank", required=True, help="a reference bank (dsr rl bank)")
    ap.add_argument("--frictions", type=float, nargs="+", default=[1.0, 0.8, 0.6])
    ap.add_argument("--num-envs", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    from dsr.evaluation.grip import grip_torque_demand, write_grip_table
    from dsr.io_utils import atomic_write_text
    from dsr.robot.description import load_description

    results = grip_torque_demand(args.checkpoint, {"source": "bank", "bank": args.bank}, args.frictions,
                                 num_envs=args.num_envs, threads=args.threads)
    out = Path(args.out)
    atomic_write_text(out.with_suffix(".json"), json.dumps([r.to_json() for r in results], indent=1))
    print(write_grip_table(results, load_description().hand.joint_names, out.with_suffix(".md")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
