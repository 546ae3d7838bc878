"""SR of a teacher under a push of the object before the grasp, with and without re-query (docs/sim_env.md,
"Re-query when the object moves"): three evaluations of ``dsr.evaluation.harness.evaluate`` on the same
references, seeds and push directions -- no push, push (sim.push), push with re-query (sim.push + sim.requery)
-- written to OUT.json and OUT.md.

    python scripts/push_requery.py CHECKPOINT OUT [--push-cm 5] [--push-step 10] [--num-envs 100] [--seeds 2]
        [--references prior --prior PRIOR]

The same as three ``dsr rl eval CHECKPOINT --trials 1 --seeds K [--push-cm D --push-step S [--requery]]`` calls.
"""
import argparse
import json
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("out", help="writes OUT.json and OUT.md")
    ap.add_argument("--push-cm", type=float, default=5.0)
    ap.add_argument("--push-step", type=int, default=10)
    ap.add_argument("--num-envs", type=int, default=100)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--references", choices=("bank", "prior"), default=None, help="default: the run's own")
    ap.add_argument("--prior", default=None, help="prior checkpoint of --references prior")
    args = ap.parse_args()

    import torch

    from dsr.evaluation.harness import evaluate

    torch.set_num_threads(1)
    refs = {k: v for k, v in (("source", args.references), ("prior_checkpoint", args.prior)) if v}
    push = {"distance_m": args.push_cm / 100.0, "step": args.push_step}
    conditions = {"no push": {}, "push": {"push": push},
                  "push + re-query": {"push": push, "requery": {"enabled": True}}}
    rows = []
    for label, sim in conditions.items():
        r = evaluate(None, None, checkpoint=args.checkpoint, num_envs=args.num_envs, trials=1,
                     seeds=range(args.seeds), references=refs or None, sim=sim, label=label, progress=False)
        rows.append({"condition": label, "sim": sim, **r.to_json()})
        print(f"{label:>16}: SR {100 * r.sr:5.1f} %  OTE {r.ote_m:.3f} m  pushed {100 * r.pushed:5.1f} %  "
              f"re-queries/episode {r.requeries_per_episode:.2f}  ({r.episodes} episodes, {r.wall_s:.0f} s)",
              flush=True)
    out = Path(args.out)
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    lines = [f"| condition | SR (%) | OTE (m) | pushed (%) | re-queries / episode | episodes |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['condition']} | {100 * r['sr']:.1f} | {r['ote_m']:.3f} | {100 * r['pushed']:.1f} | "
                     f"{r['requeries_per_episode']:.2f} | {r['episodes']} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
