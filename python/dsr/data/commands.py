"""``dsr data demos|import|augment|validate|plot``."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _demos(args) -> int:
    from dsr.data.generate import write_demos

    write_demos(args.out, task=args.task, seed=args.seed, profile=args.profile)
    return 0


def _import(args) -> int:
    """Read every recording, convert it, then write them all (a bad file leaves nothing written)."""
    from dsr.data.importers import import_recording, parse_scale
    from dsr.data.io import save_trajectory
    from dsr.data.recording_formats import read_keypoint_recording
    from dsr.data.schema import TrajectoryMeta
    from dsr.tasks.registry import task_spec

    import numpy as np

    scale = parse_scale(args.scale)
    for name in ("fps", "target_fps"):
        v = getattr(args, name)
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')}: expected a finite frame rate > 0 [Hz], got {v}")
    spec = task_spec(args.task)
    folder = Path(args.out) / "demos" / args.task
    stems = [Path(f).stem for f in args.files]
    for stem in stems:
        if stems.count(stem) > 1:
            clash = [f for f, s in zip(args.files, stems) if s == stem]
            raise ValueError(f"FILE: expected inputs with distinct names (each is written to {folder}/NAME.npz), "
                             f"got {' and '.join(clash)}")
    converted = []
    for f in args.files:
        rec = read_keypoint_recording(f, args.format, fps=args.fps)
        meta = TrajectoryMeta(task_text=spec.text if args.task_text is None else args.task_text,
                              object_name=spec.object_name if args.object_name is None else args.object_name,
                              fps=rec.fps,
                              symmetry_axis=None if spec.symmetry_axis is None else np.array(spec.symmetry_axis, float),
                              source=f"import:{args.format}:{Path(f).name}", synthetic=False, extra={"task": args.task})
        converted.append((f, *import_recording(rec, args.format, args.hand, meta, scale, args.target_fps)))
    for f, tr, info in converted:
        path = save_trajectory(folder / f"{Path(f).stem}.npz", tr)
        resampled = f" (recorded {info['fps_recorded']:g} Hz)" if tr.meta.fps != info["fps_recorded"] else ""
        print(f"{f} -> {path}: {tr.num_frames} frames at {tr.meta.fps:g} Hz{resampled}, "
              f"{'left hand mirrored to right' if info['mirrored'] else 'right hand'}, "
              f"{'wrist frame from the keypoints' if info['wrist_frame'] == 'keypoints' else 'wrist pose given'}, "
              f"hand size {info['hand_size_m'] * 100:.2f} cm, "
              f"scale {info['scale']:.4f} ({info['scale_mode']})")
    return 0


def _augment(args) -> int:
    from dsr.data.generate import MissingDemonstrations, write_augmented

    try:
        write_augmented(args.out, task=args.task, seed=args.seed, num_per_task=args.num_per_task,
                        profile=args.profile)
    except MissingDemonstrations as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def _validate(args) -> int:
    from dsr.data.io import DataValidationError, load_shard, load_trajectory

    paths = []
    for p in map(Path, args.paths):
        paths += sorted(p.rglob("*.npz")) if p.is_dir() else [p]
    bad = 0
    for p in paths:
        if p.name == "norm_stats.npz":
            continue
        try:
            import numpy as np

            with np.load(p, allow_pickle=False) as z:
                is_shard = "meta_json" in z.files
        except Exception:
            is_shard = False
        try:
            n = len(load_shard(p)[0]) if is_shard else (load_trajectory(p), 1)[1]
            if args.verbose:
                print(f"ok  {p} ({n} trajectories)")
        except DataValidationError as e:
            bad += 1
            print(f"BAD {e}")
    print(f"{len(paths) - bad} valid, {bad} invalid")
    return 1 if bad else 0


def _plot(args) -> int:
    from dsr.data.io import load_shard, load_trajectory
    from dsr.data.plot import plot_trajectories

    trajs = []
    for p in map(Path, args.paths):
        files = sorted(p.rglob("*.npz")) if p.is_dir() else [p]
        for f in files:
            if f.name == "norm_stats.npz":
                continue
            try:
                trajs.append(load_trajectory(f))
            except Exception:
                trajs += load_shard(f)[0]
    if not trajs:
        print("error: no trajectories found", file=sys.stderr)
        return 2
    plot_trajectories(trajs[: args.num], args.out, title=args.title or "")
    print(f"wrote {args.out}")
    return 0


def _add_profile_argument(p) -> None:
    """``--profile`` (alias ``--config``) of ``demos`` and ``augment``: a data profile (dsr.data.config)."""
    p.add_argument("--profile", "--config", dest="profile", default="cpu", metavar="NAME_OR_YAML",
                   help="data profile: a name of configs/data/ (tiny: 4 augmented per task, for tests; cpu: the "
                        "defaults, the shipped prior's data; paper: App. A as written; recipes such as "
                        "augment_5cm) or a YAML path with demos:/augment: sections (base: inheritance, unknown "
                        "keys rejected); default cpu. --seed and --num-per-task override it")


def register(data_subparsers) -> None:
    """Add the data subcommands to the ``dsr data`` subparser group."""
    from dsr.tasks.registry import task_names

    # "all": the benchmark's five tasks (dsr.tasks.TASK_NAMES); any registered task by name (docs/tasks.md)
    tasks = ["all", *task_names()]
    p = data_subparsers.add_parser("demos", help="write the SYNTHETIC scripted demonstrations (7 per task)")
    p.add_argument("--out", default="data", help="output folder (default data/); files go to OUT/demos/TASK/")
    p.add_argument("--task", choices=tasks, default="all")
    p.add_argument("--seed", type=int, default=None, help="override demos.seed")
    _add_profile_argument(p)
    p.set_defaults(func=_demos)
    p = data_subparsers.add_parser(
        "import", help="recordings of real hands (world keypoints + object pose) into demonstrations",
        description="Convert hand-object recordings (.npz, .json or .csv: world-frame keypoints, object pose, "
                    "optional wrist pose) into validated right-hand trajectories in OUT/demos/TASK/NAME.npz, "
                    "where `dsr data augment --out OUT` reads them. Formats, wrist frame, mirroring and scale: "
                    "docs/data.md, 'Importing your own recordings'.")
    p.add_argument("files", nargs="+", metavar="FILE", help="recordings (.npz, .json or .csv)")
    p.add_argument("--format", required=True, choices=("mano21", "mediapipe21", "dsr25"),
                   help="keypoint layout: 21 points in MediaPipe/MANO order (0 wrist, thumb 1-4, index 5-8, "
                        "middle 9-12, ring 13-16, little 17-20) or the 25-point dsr25 layout")
    p.add_argument("--hand", required=True, choices=("right", "left"),
                   help="the recorded hand; a left hand is mirrored across the world x-z plane (y -> -y)")
    p.add_argument("--task", required=True, choices=task_names(),
                   help="the task the recordings show (any registered task: docs/tasks.md): sets the folder "
                        "OUT/demos/TASK/, and the default task text, object name and symmetry axis")
    p.add_argument("--fps", type=float, default=None, help="frame rate [Hz]; overrides the file's (required for .csv)")
    p.add_argument("--target-fps", type=float, default=None, help="resample to this frame rate [Hz] (default: keep)")
    p.add_argument("--task-text", default=None, help="task instruction (default: the task's)")
    p.add_argument("--object-name", default=None, help="object name (default: the task's)")
    p.add_argument("--scale", default="auto", metavar="auto|FLOAT",
                   help="hand-size factor on the wrist-frame keypoints: auto (default) = robot hand size / "
                        "recorded hand size (wrist to middle MCP); 1 keeps the recorded size")
    p.add_argument("--out", required=True, help="data folder; files go to OUT/demos/TASK/NAME.npz")
    p.set_defaults(func=_import)
    p = data_subparsers.add_parser("augment", help="object-centric augmentation (App. A) into npz shards")
    p.add_argument("--out", default="data", help="folder holding demos/ (default data/); writes OUT/augmented/")
    p.add_argument("--task", choices=tasks, default="all")
    p.add_argument("--seed", type=int, default=None, help="override augment.seed")
    p.add_argument("--num-per-task", type=int, default=None, help="override augment.num_per_task")
    _add_profile_argument(p)
    p.set_defaults(func=_augment)
    p = data_subparsers.add_parser("validate", help="validate trajectory files and shards (files or folders)")
    p.add_argument("paths", nargs="+")
    p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(func=_validate)
    p = data_subparsers.add_parser("plot", help="PNG of wrist/object paths and keypoints (Fig. 3(a) style)")
    p.add_argument("paths", nargs="+", help="trajectory files, shards or folders")
    p.add_argument("--out", required=True, help="PNG path")
    p.add_argument("--num", type=int, default=4, help="how many trajectories (default 4)")
    p.add_argument("--title", default=None)
    p.set_defaults(func=_plot)
