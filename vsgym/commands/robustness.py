"""``vsgym study robustness``: maps of local stability under calibration and depth errors."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vsgym.cameras import CAMERA_TYPES
from vsgym.commands._common import make_camera, nonneg_float, output_path, positive_float
from vsgym.commands._preflight import check_outputs
from vsgym.parallel import add_backend_args, backend_options
from vsgym.targets import TARGET_NAMES


def _controller(text: str) -> str:
    """A feature set or an analytic variant FEATURES/INTERACTION/DEPTH, checked."""
    from vsgym.controllers.variants import parse_variant

    try:
        parse_variant(text, depth=BARE_DEPTH)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} ({exc})") from None
    return text


BARE_DEPTH = "desired"
"""The depths of a bare feature-set name: the nominal ones at the goal (the maps' loop)."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``robustness`` study."""
    from vsgym.controllers import FEATURE_SETS
    from vsgym.controllers.robustness import AXES
    from vsgym.controllers.variants import VARIANT_DEPTHS

    p = sub.add_parser(
        "robustness",
        help="Malis 2003 sec. 5: stability maps over two parameter-error axes",
        description="Map, cell by cell over two error axes, the local stability of "
        "v = -lambda L_hat^+ (s - s*) at the goal: eig(Q), Q = L_hat^+ L (exact), the "
        "Bauer-Fike certified region, the Kharitonov verdict for the box from the nominal "
        "cell, and the convergence of the non-linear loop from a small displacement. "
        f"Axes NAME:LOW:HIGH with NAME in {', '.join(AXES)}: focal and depth are relative "
        "errors of the estimate (f_hat = f (1 + e)), pp a shift of u0 and v0 in pixels, "
        "depthdist per-point errors Z_i (1 + e d_i) along the worst direction d, xi an "
        "absolute error (unified camera), k1 unmodelled distortion: the true lens has "
        "radial coefficient k1 = e, the model none (pinhole camera).",
    )
    p.add_argument(
        "--controller",
        type=_controller,
        default="invariant",
        help=f"a feature set ({', '.join(FEATURE_SETS)}) or an analytic variant "
        f"FEATURES/INTERACTION/DEPTH (interaction current, desired or mean, or broyden "
        f"with --no-empirical; depth "
        f"{', '.join(VARIANT_DEPTHS)}), e.g. points/current/constant: eig(Q) and "
        f"Bauer-Fike with its depths at the goal, the loop with its L_hat and depths. A "
        f"bare name is NAME/current/{BARE_DEPTH} (at the goal the same Q as estimated)",
    )
    p.add_argument("--target", choices=TARGET_NAMES, default="malis7")
    p.add_argument("--camera", choices=tuple(CAMERA_TYPES), default="pinhole")
    p.add_argument("--xi", type=nonneg_float, default=1.71, help="unified model parameter")
    p.add_argument("--x", default="focal:-0.8:0.8", help="x axis NAME:LOW:HIGH")
    p.add_argument("--y", default="depth:-0.5:0.5", help="y axis NAME:LOW:HIGH")
    p.add_argument("--grid", type=int, default=41, help="cells per axis")
    p.add_argument("--gain", type=positive_float, default=0.1, help="lambda of the loop")
    p.add_argument("--max-iter", type=int, default=1000, help="iterations of the loop")
    p.add_argument("--no-empirical", action="store_true", help="skip the non-linear loop")
    p.add_argument(
        "--claims",
        action="store_true",
        help="also measure the focal error tolerated and the critical depth-distribution error",
    )
    p.add_argument("--out", type=output_path, default=None, help="folder for robustness.png")
    p.add_argument("--json", type=output_path, default=None, help="write the grids as JSON")
    add_backend_args(p)
    p.set_defaults(func=_cmd)


def _defined(grid: np.ndarray) -> np.ndarray:
    """The grid with None (JSON null) in the cells outside the models' domain (NaN)."""
    return np.where(np.isfinite(grid), grid, None)


def _fmt(x: float | None) -> str:
    return "none up to the scan's end" if x is None else f"{x:.4f}"


def _cmd(args: argparse.Namespace) -> int:
    from vsgym.controllers import make_features
    from vsgym.controllers.robustness import (
        claims,
        goal_image,
        parameter_names,
        parse_axis,
        robustness_map,
        sensitivities,
    )
    from vsgym.controllers.variants import describe, parse_variant
    from vsgym.io import write_json
    from vsgym.targets import get_target

    check_outputs(args, "robustness.png")  # before any work: a bad path fails now
    if args.grid < 2:
        raise ValueError(f"--grid must be >= 2, got {args.grid}")
    if args.max_iter <= 0:
        raise ValueError(f"--max-iter must be > 0, got {args.max_iter}")
    x, y = parse_axis(args.x), parse_axis(args.y)
    variant = parse_variant(args.controller, depth=BARE_DEPTH)
    if args.claims and variant.depth == "constant":
        raise ValueError(
            "--claims analyse per-point depth errors of the feature set; a constant-depth "
            f"variant ({variant.name}) has none of its own: drop --claims or use "
            f"{variant.features}/{variant.interaction}/desired"
        )
    camera = make_camera(args.camera, xi=args.xi)
    target = get_target(args.target)
    t0 = time.perf_counter()
    rmap = robustness_map(
        variant,
        camera,
        target,
        x,
        y,
        grid=args.grid,
        empirical=not args.no_empirical,
        gain=args.gain,
        max_iter=args.max_iter,
        progress=True,
        **backend_options(args),
    )
    uv, depth, _ = goal_image(camera, target)
    features = make_features(variant.features, camera, target)
    mu = sensitivities(features, uv, variant.goal_depths(depth))
    names = parameter_names(camera, target.n_points)
    stable, cert, kh = rmap.eig_stable, rmap.certified, rmap.kharitonov
    kh_ok = all(bool(stable[rmap.box(iy, ix)].all()) for iy, ix in zip(*np.nonzero(kh)))
    summary = {
        "study": "robustness",
        "controller": args.controller,
        "variant": describe(variant),
        "target": args.target,
        "camera": args.camera,
        "xi": args.xi if args.camera == "unified" else 0.0,
        "x": {"name": x.name, "low": x.low, "high": x.high, "values": rmap.x_values},
        "y": {"name": y.name, "low": y.low, "high": y.high, "values": rmap.y_values},
        "grid": args.grid,
        "mu": dict(zip(names, mu)),
        "fractions": {
            "eig_stable": float(stable.mean()),
            "bauer_fike_first_order": float(rmap.bf_linear.mean()),
            "bauer_fike_certified": float(cert.mean()),
            "kharitonov": float(kh.mean()),
            "converged": None if rmap.converged is None else float(rmap.converged.mean()),
            "in_domain": float(rmap.in_domain.mean()),
        },
        "checks": {
            "certified_subset_of_eig_stable": bool(not (cert & ~stable).any()),
            "first_order_bauer_fike_cells_not_stable": int((rmap.bf_linear & ~stable).sum()),
            "kharitonov_boxes_all_eig_stable": kh_ok,
            "converged_but_not_eig_stable": None
            if rmap.converged is None
            else int((rmap.converged & ~stable).sum()),
            "eig_stable_but_not_converged": None
            if rmap.converged is None
            else int((~rmap.converged & stable).sum()),
        },
        "depth_direction": rmap.direction,
        "grids": {
            "margin": _defined(rmap.margin),
            "eig_stable": stable,
            "bauer_fike_sum": _defined(rmap.bauer_fike),
            "q_minus_identity_norm": _defined(rmap.q_distance),
            "bauer_fike_certified": cert,
            "kharitonov": kh,
            "converged": rmap.converged,
            "iterations": rmap.iterations,
            "in_domain": rmap.in_domain,
        },
    }
    if args.claims:
        summary["claims"] = claims(variant.features, camera, uv, depth, target)
    summary["wall_time_s"] = time.perf_counter() - t0
    f = summary["fractions"]
    print(
        f"robustness of '{args.controller}' on '{args.target}' ({args.camera}), "
        f"{x.name} x {y.name}, {args.grid}x{args.grid} cells:\n"
        f"  eig(Q) stable {f['eig_stable']:.1%}, Bauer-Fike certified "
        f"{f['bauer_fike_certified']:.1%} (first order alone {f['bauer_fike_first_order']:.1%}), "
        f"Kharitonov boxes {f['kharitonov']:.1%}"
        + ("" if f["converged"] is None else f", loop converged {f['converged']:.1%}")
        + f"\n  checks: {summary['checks']}\n  mu (per unit relative error): "
        + ", ".join(f"{k} {v:.3g}" for k, v in summary["mu"].items())
    )
    if args.claims:
        c = summary["claims"]
        print(
            f"  focal error with eig(Q) stable: {c['focal_error_stable'][0]:+.3f} .. "
            f"{c['focal_error_stable'][1]:+.3f}; Bauer-Fike certified: "
            f"{c['focal_error_certified'][0]:+.3f} .. {c['focal_error_certified'][1]:+.3f}\n"
            f"  smallest per-point depth error making Q unstable: "
            f"{_fmt(c['critical_depth_error'])} along d = "
            f"{np.round(c['critical_depth_direction'], 3)}\n"
            f"  along 200 random directions (seed 0): 10/50/90th percentiles "
            + "/".join(_fmt(p) for p in c["random_directions"]["percentiles_10_50_90"])
            + f", stable up to 0.5 along {c['random_directions']['stable_up_to_upper']:.0%}"
        )
    if args.out is not None:
        from vsgym.io import save_figure
        from vsgym.plotting import plot_robustness_map

        path = save_figure(plot_robustness_map(rmap), Path(args.out) / "robustness.png", dpi=110)
        summary["figure"] = str(path)
        print(f"  figure: {path}")
    if args.json is not None:
        write_json(args.json, summary)
        print(f"  grids: {args.json}")
    return 0
