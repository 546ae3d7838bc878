"""``dsr demo`` and ``dsr reproduce``: argument parsing; the work is in dsr.demo, dsr.retrain, dsr.reproduce."""
from __future__ import annotations

import sys

from dsr.tasks.registry import TASK_NAMES

#: the pipeline profiles of ``dsr demo`` and ``dsr reproduce``: a name each stage ships a profile of
#: (dsr.retrain.PROFILES maps it to the stages' own)
PIPELINE_PROFILES = ("tiny", "cpu", "paper")


def _demo(args) -> int:
    from dsr.assets import AssetError

    if args.retrain:
        from dsr.retrain import retrain

        retrain(args.retrain_out, tasks=args.tasks, profile=args.profile, seed=args.seed,
                assets_root=args.assets, progress=not args.no_progress)
        if args.retrain_only:
            return 0
    from dsr.demo import DemoRunConfig, run_demo

    cfg = DemoRunConfig(out=args.out, seed=args.seed, num_envs=args.num_envs, tasks=tuple(args.tasks or ()),
                     trials=args.trials, profile="tiny" if args.profile == "tiny" else "cpu",
                     assets=args.assets or "", policy=args.policy, video=not args.no_video,
                     max_episode_steps=args.max_episode_steps, randomization=args.randomization,
                     progress=not args.no_progress)
    try:
        run_demo(cfg)
    except AssetError as e:
        print(f"dsr demo: the shipped checkpoints are not usable.\n  {e}", file=sys.stderr)
        return 2
    return 0


def _reproduce(args) -> int:
    from dsr.reproduce import ReproduceConfig, reproduce

    cfg = ReproduceConfig(profile=args.profile, budget=args.budget, out=args.out, runs=args.runs,
                          prior_runs=args.prior_runs or "", rl_runs=list(args.rl_runs or []),
                          student_runs=list(args.student_runs or []), tasks=tuple(args.tasks or ()),
                          train=args.train, seed=args.seed, images=args.images or "",
                          progress=not args.no_progress, assets=args.assets is not None,
                          assets_dir=args.assets or "", readme=args.readme or "")
    reproduce(cfg)
    return 0


def register(sub) -> None:
    d = sub.add_parser("demo", help="the main job: shipped prior + policies -> references -> MuJoCo rollouts, "
                                    "results table, videos, plots")
    d.add_argument("--out", default="runs/demo", help="run folder (default runs/demo)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    d.add_argument("--num-envs", type=int, default=100, help="environments (initial object poses) per task (default 100)")
    d.add_argument("--tasks", nargs="+", choices=TASK_NAMES, default=None, help="tasks (default: all five)")
    d.add_argument("--trials", type=int, default=1, help="episodes per environment and method (default 1)")
    d.add_argument("--policy", choices=("auto", "teacher", "student"), default="auto",
                   help="which shipped policy acts (auto: the student where shipped, else the teacher)")
    d.add_argument("--assets", default=None, help="assets folder (default: the package's dsr/assets or $DSR_ASSETS_DIR)")
    d.add_argument("--no-video", action="store_true", help="skip the mp4 videos")
    d.add_argument("--no-progress", action="store_true", help="no progress bars")
    d.add_argument("--retrain", action="store_true",
                   help="first reproduce the shipped checkpoints with the project's commands, then ship and run them")
    d.add_argument("--retrain-out", default="runs/retrain", help="run folder of --retrain (default runs/retrain)")
    d.add_argument("--retrain-only", action="store_true", help="with --retrain: stop after shipping")
    d.add_argument("--profile", choices=PIPELINE_PROFILES, default="cpu",
                   help="pipeline profile: each stage's profile of that name (configs/data, configs/prior; the "
                        "teacher's: tiny, cpu_nodr_prior with per-task overrides (dsr.retrain.PROFILES), paper) for --retrain, and the kinematic-retargeting baseline's "
                        "settings (tiny: the tiny rl profile, else cpu). tiny: seconds (tests); cpu (default): the "
                        "shipped checkpoints, hours on a CPU; paper: the paper's sizes, the teacher on CUDA with "
                        "8192 environments (an error without a CUDA device) and App. B's priors (many CPU hours)")
    d.add_argument("--max-episode-steps", type=int, default=0, help="shorter episodes (tests; default: the task's)")
    d.add_argument("--randomization", choices=("off", "on"), default="off",
                   help="Table 9 domain randomization of every rollout, kinematic retargeting and policy alike "
                        "(default off)")
    d.set_defaults(func=_demo)

    r = sub.add_parser("reproduce", help="regenerate the paper's simulation tables (1-3, jerk) and a per-task "
                                         "summary into docs/results.md, from run folders or the shipped checkpoints")
    r.add_argument("--profile", choices=PIPELINE_PROFILES, default="cpu",
                   help="pipeline profile: the profile of that name of every stage that --train runs (data, prior, "
                        "teacher), and of the kinematic-retargeting baseline's evaluation; tiny also shrinks the "
                        "budget to 2 environments and 8-step episodes (tests). Existing runs are evaluated with "
                        "their own configs. paper's teachers need a CUDA device (default cpu)")
    r.add_argument("--budget", choices=("small", "readme", "full"), default="small",
                   help="evaluation budget: small (16 envs x 1 trial x 2 seeds, coarse prior sweep), readme (100 x "
                        "2 x 1: 200 episodes per cell, the project's held-out evaluations, and the paper's 1 cm / 5 "
                        "deg sweep) or full (the paper's 100 x 10 x 10, 1 cm / 5 deg sweep)")
    r.add_argument("--out", default="docs/results.md")
    r.add_argument("--runs", default="runs", help="runs root: <runs>/prior/<method>/, <runs>/banks/, <runs>/rl/*/, "
                                                 "<runs>/student/*/; with --assets the work folder, whose "
                                                 "reproduce/banks/ caches the fresh references (default runs)")
    r.add_argument("--assets", nargs="?", const="", default=None, metavar="DIR",
                   help="evaluate the shipped checkpoints instead of run folders: the prior, teachers and students "
                        "of DIR (default: the package's dsr/assets or $DSR_ASSETS_DIR), each task on a fresh bank "
                        "of held-out references from the shipped prior (seed --seed + 1), randomization off")
    r.add_argument("--readme", default=None, metavar="PATH",
                   help="also write the summary table between the lines <!-- results:begin --> and "
                        "<!-- results:end --> of PATH (e.g. README.md)")
    r.add_argument("--prior-runs", default=None, help="folder of `dsr prior train` (default <runs>/prior)")
    r.add_argument("--rl-runs", nargs="*", default=None, help="teacher run folders (default <runs>/rl/*)")
    r.add_argument("--student-runs", nargs="*", default=None, help="student run folders (default <runs>/student/*)")
    r.add_argument("--tasks", nargs="+", choices=TASK_NAMES, default=None)
    r.add_argument("--train", action="store_true", help="train the missing runs first (long: see docs/results.md)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--images", default=None, help="folder for the plots (default: docs/images/results next to --out)")
    r.add_argument("--no-progress", action="store_true")
    r.set_defaults(func=_reproduce)
