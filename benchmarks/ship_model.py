"""Ship the best of several training seeds: its zip (statistics inside), its record, every seed.

    python benchmarks/ship_model.py runs/rl/ppo/vsgym-ZoomServo-v0_{1,2,3} --name zoom-ppo

The best run is the one with the highest held-out success (``final_evaluation.json``,
seeds 20000+), then the fewest median steps to success. Its ``best_model.zip`` goes to
``training/models/<name>.zip`` with its observation statistics inside (a run of an older
vsgym kept them in ``best_model_vecnormalize.pkl``: they are moved into the zip), its
record to ``<name>.json`` with ``commands`` (every seed's command), ``training_seeds``
(every seed's result, as ``rl_results.py`` reads them) and ``final_evaluation``.

With ``--study STUDY.json`` (a ``vsgym study zoom`` JSON that ran every run's
``best_model.zip``) the runs are ranked and recorded by their rows there (success, then
the smallest median final error) instead of ``final_evaluation.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from rl_results import seed_result  # the script beside this one

from vsgym.io import write_json
from vsgym.training.agents import embed_normalization, embedded_normalization
from vsgym.training.algorithms import load_normalization

MODELS = Path(__file__).resolve().parents[1] / "training" / "models"


def study_results(runs: list[Path], study: Path) -> tuple[list[dict], list[dict]]:
    """Each run's result and row in a ``vsgym study zoom`` JSON (its ``best_model.zip``)."""
    import yaml

    doc = json.loads(study.read_text())
    by_model = {Path(r["model"]).resolve(): r for r in doc["rows"] if r.get("model")}
    results, rows = [], []
    for run in runs:
        row = by_model.get((run / "best_model.zip").resolve())
        if row is None:
            raise SystemExit(f"{study} has no row of {run / 'best_model.zip'}")
        run_args = yaml.safe_load((run / "args.yml").read_text())
        results.append({
            "run": str(run), "env": run_args["env"], "algo": run_args["algo"],
            "seed": run_args["seed"], "success_rate": row["success_rate"],
            "median_translation_mm": row["final_translation_error_mm"]["median"],
            "label": row["label"],
        })  # fmt: skip
        kept = {k: v for k, v in row.items() if not isinstance(v, list) or k == "successes"}
        rows.append({"study": str(study), "env": doc["env"], "seeds": doc["seeds"], **kept})
    return results, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders of vsgym train")
    ap.add_argument("--name", required=True, help="the shipped file stem, e.g. zoom-ppo")
    ap.add_argument("--study", type=Path, default=None, help="a vsgym study zoom JSON")
    args = ap.parse_args()
    if args.study is None:
        results = [seed_result(run) for run in args.runs]
        finals = [json.loads((r / "final_evaluation.json").read_text()) for r in args.runs]
        rank = [(r["success_rate"], -(r["median_steps"] or 1e9)) for r in results]
    else:
        results, finals = study_results(args.runs, args.study)
        rank = [(r["success_rate"], -r["median_translation_mm"]) for r in results]
    best = max(range(len(args.runs)), key=lambda i: rank[i])
    run = args.runs[best]
    record = json.loads((run / "best_model.json").read_text())
    record.update(
        model=f"{args.name}.zip",
        commands=[(r / "command.txt").read_text().strip() for r in args.runs],
        final_evaluation=finals[best],
        run_folder=str(run),
        training_seeds=results,
    )
    shipped = MODELS / f"{args.name}.zip"
    shutil.copyfile(run / "best_model.zip", shipped)
    norm = load_normalization(run / "best_model.zip")  # in the zip, else the older .pkl
    if norm is not None and embedded_normalization(shipped) is None:
        embed_normalization(shipped, norm)
    write_json(MODELS / f"{args.name}.json", record)
    print(f"shipped {run} (seed {results[best]['seed']}) as training/models/{args.name}.zip")


if __name__ == "__main__":
    main()
