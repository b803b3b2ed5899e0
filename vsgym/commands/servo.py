"""``vsgym servo``: one free-camera servoing episode from a seeded random start."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vsgym.commands._common import (
    make_camera,
    nominal_camera,
    nonneg_float,
    output_path,
    positive_float,
)
from vsgym.commands._preflight import check_outputs
from vsgym.targets import TARGET_NAMES


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``servo`` sub-command."""
    from vsgym.controllers import DEPTH_MODES, FEATURE_SETS, INTERACTION_MODES

    p = sub.add_parser(
        "servo",
        help="run one free-camera servoing episode from a seeded random start",
        description="Run one free-camera visual-servoing episode from a seeded random start "
        "pose, print a summary and write a figure like the papers' (feature errors, "
        "velocities, image trajectories, pose errors).",
    )
    p.add_argument("--target", choices=TARGET_NAMES, default="square")
    p.add_argument("--features", choices=tuple(FEATURE_SETS), default="points")
    p.add_argument("--camera", choices=("pinhole", "unified"), default="pinhole")
    p.add_argument("--xi", type=nonneg_float, default=1.71, help="unified model parameter")
    p.add_argument("--focal", type=positive_float, default=None, help="true focal length, px")
    p.add_argument("--interaction", choices=INTERACTION_MODES, default="current")
    p.add_argument("--depth", choices=DEPTH_MODES, default="true")
    p.add_argument("--gain", type=positive_float, default=0.1, help="lambda")
    p.add_argument(
        "--adaptive-gain",
        metavar="L0,LINF,SLOPE",
        default=None,
        help="ViSP adaptive gain (gain at 0, gain at infinity, slope at 0) instead of --gain",
    )
    p.add_argument(
        "--focal-error", type=float, default=0.0, help="relative focal error of the model"
    )
    p.add_argument("--pp-error", type=float, default=0.0, help="principal-point error, px")
    p.add_argument("--noise", type=nonneg_float, default=0.0, help="pixel noise std, px")
    p.add_argument("--max-iter", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=output_path, default=None, help="folder for the figure servo.png")
    p.add_argument("--json", type=output_path, default=None, help="write the summary as JSON")
    p.set_defaults(func=_cmd_servo)


def _parse_adaptive(text: str):
    from vsgym.controllers import AdaptiveGain

    try:
        l0, linf, slope = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(
            f"--adaptive-gain takes three numbers L0,LINF,SLOPE, got {text!r}"
        ) from None
    return AdaptiveGain(l0, linf, slope)


def _cmd_servo(args: argparse.Namespace) -> int:
    from vsgym.controllers import IBVS, make_features
    from vsgym.freecam import random_start_poses, run_servo
    from vsgym.geometry import invert, transform_points
    from vsgym.io import write_json
    from vsgym.targets import get_target

    check_outputs(args, "servo.png")  # before any work: a bad path fails now
    if args.max_iter <= 0:
        raise ValueError(f"--max-iter must be > 0, got {args.max_iter}")
    rng = np.random.default_rng(args.seed)
    camera = make_camera(args.camera, focal=args.focal, xi=args.xi)
    model = nominal_camera(camera, args.focal_error, args.pp_error)
    target = get_target(args.target)
    X_star = transform_points(invert(target.desired_pose), target.points)
    uv_star, _ = camera.project(X_star)
    gain = _parse_adaptive(args.adaptive_gain) if args.adaptive_gain else args.gain
    controller = IBVS(
        make_features(args.features, model, target),
        uv_star,
        model.depth(X_star),
        gain=gain,
        interaction=args.interaction,
        depth=args.depth,
    )
    start = random_start_poses(rng, target, camera, 1)
    t0 = time.perf_counter()
    result = run_servo(
        controller, camera, target, start, max_iter=args.max_iter, pixel_noise=args.noise, rng=rng
    )
    elapsed = time.perf_counter() - t0
    t_init, r_init = result.pose_errors[0, 0]
    summary = {
        "command": "servo",
        "target": args.target,
        "features": args.features,
        "camera": args.camera,
        "xi": args.xi if args.camera == "unified" else 0.0,
        "interaction": args.interaction,
        "depth": args.depth,
        "gain": args.adaptive_gain or args.gain,
        "focal_error": args.focal_error,
        "pp_error_px": args.pp_error,
        "pixel_noise_px": args.noise,
        "seed": args.seed,
        "status": str(result.status[0]),
        "converged": bool(result.converged[0]),
        "iterations": int(result.iterations[0]),
        "initial_translation_error_m": float(t_init),
        "initial_rotation_error_deg": float(np.rad2deg(r_init)),
        "final_translation_error_m": float(result.translation_error[0]),
        "final_rotation_error_deg": float(np.rad2deg(result.rotation_error[0])),
        "wall_time_s": elapsed,
    }
    print(
        f"{args.features} features, IBVS on '{args.target}' ({args.camera} camera), "
        f"seed {args.seed}: "
        f"{summary['status']} after {summary['iterations']} iterations\n"
        f"  start error: {t_init * 1e3:.1f} mm, {np.rad2deg(r_init):.2f} deg\n"
        f"  final error: {summary['final_translation_error_m'] * 1e3:.4f} mm, "
        f"{summary['final_rotation_error_deg']:.4f} deg"
    )
    if args.out is not None:
        from vsgym.io import save_figure
        from vsgym.plotting import plot_servo_run

        fig = plot_servo_run(
            result, camera, uv_star, title=f"{args.features} IBVS, target {args.target}"
        )
        path = save_figure(fig, Path(args.out) / "servo.png", dpi=110)
        summary["figure"] = str(path)
        print(f"  figure: {path}")
    if args.json is not None:
        write_json(args.json, summary)
        print(f"  summary: {args.json}")
    return 0
