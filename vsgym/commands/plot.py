"""``vsgym plot``: learning curves of ``vsgym train`` runs (held-out success against steps)."""

from __future__ import annotations

import argparse
from pathlib import Path

from vsgym.commands._common import output_path


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plot`` sub-command."""
    p = sub.add_parser(
        "plot",
        help="learning curves of training runs: held-out success rate and return vs steps",
        description="Draw learning curves from vsgym train run folders: the held-out success "
        "rate and mean return of each evaluation (evaluations.json) against environment "
        "steps. Runs of the same env and algorithm (several seeds, a sweep) make one curve: "
        "their mean, with a band of one standard deviation. A RUN_DIR without "
        "evaluations.json stands for every run below it (a log folder, a sweep folder).",
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run folders")
    p.add_argument(
        "--out", type=output_path, required=True, help="the figure (.png, .pdf or .svg)"
    )
    p.add_argument("--title", default=None, help="the figure's title")
    p.add_argument(
        "--json",
        type=output_path,
        default=None,
        help="also write the curves (steps, mean, std) as JSON",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Read the runs, draw the figure, print one line per curve."""
    from vsgym.io import check_output, save_figure, write_json
    from vsgym.training.curves import (
        METRICS,
        find_runs,
        group_runs,
        mean_band,
        plot_learning_curves,
        read_run,
    )

    check_output(args.out, suffixes=(".png", ".pdf", ".svg"), what="--out")
    if args.json is not None:
        check_output(args.json, what="--json")
    curves = [read_run(d) for d in find_runs(args.runs)]
    summary = []
    for (env_id, algo), runs in group_runs(curves).items():
        entry = {"env_id": env_id, "algo": algo, "runs": [str(r.run_dir) for r in runs]}
        for metric in METRICS:
            steps, mean, std = mean_band(runs, metric)
            entry[metric] = {"timesteps": steps, "mean": mean, "std": std}
        summary.append(entry)
        last = entry["success_rate"]
        print(
            f"{algo} on {env_id}: {len(runs)} run(s); held-out success at "
            f"{int(last['timesteps'][-1])} steps: {100 * last['mean'][-1]:.1f} % "
            f"(std {100 * last['std'][-1]:.1f})"
        )
    fig = plot_learning_curves(curves, title=args.title)
    print(f"  figure: {save_figure(fig, args.out, dpi=110)}")
    if args.json is not None:
        print(f"  json: {write_json(args.json, {'curves': summary})}")
    return 0
