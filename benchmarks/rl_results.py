"""The RL baselines table: trained runs beside the analytic controllers, same held-out seeds.

    python benchmarks/rl_results.py --runs runs/rl [runs/rl-zoom ...] --analytic runs/analytic \
        [--json runs/rl/results.json] [--markdown runs/rl/results.md]

Reads every run folder under the ``--runs`` folders (``vsgym train``'s
``final_evaluation.json``: the best checkpoint, selected by held-out success on seeds
10000+, evaluated on seeds 20000-20099 of the PyBullet env) and every ``vsgym evaluate``
JSON under ``--analytic`` (the same seeds). Per env and algorithm: success rate, mean +-
std over training seeds; median final translation error and median steps to success
(medians of the seeds' medians); training steps and wall time. Per analytic controller:
success with its Wilson interval, the same medians; its label is the JSON file's name
after "ENV-".
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from vsgym.io import atomic_write, write_json


def seed_result(run: Path) -> dict:
    """One run folder's training seed and held-out result (its best checkpoint)."""
    args = yaml.safe_load((run / "args.yml").read_text())
    record = json.loads((run / "best_model.json").read_text())
    doc = json.loads((run / "final_evaluation.json").read_text())
    # a run stopped before its budget has no model.json: its extent is its last evaluation
    finished = (run / "model.json").is_file()
    last = max(json.loads((run / "evaluations.json").read_text())["evaluations"],
               key=lambda e: e["timesteps"])  # fmt: skip
    return {
        "run": str(run),
        "env": args["env"],
        "algo": args["algo"],
        "seed": args["seed"],
        "success_rate": doc["success_rate"],
        "median_translation_mm": 1000 * doc["final_translation_error_m"]["median"],
        "median_steps": (doc["steps_to_converge"] or {}).get("median"),
        "timesteps": record["timesteps"] if finished else last["timesteps"],  # steps trained
        # stopped by hand before its budget (record["timesteps"])
        "stopped": not finished and last["timesteps"] < record["timesteps"],
        "best_at": record["timesteps_trained"],  # the selected checkpoint
        "wall_time_s": json.loads((run / "model.json").read_text())["wall_time_s"]
        if finished
        else last["wall_time_s"],
    }


def _runs(roots: list[Path]) -> dict[tuple[str, str], list[dict]]:
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for root in roots:
        for final in sorted(root.glob("*/*/final_evaluation.json")):
            result = seed_result(final.parent)
            groups[(result["env"], result["algo"])].append(result)
    return groups


def _analytic(root: Path) -> list[dict]:
    rows = []
    for path in sorted(root.glob("*.json")):
        doc = json.loads(path.read_text())
        rows.append(
            {
                "env": doc["env"],
                "controller": path.stem.split("-", 1)[1],  # ENV-LABEL.json
                "success_rate": doc["success_rate"],
                "ci95": doc["success_rate_ci95"],
                "median_translation_mm": 1000 * doc["final_translation_error_m"]["median"],
                "median_steps": (doc["steps_to_converge"] or {}).get("median"),
                "episodes": doc["episodes"],
                "seed": doc["seed"],
            }
        )
    return rows


def _median(values):
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def _fmt(v, digits=1):
    return "-" if v is None else f"{v:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=Path, nargs="+", default=[Path("runs/rl")])
    ap.add_argument("--analytic", type=Path, default=Path("runs/analytic"))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()
    learned = []
    for (env, algo), runs in sorted(_runs(args.runs).items()):
        success = np.array([r["success_rate"] for r in runs])
        learned.append(
            {
                "env": env,
                "algo": algo,
                "seeds": [r["seed"] for r in runs],
                "success_mean": float(success.mean()),
                "success_std": float(success.std()),
                "median_translation_mm": _median([r["median_translation_mm"] for r in runs]),
                "median_steps": _median([r["median_steps"] for r in runs]),
                "timesteps": [r["timesteps"] for r in runs],
                "wall_time_s": [r["wall_time_s"] for r in runs],
                "stopped": any(r["stopped"] for r in runs),
                "runs": runs,
            }
        )
    analytic = _analytic(args.analytic)
    lines = [
        "| env | policy | training seeds | success | final error, median (mm) "
        "| steps to success, median | budget (steps) | wall time (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env in sorted({r["env"] for r in learned} | {r["env"] for r in analytic}):
        for r in (r for r in learned if r["env"] == env):
            lines.append(
                f"| `{env}` | {r['algo'].upper()} | {len(r['seeds'])} "
                f"| {100 * r['success_mean']:.1f} % +- {100 * r['success_std']:.1f} "
                f"| {_fmt(r['median_translation_mm'], 2)} | {_fmt(r['median_steps'])} "
                f"| {max(r['timesteps']):,}{' (stopped)' if r['stopped'] else ''} "
                f"| {_fmt(float(np.mean(r['wall_time_s'])), 0)} |"
            )
        for r in (r for r in analytic if r["env"] == env):
            lo, hi = json.loads(r["ci95"]) if isinstance(r["ci95"], str) else r["ci95"]
            lines.append(
                f"| `{env}` | {r['controller']} | - "
                f"| {100 * r['success_rate']:.0f} % [{100 * lo:.1f}, {100 * hi:.1f}] "
                f"| {_fmt(r['median_translation_mm'], 2)} | {_fmt(r['median_steps'])} | - | - |"
            )
    table = "\n".join(lines) + "\n"
    print(table)
    if args.json:
        write_json(args.json, {"learned": learned, "analytic": analytic})
    if args.markdown:
        atomic_write(args.markdown, lambda tmp: Path(tmp).write_text(table))


if __name__ == "__main__":
    main()
