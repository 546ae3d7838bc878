"""How much of e and of the teacher's z_dyna a student's 30-step window can tell: a probe network trained on
the windows of a Full student's rollouts, scored on held-out instances (dsr.evaluation.identifiability).

    python scripts/identifiability.py STUDENT_CHECKPOINT OUT --bank BANK [--randomize all object]
        [--num-envs 1000] [--model gru|mlp] [--epochs 8]

Writes OUT.json and OUT.md (a row per randomization setting).
"""
import argparse
import json
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", help="a Full student checkpoint (dsr rl distill)")
    ap.add_argument("out", help="writes OUT.json and OUT.md")
    ap.add_argument("--bank", required=True, help="a reference bank (dsr rl bank)")
    ap.add_argument("--randomize", nargs="+", choices=("all", "object"), default=["all", "object"],
                    help="all: the run's Table 9 ranges; object: the object's terms only")
    ap.add_argument("--num-envs", type=int, default=1000, help="instances (one episode each)")
    ap.add_argument("--stride", type=int, default=5, help="record every STRIDE-th policy step")
    ap.add_argument("--model", choices=("gru", "mlp"), default="gru")
    ap.add_argument("--hidden", type=int, default=128)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch

    from dsr.evaluation.identifiability import identifiability, write_identifiability_table
    from dsr.io_utils import atomic_write_text

    torch.set_num_threads(args.threads)
    results = [identifiability(args.checkpoint, {"source": "bank", "bank": args.bank}, randomize=r,
                               num_envs=args.num_envs, stride=args.stride, model=args.model, hidden=args.hidden,
                               epochs=args.epochs, seed=args.seed, threads=args.threads)
               for r in args.randomize]
    out = Path(args.out)
    atomic_write_text(out.with_suffix(".json"), json.dumps({"checkpoint": str(args.checkpoint), "bank": args.bank,
                                                            "results": [r.to_json() for r in results]}, indent=1))
    print(write_identifiability_table(results, out.with_suffix(".md")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
