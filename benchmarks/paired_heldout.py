"""Residual models against their base on the same held-out seeds: success, McNemar, steps.

Runs the base alone (the zero correction) and each model (``best_model.zip`` of a run
folder, or a zip) on the test seeds 20000-20099 of the env the models were trained on,
with their record's ``env_kwargs`` (every model must have the same ones), and prints per
model its success rate, the paired McNemar test against the base and the median steps
of its successes. ``--baseline VARIANT`` adds an analytic variant (tuned, e.g.
``points/current/constant@6``: its own gain) run on the same seeds: every model is also
paired with it. ``--recorded FILE[:KEY]`` pairs with the rows of an earlier ``--json``
record instead of models (``KEY``: one entry of a record's ``paired_test``, as in
``docs/residual-*-runs.json``): its env and env_kwargs are used, its base is run again and
must give the recorded episodes (else the record no longer pairs with this code), and its
other rows join as they were recorded. ``--json`` writes the per-episode outcomes
([success, steps, end reason]) beside the summary.

    python benchmarks/paired_heldout.py runs/x/ppo/*_1 runs/x/ppo/*_2 --workers 2 --json p.json
    python benchmarks/paired_heldout.py --recorded docs/residual-tuned-runs.json:malis7-pp40-g8 \
        --baseline points/broyden/constant@12
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vsgym.controllers.variants import parse_variant
from vsgym.envs.evaluation import evaluate_policy, wilson_interval
from vsgym.envs.policies import ModelPolicy, ZeroAction
from vsgym.io import write_json
from vsgym.stats import paired_against
from vsgym.training.train import TEST_SEED, run_model


def model_zip(path: Path) -> Path:
    """The run folder's best model (else its final one), or the zip itself."""
    return run_model(path) if path.is_dir() else path


def record(zip_path: Path) -> dict:
    """The model's record (``best_model.json`` beside ``best_model.zip``)."""
    return json.loads(zip_path.with_suffix(".json").read_text())


def outcomes(result) -> list[list]:
    """[success, steps, end reason] of each episode."""
    return [[bool(e.success), int(e.steps), e.end_reason] for e in result.episodes]


def recorded_rows(spec: str) -> dict:
    """The paired record FILE[:KEY]: the whole file, or its ``paired_test`` entry KEY."""
    path, _, key = spec.partition(":")
    data = json.loads(Path(path).read_text())
    if key:
        tests = data.get("paired_test", {})
        if key not in tests:
            raise ValueError(f"{path} has no paired_test {key!r}; it has {sorted(tests)}")
        data = tests[key]
    if "rows" not in data or not data["rows"] or data["rows"][0]["label"] != "base":
        raise ValueError(f"{spec} is not a paired record (rows, the first the base)")
    return data


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("models", nargs="*", type=Path, help="run folders or model zips")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=TEST_SEED)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument(
        "--baseline",
        action="append",
        default=[],
        metavar="VARIANT",
        help="an analytic variant on the same seeds (FEATURES/INTERACTION/DEPTH[@GAIN]); "
        "repeatable",
    )
    p.add_argument("--recorded", default=None, metavar="FILE[:KEY]",
                   help="pair with the rows of an earlier record (see above)")  # fmt: skip
    args = p.parse_args(argv)
    if not args.models and args.recorded is None:
        p.error("give run folders or model zips, or --recorded")
    baselines = [parse_variant(b) for b in args.baseline]  # a bad name fails before any work
    zips = [model_zip(m) for m in args.models]
    records = [record(z) for z in zips]
    old = recorded_rows(args.recorded) if args.recorded is not None else None
    if old is not None:
        ran = (old["seed"], len(old["rows"][0]["episodes"]))
        if ran != (args.seed, args.episodes):
            raise ValueError(f"{args.recorded} ran {ran[1]} seeds from {ran[0]}, not "
                             f"{args.episodes} from {args.seed}")  # fmt: skip
    first = old if old is not None else {"env": records[0]["env_id"], **records[0]}
    env_id, kwargs = first["env"], first["env_kwargs"]
    for z, r in zip(zips, records):
        if (r["env_id"], r["env_kwargs"]) != (env_id, kwargs):
            raise ValueError(f"{z} was trained on {r['env_id']} {r['env_kwargs']}, not {kwargs}")
    run = dict(seed=args.seed, workers=args.workers)
    refs = [{"label": "base", "policy": ZeroAction(), "env_kwargs": kwargs}]
    refs += [
        {"label": b.name, "policy": ZeroAction(), "env_kwargs": {**kwargs, **b.env_kwargs()}}
        for b in baselines
    ]
    models = [{"label": str(z), "policy": ModelPolicy(z), "env_kwargs": kwargs} for z in zips]
    for row in refs + models:
        result = evaluate_policy(env_id, row.pop("policy"), args.episodes, **run,
                                 env_kwargs=row["env_kwargs"])  # fmt: skip
        row["episodes"] = outcomes(result)
    if old is not None:
        if refs[0]["episodes"] != old["rows"][0]["episodes"]:
            raise ValueError(f"the base no longer gives the episodes of {args.recorded}: "
                             "its rows do not pair with this code")  # fmt: skip
        models += [{"label": f"recorded {r['label']}", "env_kwargs": r.get("env_kwargs", kwargs),
                    "episodes": r["episodes"]} for r in old["rows"][1:]]  # fmt: skip
    for row in refs + models:
        row["successes"] = [e[0] for e in row["episodes"]]
        steps = [e[1] for e in row["episodes"] if e[0]]
        row["success_rate"] = float(np.mean(row["successes"]))
        row["success_rate_ci95"] = list(wilson_interval(sum(row["successes"]), args.episodes))
        row["median_steps"] = float(np.median(steps)) if steps else None
    for i, ref in enumerate(refs):  # every model, and each later baseline, against each
        others = refs[i + 1 :] + models
        paired_against(others, ref)
        for r in others:
            r.setdefault("vs", {})[ref["label"]] = r.pop("vs_reference")
    print(f"{env_id} {kwargs}, seeds {args.seed}-{args.seed + args.episodes - 1}")
    for row in refs + models:
        lo, hi = row["success_rate_ci95"]
        print(f"  {row['label']}: {row['success_rate']:.0%} [{lo:.0%}, {hi:.0%}], median "
              f"steps {row['median_steps']}")  # fmt: skip
        for ref, vs in row.get("vs", {}).items():
            print(f"      vs {ref}: {ref} only {vs['reference_only']}, this only "
                  f"{vs['this_only']}, McNemar p = {vs['mcnemar_p']:.3g}")  # fmt: skip
    rows = refs + models
    if args.json is not None:
        for row in rows:
            del row["successes"]
        write_json(args.json, {"env": env_id, "env_kwargs": kwargs, "seed": args.seed,
                               "note": "per episode: [success, steps, end reason]",
                               "rows": rows})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
