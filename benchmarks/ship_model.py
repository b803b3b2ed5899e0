"""Ship the best of several training seeds: its zip, statistics and record, every seed listed.

    python benchmarks/ship_model.py runs/rl/ppo/vsgym-ZoomServo-v0_{1,2,3} --name zoom-ppo

The best run is the one with the highest held-out success (``final_evaluation.json``,
seeds 20000+), then the fewest median steps to success. Its ``best_model.zip`` (and
``best_model_vecnormalize.pkl``) go to ``training/models/<name>.zip`` (``.pkl``), its
record to ``<name>.json`` with ``commands`` (every seed's command), ``training_seeds``
(every seed's result, as ``rl_results.py`` reads them) and ``final_evaluation``.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from rl_results import seed_result  # the script beside this one

from vsgym.io import write_json

MODELS = Path(__file__).resolve().parents[1] / "training" / "models"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders of vsgym train")
    ap.add_argument("--name", required=True, help="the shipped file stem, e.g. zoom-ppo")
    args = ap.parse_args()
    results = [seed_result(run) for run in args.runs]
    best = max(
        range(len(args.runs)),
        key=lambda i: (results[i]["success_rate"], -(results[i]["median_steps"] or 1e9)),
    )
    run = args.runs[best]
    record = json.loads((run / "best_model.json").read_text())
    record.update(
        model=f"{args.name}.zip",
        commands=[(r / "command.txt").read_text().strip() for r in args.runs],
        final_evaluation=json.loads((run / "final_evaluation.json").read_text()),
        run_folder=str(run),
        training_seeds=results,
    )
    shutil.copyfile(run / "best_model.zip", MODELS / f"{args.name}.zip")
    stats = run / "best_model_vecnormalize.pkl"
    if stats.is_file():
        shutil.copyfile(stats, MODELS / f"{args.name}_vecnormalize.pkl")
    write_json(MODELS / f"{args.name}.json", record)
    print(f"shipped {run} (seed {results[best]['seed']}) as training/models/{args.name}.zip")


if __name__ == "__main__":
    main()
