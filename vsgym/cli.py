"""The ``vsgym`` command line: one entry point, one sub-command per job.

vsgym servo --target square --features points --camera pinhole --seed 0 --out runs/demo
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vsgym import __version__
from vsgym.cameras import Camera, PinholeCamera, UnifiedCamera
from vsgym.targets import TARGET_NAMES

__all__ = ["main", "build_parser", "make_camera"]


def make_camera(
    kind: str, *, focal: float | None = None, xi: float = 1.71, size: int | None = None
) -> Camera:
    """The default cameras of the suite.

    ``pinhole``: the protocol camera of Tahri 2010 section IV-C (F = 800 px, u0 = v0 =
    400 px, 800x800). ``unified``: the omnidirectional camera of Tahri's noise study
    (F = 500 px, u0 = v0 = 300 px, 600x600) with parameter ``xi``.
    """
    if kind == "pinhole":
        size = size or 800
        return PinholeCamera(focal or 800.0, size / 2, size / 2, size, size)
    if kind == "unified":
        size = size or 600
        return UnifiedCamera(focal or 500.0, size / 2, size / 2, size, size, xi)
    raise ValueError(f"camera must be 'pinhole' or 'unified', got {kind!r}")


def _nominal(camera: Camera, focal_error: float, pp_error: float) -> Camera:
    """The controller's model: focal scaled by (1 + focal_error), principal point shifted."""
    import dataclasses

    return dataclasses.replace(
        camera,
        f=camera.f * (1.0 + focal_error),
        u0=camera.u0 + pp_error,
        v0=camera.v0 + pp_error,
        zoom=None,
    )


def _positive_float(text: str) -> float:
    value = float(text)
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _nonneg_float(text: str) -> float:
    value = float(text)
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def _add_servo(sub: argparse._SubParsersAction) -> None:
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
    p.add_argument("--xi", type=_nonneg_float, default=1.71, help="unified model parameter")
    p.add_argument("--focal", type=_positive_float, default=None, help="true focal length, px")
    p.add_argument("--interaction", choices=INTERACTION_MODES, default="current")
    p.add_argument("--depth", choices=DEPTH_MODES, default="true")
    p.add_argument("--gain", type=_positive_float, default=0.1, help="lambda")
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
    p.add_argument("--noise", type=_nonneg_float, default=0.0, help="pixel noise std, px")
    p.add_argument("--max-iter", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="folder for the figure servo.png")
    p.add_argument("--json", type=Path, default=None, help="write the summary as JSON")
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

    if args.max_iter <= 0:
        raise ValueError(f"--max-iter must be > 0, got {args.max_iter}")
    rng = np.random.default_rng(args.seed)
    camera = make_camera(args.camera, focal=args.focal, xi=args.xi)
    model = _nominal(camera, args.focal_error, args.pp_error)
    target = get_target(args.target)
    X_star = transform_points(invert(target.desired_pose), target.points)
    uv_star, _ = camera.project(X_star)
    gain = _parse_adaptive(args.adaptive_gain) if args.adaptive_gain else args.gain
    controller = IBVS(
        make_features(args.features, model),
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
        f"{args.features} IBVS on '{args.target}' ({args.camera} camera), seed {args.seed}: "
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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``vsgym`` command."""
    parser = argparse.ArgumentParser(
        prog="vsgym", description="Eye-in-hand visual-servoing research suite."
    )
    parser.add_argument("--version", action="version", version=f"vsgym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_servo(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv`` and run the sub-command; bad values exit with code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, TypeError) as exc:
        parser.exit(2, f"vsgym {args.command}: error: {exc}\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
