"""``dsr data calibrate`` and ``dsr data convert-recording`` (App. A.1; formats in docs/calibration.md)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["register"]


def _calibrate(args: argparse.Namespace) -> int:
    from dsr.data.calibration import calibrate_samples, load_samples, save_calibration

    try:
        samples = load_samples(args.samples)
        result = calibrate_samples(
            samples, method=args.method, outlier_threshold=args.outlier_threshold, outlier_scale=args.outlier_scale,
            max_rejection_rounds=args.rejection_rounds, huber_delta=args.huber_delta,
        )
    except (ValueError, OSError) as exc:
        print(f"dsr data calibrate: error: {exc}", file=sys.stderr)
        return 2
    save_calibration(args.out, result, extra={"samples_file": str(args.samples)})
    rep = result.report()
    print(f"T_S_to_W written to {args.out} ({rep['method']}): {rep['num_inliers']}/{rep['num_samples']} inliers, "
          f"RMSE inliers {1000 * rep['rmse_inliers_m']:.3f} mm, all {1000 * rep['rmse_all_m']:.3f} mm, "
          f"initial SVD {1000 * rep['rmse_initial_svd_m']:.3f} mm; outliers {rep['outlier_indices']}")
    return 0


def _convert(args: argparse.Namespace) -> int:
    import numpy as np

    from dsr.data.calibration import load_calibration
    from dsr.data.recording import ConversionOptions, convert_recording, load_recording
    from dsr.io_utils import atomic_write_json

    try:
        rec = load_recording(args.recording)
        T_S_to_W = load_calibration(args.calibration)
        T_wrist_to_S = None
        if args.wrist_to_s is not None:
            from dsr.data.calibration import check_array, check_transforms

            T_wrist_to_S = check_array(np.loadtxt(args.wrist_to_s), "T_wrist_to_S", (4, 4), str(args.wrist_to_s))
            check_transforms(T_wrist_to_S, "T_wrist_to_S", str(args.wrist_to_s))
        if args.object_name is not None:
            rec.object_name = args.object_name
        if args.task_text is not None:
            rec.task_text = args.task_text
        options = ConversionOptions(camera_mode=args.camera_mode, min_confidence=args.min_confidence,
                                    max_gap_frames=args.max_gap_frames, min_segment_frames=args.min_segment_frames,
                                    T_wrist_to_S=T_wrist_to_S)
        segments, report = convert_recording(rec, T_S_to_W, options, source_name=str(args.recording))
    except (ValueError, OSError) as exc:
        print(f"dsr data convert-recording: error: {exc}", file=sys.stderr)
        return 2
    # Written by another module; imported here so that calibration works without it.
    from dsr.data.io import save_trajectory

    out_dir = Path(args.out_dir)
    stem = Path(args.recording).stem
    written = []
    for i, traj in enumerate(segments):
        path = out_dir / f"{stem}_seg{i:02d}.npz"
        save_trajectory(path, traj)
        written.append(str(path))
    report["written"] = written
    atomic_write_json(out_dir / f"{stem}_conversion.json", report)
    print(f"{len(segments)} segment(s), {report['frames_kept']}/{report['num_frames']} frames kept; "
          f"report in {out_dir / (stem + '_conversion.json')}")
    for name, stream in report["streams"].items():
        print(f"  {name}: {stream['missing_frames']} missing, interpolated gaps {stream['interpolated_gaps']}, "
              f"split at {stream['split_gaps']}")
    return 0


def register(data_subparsers) -> None:
    """Add the calibration subcommands to the ``dsr data`` subparser group."""
    cal = data_subparsers.add_parser(
        "calibrate", help="glove skeleton S -> wrist cube W calibration (robust rigid registration, App. A.1)")
    cal.add_argument("--samples", required=True, type=Path, help="samples .json or .npz (p_S, p_C, T_W_to_C)")
    cal.add_argument("--out", required=True, type=Path, help="output JSON: T_S_to_W and its report, written atomically")
    cal.add_argument("--method", choices=("robust", "svd", "huber"), default="robust",
                     help="robust = SVD + outlier rejection + Huber IRLS (default); svd / huber for comparison")
    cal.add_argument("--outlier-threshold", type=float, default=0.01, help="outlier residual threshold [m] (default 0.01)")
    cal.add_argument("--outlier-scale", type=float, default=3.0,
                     help="the threshold is at least this times the median residual (default 3)")
    cal.add_argument("--rejection-rounds", type=int, default=10, help="fit-and-reject rounds, 1 = single pass (default 10)")
    cal.add_argument("--huber-delta", type=float, default=0.003, help="Huber transition [m] (default 0.003)")
    cal.set_defaults(func=_calibrate)

    conv = data_subparsers.add_parser(
        "convert-recording", help="glove + wrist cube + object recording (.npz) -> trajectory segments")
    conv.add_argument("--recording", required=True, type=Path, help="recording .npz (see docs/calibration.md)")
    conv.add_argument("--calibration", required=True, type=Path, help="calibration JSON from `dsr data calibrate`")
    conv.add_argument("--out-dir", required=True, type=Path, help="folder for <stem>_segNN.npz and <stem>_conversion.json")
    conv.add_argument("--camera-mode", choices=("best", "fuse"), default="best",
                      help="object pose per frame: best-confidence camera, or confidence-weighted fusion (default best)")
    conv.add_argument("--min-confidence", type=float, default=0.0, help="object detections below count as missing")
    conv.add_argument("--max-gap-frames", type=int, default=5, help="interpolate gaps up to this many frames (default 5)")
    conv.add_argument("--min-segment-frames", type=int, default=2, help="drop shorter segments (default 2)")
    conv.add_argument("--wrist-to-s", type=Path, default=None,
                      help="text file with the 4x4 T_wrist_to_S aligning S to the conventions' wrist frame (default I)")
    conv.add_argument("--object-name", default=None, help="override the recording's object_name")
    conv.add_argument("--task-text", default=None, help="override the recording's task_text")
    conv.set_defaults(func=_convert)
