"""``vsgym experiment malis2003``: the zooming-camera experiment of Malis 2003, section 7."""

from __future__ import annotations

import argparse
from pathlib import Path

from vsgym.commands._common import output_path, positive_float
from vsgym.commands._preflight import check_outputs


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``malis2003`` experiment."""
    p = sub.add_parser(
        "malis2003",
        help="Malis 2003 sec. 7: invariant visual servoing while the camera zooms",
        description="Reproduce the experiment of Malis 2003, section 7, in the free-camera "
        "simulator: reference image at f* = 2500 px, start at t_x = 350 mm, r_x = 4 deg, "
        "r_y = -17 deg (towards the target; the paper gives no sign) with f0 = 1670 px, "
        "control law with f_hat = 600 px and the desired "
        "depths, the heuristic zoom law during the servoing. Prints and saves the final "
        "errors and a figure like the paper's Fig. 4.",
    )
    p.add_argument("--f-hat", type=positive_float, default=600.0, help="the law's focal, px")
    p.add_argument("--gain", type=positive_float, default=0.1, help="lambda")
    p.add_argument("--no-zoom", action="store_true", help="keep the focal at f0")
    p.add_argument("--max-iter", type=int, default=2000)
    p.add_argument("--out", type=output_path, default=None, help="folder for malis2003.png")
    p.add_argument("--json", type=output_path, default=None, help="write the summary as JSON")
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from vsgym.controllers.malis2003 import Malis2003Config, run_malis2003
    from vsgym.io import write_json

    check_outputs(args, "malis2003.png")  # before any work: a bad path fails now
    if args.max_iter <= 0:
        raise ValueError(f"--max-iter must be > 0, got {args.max_iter}")
    config = Malis2003Config(
        f_hat=args.f_hat, gain=args.gain, max_iter=args.max_iter, zoom=not args.no_zoom
    )
    run = run_malis2003(config)
    summary = run.summary()
    print(
        f"Malis 2003 sec. 7 (invariant features, f_hat = {config.f_hat:.0f} px, "
        f"zoom {'on' if config.zoom else 'off'}): {summary['status']} after "
        f"{summary['iterations']} iterations\n"
        f"  start error: {summary['initial_translation_error_m'] * 1e3:.1f} mm, "
        f"{summary['initial_rotation_error_deg']:.2f} deg\n"
        f"  final error: {summary['final_translation_error_m'] * 1e3:.4f} mm, "
        f"{summary['final_rotation_error_deg']:.4f} deg\n"
        f"  true focal: {summary['f0_px']:.0f} px at the start, "
        f"{summary['min_focal_px']:.0f}..{summary['max_focal_px']:.0f} px during, "
        f"{summary['final_focal_px']:.0f} px at the end "
        f"(reference {summary['f_star_px']:.0f} px); points left the image: "
        f"{'yes' if summary['points_left_image'] else 'no'}"
    )
    if args.out is not None:
        from vsgym.io import save_figure
        from vsgym.plotting import plot_zoom_servo_run

        fig = plot_zoom_servo_run(
            run.result,
            run.camera,
            run.uv_star,
            title=f"Invariant visual servoing, zooming camera (f_hat = {config.f_hat:.0f} px)",
        )
        path = save_figure(fig, Path(args.out) / "malis2003.png", dpi=100)
        summary["figure"] = str(path)
        print(f"  figure: {path}")
    if args.json is not None:
        write_json(args.json, summary)
        print(f"  summary: {args.json}")
    return 0
