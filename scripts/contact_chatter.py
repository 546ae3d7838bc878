"""How often a policy's contact state flickers, read at the last substep or from the step's mean force, and a
student's contact F1 against either (dsr.evaluation.contact_chatter).

    python scripts/contact_chatter.py CHECKPOINT OUT --bank BANK [--randomization on|off] [--num-envs 100]

Writes OUT.json and OUT.md (a row per reading).
"""
import argparse
import json
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("out", help="writes OUT.json and OUT.md")
    ap.add_argument("--bank", required=True, help="a reference bank (dsr rl bank)")
    ap.add_argument("--randomization", choices=("on", "off"), default="on")
    ap.add_argument("--num-envs", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    from dsr.evaluation.contact_chatter import contact_chatter, write_chatter_table
    from dsr.io_utils import atomic_write_text

    stats = contact_chatter(args.checkpoint, {"source": "bank", "bank": args.bank},
                            randomization=args.randomization == "on", num_envs=args.num_envs, threads=args.threads)
    out = Path(args.out)
    atomic_write_text(out.with_suffix(".json"), json.dumps([s.to_json() for s in stats], indent=1))
    print(write_chatter_table(stats, out.with_suffix(".md")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
