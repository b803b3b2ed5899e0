"""Every shipped model on the held-out seeds of the table that cites it: one JSON, one table.

    python benchmarks/shipped_models.py [--json docs/shipped-models.json] [--workers 2]

Each row is ``vsgym evaluate --model NAME --env ENV --seed SEED --episodes N [--env-kwargs
...]`` (printed), so any row reproduces with its command; the JSON keeps each episode's
success, which ``tests/training/test_shipped_models.py`` replays on the first seeds.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from vsgym.cli import main as vsgym
from vsgym.io import write_json
from vsgym.stats import paired_against

ROOT = Path(__file__).resolve().parents[1]

_TRACK_RULE = json.loads((ROOT / "envs" / "models" / "zoom_track_rules.json").read_text())
_HEURISTIC = _TRACK_RULE["rules"]["heuristic-zoom"]["params"]
TUNED_IBVS = ("IBVS, tuned", ["--controller", "points", "--gain", "20",
                              "--policy-kwargs", "saturation=scale"])  # fmt: skip
CONSTANT_DEPTH = ("the base law with one constant depth", ["--controller", "zero",
                  "--env-kwargs", "base_depth=constant"])  # fmt: skip
TUNED_TRACK_RULE = (
    "heuristic zoom, tuned (24 episodes)",
    ["--controller", "heuristic-zoom", "--policy-kwargs",
     *(f"{k}={tuple(v) if isinstance(v, list) else v!r}" for k, v in _HEURISTIC.items())],
)  # fmt: skip
FAST = "fast detection (raster, blurred)"
RENDERED = "detected on rendered images"

# name, env, observation, first seed, episodes, env kwargs, strongest analytic baseline
ROWS: tuple[tuple[str, str, str, int, int, dict, tuple | None], ...] = (
    ("pinhole-ppo", "vsgym/PinholeServo-v0", "true features", 20000, 100, {}, TUNED_IBVS),
    ("pinhole-ppo", "vsgym/PinholeServo-v0", RENDERED, 20000, 100,
     {"feature_source": "detected"}, TUNED_IBVS),
    ("fisheye-ppo", "vsgym/FisheyeServo-v0", "true features", 20000, 100, {}, TUNED_IBVS),
    ("zoom-ppo", "vsgym/ZoomServo-v0", "true features", 20000, 100, {}, TUNED_IBVS),
    ("hard-ppo", "vsgym/PinholeServoHard-v0", "true features", 20000, 100, {}, TUNED_IBVS),
    ("residual-points-ppo", "vsgym/ResidualServoErrorGain-v0", "true features", 7000, 200, {},
     CONSTANT_DEPTH),
    ("rl-ppo", "vsgym/ResidualServoNoBase-v0", "true features", 7000, 200, {},
     ("the residual base with one constant depth", ["--controller", "zero", "--env-kwargs",
      "base=points", "base_depth=constant", "residual_scale=0.5"])),
    ("residual-malis7-broyden-ppo", "vsgym/ResidualServoMalis7Broyden-v0", "true features",
     20000, 100, {}, ("its base, the Broyden law, alone", ["--controller", "zero"])),
    ("zoom-agent", "vsgym/ZoomControl-v0", RENDERED, 20000, 200, {},
     ("margin rule", ["--controller", "margin-zoom"])),
    ("zoom-track-ppo", "vsgym/ZoomTrack-v0", FAST, 20000, 200, {}, TUNED_TRACK_RULE),
    ("zoom-track-sac", "vsgym/ZoomTrack-v0", FAST, 20000, 200, {}, TUNED_TRACK_RULE),
    ("zoom-track-residual-ppo", "vsgym/ZoomTrackResidual-v0", FAST, 20000, 200, {},
     ("its base, the tuned heuristic, alone", ["--controller", "zero"])),
)  # fmt: skip


def command(name: str, env: str, seed: int, episodes: int, kwargs: dict) -> list[str]:
    """The ``vsgym evaluate`` arguments of a row."""
    argv = ["evaluate", "--model", name, "--env", env, "--seed", str(seed),
            "--episodes", str(episodes)]  # fmt: skip
    if kwargs:
        argv += ["--env-kwargs", *(f"{k}={v}" for k, v in kwargs.items())]
    return argv


def _evaluate(argv: list[str], workers: int, tmp: Path) -> dict:
    out = tmp / "evaluate.json"
    assert vsgym([*argv, "--workers", str(workers), "--json", str(out)]) == 0
    return json.loads(out.read_text())


def _merge_kwargs(argv: list[str], kwargs: dict) -> list[str]:
    """``argv`` with ``kwargs`` added to its ``--env-kwargs`` (one such option)."""
    words = [f"{k}={v}" for k, v in kwargs.items()]
    if "--env-kwargs" not in argv:
        return argv + (["--env-kwargs", *words] if words else [])
    i = argv.index("--env-kwargs") + 1
    return argv[:i] + words + argv[i:]


def _study_rows(path: Path, study: dict, name: str, seed: int, episodes: int) -> dict | None:
    """A shipped model's row and its baseline from a study that ran its run's best model.

    The study's reference rule is the baseline (the study pairs every row with it); the
    model is found by its record's ``run_folder``. None where the study did not run it on
    these seeds.
    """
    from vsgym.training.agents import model_path

    if study["seeds"] != [seed, seed + episodes - 1]:
        return None
    record = json.loads(model_path(name).with_suffix(".json").read_text())
    run = Path(record.get("run_folder", "")) / "best_model.zip"
    row = next((r for r in study["rows"] if r.get("model") and Path(r["model"]) == run), None)
    if row is None:
        return None
    ref_label = row["vs_reference"]["reference"]
    ref = next(r for r in study["rows"] if r["label"] == ref_label)
    v = row["vs_reference"]

    def entry(r: dict) -> dict:
        t = r["final_translation_error_mm"]["median"]
        return {"success_rate": r["success_rate"], "success_rate_ci95": r["success_rate_ci95"],
                "median_steps_to_converge": None, "median_final_translation_mm": t}  # fmt: skip

    return {
        **entry(row), "episode_success": row["successes"], "study": str(path),
        "baseline": {"label": f"{ref_label.replace(' (tuned)', '')}, tuned "
                              f"({ref['cost']['value']} episodes)", **entry(ref),
                     "baseline_only": v["reference_only"], "model_only": v["this_only"],
                     "mcnemar_p": v["mcnemar_p"]},
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, default=ROOT / "docs" / "shipped-models.json")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--only", default=None, help="comma list of model names to run; others keep their rows"
    )
    ap.add_argument(
        "--study",
        type=Path,
        default=None,
        help="a vsgym study zoom JSON that ran shipped models' runs on their rows' seeds: "
        "their episodes and its reference rule are taken from it instead of run again",
    )
    args = ap.parse_args()
    only = None if args.only is None else set(args.only.split(","))
    old = json.loads(args.json.read_text()) if args.json.is_file() else {"rows": []}
    study = None if args.study is None else json.loads(args.study.read_text())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, env, observation, seed, episodes, kwargs, baseline in ROWS:
            argv = command(name, env, seed, episodes, kwargs)
            kept = [r for r in old["rows"] if r["command"] == "vsgym " + " ".join(argv)]
            if only is not None and name not in only:  # its earlier row, if it has one
                rows.extend(kept[:1])
                continue
            from_study = (
                None if study is None else _study_rows(args.study, study, name, seed, episodes)
            )
            if from_study is not None:
                rows.append({"model": name, "env": env, "observation": observation,
                             "command": "vsgym " + " ".join(argv), "seed": seed,
                             "env_kwargs": kwargs, **from_study})  # fmt: skip
                print(f"{name}: from {args.study}")
                continue
            doc = _evaluate(argv, args.workers, Path(tmp))
            if _zoom(env):  # judged at the horizon: every episode runs all its steps
                doc["steps_to_converge"] = None
            row = {
                "model": name, "env": env, "observation": observation,
                "command": "vsgym " + " ".join(argv), "seed": seed, "env_kwargs": kwargs,
                "success_rate": doc["success_rate"],
                "success_rate_ci95": doc["success_rate_ci95"],
                "median_steps_to_converge": (doc["steps_to_converge"] or {}).get("median"),
                "median_final_translation_mm": 1e3 * doc["final_translation_error_m"]["median"],
                "episode_success": doc["episode_success"],
            }  # fmt: skip
            if baseline is not None:
                label, extra = baseline
                base_argv = _merge_kwargs(
                    ["evaluate", "--env", env, "--seed", str(seed), "--episodes", str(episodes),
                     *extra], kwargs)  # fmt: skip
                base = _evaluate(base_argv, args.workers, Path(tmp))
                if _zoom(env):
                    base["steps_to_converge"] = None
                pair = {"label": name, "successes": doc["episode_success"]}
                paired_against([pair], {"label": label, "successes": base["episode_success"]})
                row["baseline"] = {
                    "label": label, "command": "vsgym " + " ".join(base_argv),
                    "success_rate": base["success_rate"],
                    "success_rate_ci95": base["success_rate_ci95"],
                    "median_steps_to_converge": (base["steps_to_converge"] or {}).get("median"),
                    "baseline_only": pair["vs_reference"]["reference_only"],
                    "model_only": pair["vs_reference"]["this_only"],
                    "mcnemar_p": pair["vs_reference"]["mcnemar_p"],
                }  # fmt: skip
            rows.append(row)
            print(f"{name} on {env} ({observation}): {100 * row['success_rate']:.1f} %")
    write_json(args.json, {"rows": rows})
    print(markdown(rows))


def _zoom(env_id: str) -> bool:
    """A zoom-control id (success judged at the horizon: no steps to converge)."""
    import gymnasium as gym

    import vsgym.envs  # noqa: F401

    return "zoom_control" in gym.spec(env_id).entry_point or "zoom_residual" in (
        gym.spec(env_id).entry_point
    )


def _steps(value: float | None) -> str:
    return "-" if value is None else f"{value:g}"


def _pct(rate: float, ci: list[float]) -> str:
    return f"{100 * rate:.1f} % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def markdown(rows: list[dict]) -> str:
    """The README's table of the rows."""
    lines = [
        "| model | env | observation | held-out seeds | success (95 % CI) | steps, median "
        "| strongest analytic baseline, same seeds | its success | steps | baseline only / "
        "model only, p |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        n = len(r["episode_success"])
        seeds = f"{r['seed']}-{r['seed'] + n - 1}"
        cells = [f"`{r['model']}`", f"`{r['env']}`", r["observation"], seeds,
                 _pct(r["success_rate"], r["success_rate_ci95"]),
                 _steps(r["median_steps_to_converge"])]  # fmt: skip
        b = r.get("baseline")
        if b is None:
            cells += ["", "", "", ""]
        else:
            paired = f"{b['baseline_only']} / {b['model_only']}, p = {b['mcnemar_p']:.2g}"
            cells += [b["label"], _pct(b["success_rate"], b["success_rate_ci95"]),
                      _steps(b["median_steps_to_converge"]), paired]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
