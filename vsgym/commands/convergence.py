"""``vsgym study convergence``: the convergence-rate study of Tahri 2010 (Tables I and II)."""

from __future__ import annotations

import argparse
from pathlib import Path

from vsgym.commands._common import make_camera, nonneg_float, output_path, positive_float
from vsgym.commands._preflight import check_outputs
from vsgym.parallel import add_backend_args, backend_options

PINHOLE_DEFAULT = "F = 800 px, u0 = v0 = 400 px, 800x800 (the paper's camera)"
UNIFIED_DEFAULT = "F = 722.9 px (Tahri's fisheye), u0 = v0 = 400 px, 800x800"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``convergence`` study."""
    from vsgym.controllers import FEATURE_SETS
    from vsgym.targets import TARGET_NAMES

    p = sub.add_parser(
        "convergence",
        help="convergence rates over random pose pairs (Tahri 2010, Tables I and II)",
        description="Convergence rates of IBVS with several feature sets over the same random "
        "(initial, desired) pose pairs, protocol of Tahri et al. 2010 section IV-C. Cameras: "
        f"pinhole {PINHOLE_DEFAULT}; unified {UNIFIED_DEFAULT}.",
    )
    p.add_argument("--target", choices=TARGET_NAMES, default="square")
    p.add_argument(
        "--features",
        default="sdelta,it,points",
        help=f"comma-separated feature sets among {', '.join(FEATURE_SETS)}",
    )
    p.add_argument("--runs", type=int, default=600)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--camera", choices=("pinhole", "unified"), default="pinhole")
    p.add_argument("--xi", type=nonneg_float, default=1.71)
    p.add_argument(
        "--noisy",
        action="store_true",
        help="10 %% focal error, 20 px principal-point error, pixel noise (--noise)",
    )
    p.add_argument("--noise", type=nonneg_float, default=0.1, help="pixel noise std with --noisy")
    p.add_argument("--max-iter", type=int, default=2000)
    p.add_argument(
        "--max-tilt",
        type=positive_float,
        default=None,
        help="half-angle (deg) of the random optical-axis cap; default 3/4 of the "
        "camera's half field of view",
    )
    p.add_argument(
        "--runs-per-task",
        type=int,
        default=None,
        help="runs servoed as one batch, one parallel task (default 100; the pixel noise "
        "is drawn per task)",
    )
    p.add_argument("--json", type=output_path, default=None)
    p.add_argument("--out", type=output_path, default=None, help="folder for convergence.png")
    add_backend_args(p)
    p.set_defaults(func=run)


def _check_features(features: list[str], camera, target) -> None:
    """Build each feature set's controller at the target's goal image, before any task.

    A feature set that cannot servo this target (invariant features on four points)
    fails here with its reason, not as a task that fails twice.
    """
    from vsgym.controllers import FEATURE_SETS, IBVS, make_features
    from vsgym.geometry import invert, transform_points

    X_star = transform_points(invert(target.desired_pose), target.points)
    uv_star, _ = camera.project(X_star)
    for name in features:
        if name not in FEATURE_SETS:
            raise ValueError(f"unknown feature set {name!r}; allowed: {', '.join(FEATURE_SETS)}")
        try:
            ctrl = IBVS(make_features(name, camera, target), uv_star, camera.depth(X_star))
            ctrl.twist(uv_star, camera.depth(X_star), strict=True)
        except ValueError as exc:
            raise ValueError(f"--features {name} on --target {target.name}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    """Run the study, print the table, write the JSON and the figure."""
    from vsgym.controllers.studies.convergence import (
        PAPER_RATES,
        RUNS_PER_TASK,
        convergence_study,
    )
    from vsgym.io import save_figure, write_json
    from vsgym.targets import get_target

    check_outputs(args, "convergence.png")  # before any work: a bad path fails now
    features = [f.strip() for f in args.features.split(",") if f.strip()]
    if not features:
        raise ValueError("--features needs at least one feature set")
    camera = (
        make_camera("pinhole", size=800)
        if args.camera == "pinhole"
        else make_camera("unified", focal=722.9, xi=args.xi, size=800)
    )
    target = get_target(args.target)
    if args.runs_per_task is not None and args.runs_per_task <= 0:
        raise ValueError(f"--runs-per-task must be > 0, got {args.runs_per_task}")
    _check_features(features, camera, target)
    label = "pinhole" if args.camera == "pinhole" else f"unified (xi = {args.xi:g})"
    print(
        f"convergence study: target {args.target}, {label} camera, {args.runs} runs, "
        f"seed {args.seed}, {'noisy' if args.noisy else 'perfect data'}",
        flush=True,
    )
    result = convergence_study(
        target,
        camera,
        features,
        runs=args.runs,
        seed=args.seed,
        noisy=args.noisy,
        pixel_noise=args.noise,
        max_iter=args.max_iter,
        max_tilt_deg=args.max_tilt,
        camera_name=label,
        progress=True,
        runs_per_task=RUNS_PER_TASK if args.runs_per_task is None else args.runs_per_task,
        **backend_options(args),
    )
    paper = PAPER_RATES.get((args.target, args.noisy)) if args.camera == "pinhole" else None
    print(result.table(paper))
    print(
        f"{result.seconds:.1f} s; a run converges within 1 mm and 0.1 deg in {args.max_iter} "
        "iterations"
    )
    if args.json is not None:
        write_json(args.json, result.to_json())
        print(f"  json: {args.json}")
    if args.out is not None:
        from vsgym.plotting import plot_convergence_rates

        title = (
            f"Convergence rates, {args.target}, {label} camera, "
            f"{'noisy' if args.noisy else 'perfect data'} ({args.runs} runs)"
        )
        fig = plot_convergence_rates(
            result.rates, result.failures, args.runs, paper=paper, title=title
        )
        path = save_figure(fig, Path(args.out) / "convergence.png", dpi=110)
        print(f"  figure: {path}")
    return 0
