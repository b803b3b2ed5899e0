"""``vsgym study zoom``: fixed zoom, zoom rules and the learned agent compared.

Every policy runs on ``vsgym/ZoomControl-v0`` (rendered images, detected features), or
the id of ``--env`` (``vsgym/ZoomTrack-v0``: a moving target, motion blur, per-episode
target size and distance, the fast detection path), over the same held-out seeds; each
row is also one ``vsgym evaluate`` command.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vsgym.commands._common import output_path
from vsgym.commands._preflight import check_env_policy, check_outputs
from vsgym.parallel import add_backend_args, backend_options

ENV_ID = "vsgym/ZoomControl-v0"
ZOOM_ENV_IDS = ("vsgym/ZoomControl-v0", "vsgym/ZoomTrack-v0")
"""``vsgym.envs.ZOOM_ENV_IDS``, written out (as ``DEFAULT_POLICIES``; a test keeps them equal)."""
TEST_SEED = 20_000
"""First held-out seed: training uses seeds below ``vsgym.training.train.EVAL_SEED``."""
DEFAULT_POLICIES = (
    "fixed-zoom",
    "zoom-to",
    "heuristic-zoom",
    "margin-zoom",
    "tordoff-murray",
    "zoom-agent",
)
"""The study's default rows (every policy that needs no model of yours)."""
POLICIES = DEFAULT_POLICIES + ("residual-zoom",)
"""``vsgym.envs.policies.ZOOM_POLICIES``, written out: importing envs here would load
PyBullet for ``vsgym --help`` (a test keeps the two equal). "residual-zoom" needs
``--residual-model``."""
TUNED_RULES = "zoom_rules.json"
"""The shipped tuned rules (``vsgym study zoom --tune``), in ``vsgym/envs/models/``."""


def shipped_rules() -> Path | None:
    """The shipped tuned rules' path, if the file is there (found without importing envs)."""
    from importlib.util import find_spec

    spec = find_spec("vsgym.envs")  # the package's folder, editable or installed
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(list(spec.submodule_search_locations)[0]) / "models" / TUNED_RULES
    return path if path.is_file() else None


WIDE_BAND = {"size_band": (0.6, 0.7), "zoom_in_margin": 0.1, "gain": 3.0}
"""A ``BorderSizeZoom`` setting that keeps the target large (the shipped band is 0.3-0.5)."""
LEARNED = ("zoom-agent", "residual-zoom")
"""The learned policies: their rows are compared with the best rule, never chosen as it."""


def _focals(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--focals takes numbers like 300,600, got {text!r}"
        ) from None
    if not values or any(v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"--focals must be positive focal lengths, got {text!r}")
    return values


def _models(text: str) -> list[Path]:
    """A model zip or a comma list of them (e.g. one per training seed); shipped names too."""
    from vsgym.training.agents import shipped_agents

    shipped = shipped_agents()
    names = [v.strip() for v in text.split(",") if v.strip()]
    paths = [shipped[n] if n in shipped and not Path(n).is_file() else Path(n) for n in names]
    if not paths:
        raise argparse.ArgumentTypeError(f"give a model zip or a comma list of zips, got {text!r}")
    if len(set(paths)) != len(paths):
        raise argparse.ArgumentTypeError(f"a model is given twice in {text!r}")
    return paths


def learned_labels(kind: str, count: int) -> list[str]:
    """Row labels of ``count`` models of a learned kind: the kind for one, else kind-1, ...

    As ``vsgym study robustness-learned`` names several models of a kind.
    """
    return [kind] if count == 1 else [f"{kind}-{i}" for i in range(1, count + 1)]


def model_groups(
    kind: str, paths: list[Path], env_id: str | None = None
) -> list[tuple[str, str]]:
    """(row label, group) per model of a learned kind; one group per algorithm among them.

    Models of one algorithm are one group, the kind (its mean ± std over training seeds);
    models of several algorithms are grouped by it, e.g. zoom-agent-ppo-1, zoom-agent-sac.
    A model whose record names another env than ``env_id`` (the shipped static-target agent
    in a ZoomTrack study) is a group of its own, named after it: zoom-agent-ppo@ZoomControlFast.
    """
    import json

    from vsgym.training.algorithms import algorithm_of_model

    def trained_on(m: Path) -> str | None:
        record = m.with_suffix(".json")
        if env_id is None or not record.is_file():
            return None
        other = json.loads(record.read_text(encoding="utf-8")).get("env_id")
        if other in (None, env_id) or other.startswith(f"{env_id[:-3]}"):  # an id's variants
            return None
        return other.split("/")[-1].rsplit("-v", 1)[0]

    algos = [algorithm_of_model(m) for m in paths]
    homes = [trained_on(m) for m in paths]
    own = [a for a, h in zip(algos, homes) if h is None]
    groups = [
        (kind if len(set(own)) <= 1 and len(own) == len(algos) else f"{kind}-{a}")
        + ("" if h is None else f"@{h}")
        for a, h in zip(algos, homes)
    ]
    labels = {g: iter(learned_labels(g, groups.count(g))) for g in dict.fromkeys(groups)}
    return [(next(labels[g]), g) for g in groups]


def _median_trace(traces: list) -> list[float]:
    """The median over episodes at each step; an episode that ended early keeps its last value."""
    import numpy as np

    n = max(len(t) for t in traces)
    padded = [np.concatenate([t, np.full(n - len(t), t[-1])]) for t in traces]
    return [float(v) for v in np.median(padded, axis=0)]


def _cost_text(cost: dict) -> str:
    """A row's cost for the printed table: ``500 ep``, ``100000 steps`` or ``?``."""
    if cost["value"] is None:
        return "?"
    return f"{cost['value']} {'ep' if cost['unit'] == 'episodes' else 'steps'}"


def _learned_summary(rows: list[dict], group: str) -> dict | None:
    """Mean ± population std over the models of one learned group (None: under two models)."""
    from vsgym.stats import spread

    mine = [r for r in rows if r.get("group") == group]
    if len(mine) < 2:
        return None
    return {
        "labels": [r["label"] for r in mine],
        "models": [r["model"] for r in mine],
        "std": "population (ddof=0)",
        "success_rate": spread(r["success_rate"] for r in mine),
        "median_final_translation_error_mm": spread(
            r["final_translation_error_mm"]["median"] for r in mine
        ),
        "median_final_rotation_error_deg": spread(
            r["final_rotation_error_deg"]["median"] for r in mine
        ),
        "mcnemar_p": [
            r["vs_reference"]["mcnemar_p"] if "vs_reference" in r else None for r in mine
        ],  # fmt: skip
        "cost": [r["cost"] for r in mine],
    }


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``zoom`` study."""
    p = sub.add_parser(
        "zoom",
        help="fixed zoom vs zoom rules vs the learned zoom agent",
        description=f"Evaluate fixed zoom at several focal lengths (started there, or zoomed "
        f"to from the widest focal), the heuristic zoom law (shipped and wide-band "
        f"settings), the margin rule, Tordoff & Murray's reactive zoom and the learned zoom "
        f"agent on {ENV_ID} (rendered "
        f"images) over the same held-out seeds: "
        "success rate (95 % Wilson interval), median final translation and rotation error "
        "(95 % bootstrap interval), mean detection error, steps to reach the tolerance, the "
        "cost (episodes used to tune or train); every row paired with the best rule on the "
        "same seeds: exact McNemar on success, paired bootstrap of the difference of median "
        "final errors. Several models of a learned kind (--model a.zip,b.zip,c.zip: e.g. "
        "three training seeds) are zoom-agent-1, zoom-agent-2, ... with a summary of their "
        "mean ± std. Needs the [envs,train] extras.",
    )
    p.add_argument(
        "--env",
        choices=ZOOM_ENV_IDS,
        default=ENV_ID,
        help=f"the zoom env (default {ENV_ID}; the tuned rules shipped are for it)",
    )
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=TEST_SEED, help="first episode seed")
    p.add_argument(
        "--focals", type=_focals, default=[300.0, 450.0, 600.0, 900.0], help="fixed-zoom focals"
    )
    p.add_argument(
        "--zoom-to",
        type=_focals,
        default=[1200.0],
        help="zoom-to focals: start at the widest focal, zoom there, hold",
    )
    p.add_argument(
        "--model",
        type=_models,
        default=None,
        help="agent zip or shipped model name (zoom-agent, ...), or a comma list of them "
        "(e.g. one per training seed: zoom-agent-1, zoom-agent-2, ... with their mean ± "
        "std; models of several algorithms are grouped by it: zoom-agent-ppo-1, "
        "zoom-agent-sac, ...; one trained on another env is a row of its own, e.g. "
        "zoom-agent-ppo@ZoomControlFast; default: the shipped agent)",
    )
    p.add_argument(
        "--policies",
        default=",".join(DEFAULT_POLICIES),
        help="comma-separated subset of " + ",".join(POLICIES) + " (default: all but "
        "residual-zoom, which --residual-model adds)",
    )
    p.add_argument(
        "--residual-model",
        type=_models,
        default=None,
        help="a model zip trained on a residual zoom env (vsgym/ZoomTrackResidual-v0), or a "
        "comma list of them (residual-zoom-1, ...): the residual-zoom row, its rule and "
        "scale read from the model's record; it runs on --env itself, on the same seeds",
    )
    p.add_argument("--json", type=output_path, default=None)
    p.add_argument("--out", type=output_path, default=None, help="folder for zoom.png")
    tune = p.add_argument_group(
        "tuning",
        "--tune searches the rules' parameters on training seeds (fast detection path, as "
        "the agent trains) and writes them to --json instead of running the study; the "
        "study adds a tuned row per rule of --tuned",
    )
    tune.add_argument("--tune", action="store_true", help="tune the rules of --policies")
    tune.add_argument("--candidates", type=int, default=25, help="parameter sets per rule")
    tune.add_argument("--tune-episodes", type=int, default=20, help="episodes per candidate")
    tune.add_argument("--tune-seed", type=int, default=0, help="first training seed")
    tune.add_argument(
        "--tuned",
        type=Path,
        default=None,
        help=f"tuned rules (a --tune JSON; default: the shipped {TUNED_RULES} if present)",
    )
    tune.add_argument(
        "--tuned-only",
        action="store_true",
        help="run only the tuned row of each tuned rule (and the untunable policies)",
    )
    add_backend_args(p)
    p.set_defaults(func=run)


def _tune(args: argparse.Namespace, names: list[str]) -> int:
    """Tune every tunable rule of ``names``; write their parameters to ``--json``."""
    import sys
    import time

    from vsgym.envs.tuning import SEARCH_SPACES, tune_rule
    from vsgym.io import write_json
    from vsgym.parallel import run_tasks

    rules = [n for n in names if n in SEARCH_SPACES]
    if not rules:
        raise ValueError(f"--tune needs a rule among {', '.join(SEARCH_SPACES)} in --policies")
    if args.json is None:
        raise ValueError("--tune writes the tuned parameters to --json: give a path")
    doc: dict = {"command": "vsgym " + " ".join(sys.argv[1:]), "env": args.env, "rules": {}}
    t0 = time.perf_counter()
    for name in rules:
        result = tune_rule(
            name,
            env_id=args.env,
            candidates=args.candidates,
            episodes=args.tune_episodes,
            seed=args.tune_seed,
            runner=lambda fn, tasks, name=name: run_tasks(
                fn, tasks, desc=f"tune {name}", **backend_options(args)
            ),
        )
        doc["rules"][name] = result
        best = result["best"]
        print(
            f"{name:>16}: best of {args.candidates} on {result['budget_episodes']} training "
            f"episodes: success {100 * best['success_rate']:.0f} %, "
            f"{best['median_translation_error_mm']:.2f} mm; {result['params']}"
        )
    doc["wall_time_s"] = time.perf_counter() - t0
    print(f"json: {write_json(args.json, doc)}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Evaluate every policy, print the table, write the JSON and the figure."""
    import json

    import numpy as np

    from vsgym.envs.evaluation import evaluate_policy
    from vsgym.envs.policies import make_policy
    from vsgym.io import save_figure, write_json
    from vsgym.stats import paired_against, summarize_evaluation

    check_outputs(args, "zoom.png")  # before any work: a bad path fails now
    if args.episodes <= 0:
        raise ValueError(f"--episodes must be > 0, got {args.episodes}")
    names = [n.strip() for n in args.policies.split(",") if n.strip()]
    bad = [n for n in names if n not in POLICIES]
    if bad or not names:
        raise ValueError(f"--policies must be among {', '.join(POLICIES)}; got {bad or names}")
    if args.residual_model is not None and "residual-zoom" not in names:
        names.append("residual-zoom")
    if "residual-zoom" in names and args.residual_model is None:
        raise ValueError("residual-zoom needs --residual-model PATH (a residual zoom model zip)")
    if args.tune:
        return _tune(args, names)
    env_id = args.env
    # the shipped tuned rules were tuned on vsgym/ZoomControl-v0 only
    tuned_path = args.tuned or (shipped_rules() if env_id == ENV_ID else None)
    tuned = {}
    if tuned_path:
        try:
            tuned_doc = json.loads(Path(tuned_path).read_text(encoding="utf-8"))
            tuned = tuned_doc["rules"]
            if tuned_doc.get("env", ENV_ID) != env_id:
                raise ValueError(f"tuned on {tuned_doc.get('env')}, not on {env_id}")
            for name, rule in tuned.items():
                make_policy(name, env_id, policy_kwargs=rule["params"])  # fails before work
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(
                f"--tuned {tuned_path}: not a `vsgym study zoom --tune` file ({exc})"
            ) from None
    from vsgym.envs.policies import ZOOM_AGENT_MODEL
    from vsgym.training.train import training_cost

    models = {  # per learned kind in --policies, its models
        kind: list(given or ([ZOOM_AGENT_MODEL] if kind == "zoom-agent" else []))
        for kind, given in (("zoom-agent", args.model), ("residual-zoom", args.residual_model))
        if kind in names
    }
    # label, policy, env kwargs, policy kwargs, model, cost
    cases: list[tuple[str, str, dict, dict, Path | None, dict]] = []
    free = {"what": "none", "value": 0, "unit": "episodes", "source": None}
    groups: dict[str, str] = {}  # learned row label -> its group (kind, or kind-algorithm)
    for name in names:
        if name in tuned:
            cost = {"what": "tuning", "value": int(tuned[name]["budget_episodes"]),
                    "unit": "episodes", "source": str(tuned_path)}  # fmt: skip
            cases.append((f"{name} (tuned)", name, {}, tuned[name]["params"], None, cost))
            if args.tuned_only:
                continue
        if name == "fixed-zoom":
            cases += [
                (f"fixed f={f:g}", name, {"initial_focal": f}, {}, None, free) for f in args.focals
            ]
        elif name == "zoom-to":
            cases += [
                (f"zoom to f={f:g}", name, {}, {"focal": f}, None, free) for f in args.zoom_to
            ]
        elif name == "heuristic-zoom":
            cases += [
                (name, name, {}, {}, None, free),
                ("heuristic, band 0.6-0.7", name, {}, WIDE_BAND, None, free),
            ]
        elif name in models:
            for (label, group), m in zip(model_groups(name, models[name], env_id), models[name]):
                groups[label] = group
                cases.append((label, name, {}, {}, m, training_cost(m)))
        else:
            cases.append((name, name, {}, {}, None, free))
    if args.tuned_only and not tuned:
        raise ValueError("--tuned-only needs tuned rules (--tuned FILE)")
    from vsgym.envs.servo_env import env_parts

    for name, paths in models.items():  # each model loads and fits the env before any episode
        for m in paths:
            check_env_policy(env_id, {}, make_policy(name, env_id, model=m))
    _, task = env_parts(env_id)  # the task's tolerances, no PyBullet client
    tolerance = (task.success_translation, float(np.rad2deg(task.success_rotation)))
    rows, focal_traces, margin_traces = [], {}, {}
    rng = np.random.default_rng(0)  # bootstrap resampling only
    for label, name, kwargs, policy_kwargs, model, cost in cases:
        policy = make_policy(name, env_id, model=model, policy_kwargs=policy_kwargs)
        result = evaluate_policy(
            env_id,
            policy,
            args.episodes,
            seed=args.seed,
            env_kwargs=kwargs,
            progress=True,
            **backend_options(args),
        )
        row = summarize_evaluation(result, tolerance, rng)
        row["label"] = label
        row["policy"] = name
        row["policy_kwargs"] = policy_kwargs
        row["model"] = None if model is None else str(model)
        if label in groups:
            row["group"] = groups[label]
        row["cost"] = cost
        rows.append(row)
        focal_traces[label] = _median_trace([e.focal for e in result.episodes])
        row["median_focal_px"] = focal_traces[label]  # per step, the figure's trace
        margin_traces[label] = _median_trace([e.margin for e in result.episodes])
        row["median_border_margin"] = margin_traces[label]  # per step, the figure's trace
        ci = row["success_rate_ci95"]
        print(
            f"{label:>24}: success {100 * row['success_rate']:5.1f} % "
            f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]  final "
            f"{row['final_translation_error_mm']['median']:.2f} mm "
            f"{row['final_rotation_error_deg']['median']:.3f} deg (median)  detection "
            f"{row['detection_error_px'] or float('nan'):.3f} px  final f "
            f"{row['final_focal_px']['median']:.0f} px  cost {_cost_text(cost)}"
        )
    rules = [r for r in rows if r["policy"] not in LEARNED]
    tuning = {n: tuned[n]["budget_episodes"] for n in tuned if n in names}
    if rules:  # every row against the best rule, on the same seeds
        best = max(rules, key=lambda r: r["success_rate"])
        paired_against(rows, best, np.random.default_rng(1))
        print(
            f"paired against the best rule ({best['label']}): exact McNemar on success; "
            "median final error minus the rule's, paired bootstrap 95 % CI:"
        )
        for row in rows:
            v = row["vs_reference"]
            dt_, dr = (v["final_translation_error_mm_difference"],
                       v["final_rotation_error_deg_difference"])  # fmt: skip
            print(
                f"{row['label']:>24}: rule only {v['reference_only']:3d}, this only "
                f"{v['this_only']:3d}, p = {v['mcnemar_p']:.2g}; "
                f"{dt_['estimate']:+.2f} mm [{dt_['ci95'][0]:+.2f}, {dt_['ci95'][1]:+.2f}], "
                f"{dr['estimate']:+.3f} deg [{dr['ci95'][0]:+.3f}, {dr['ci95'][1]:+.3f}]"
            )
    summaries = {
        g: m for g in dict.fromkeys(groups.values()) if (m := _learned_summary(rows, g)) is not None
    }
    for kind, m in summaries.items():
        sr, t, r = (m["success_rate"], m["median_final_translation_error_mm"],
                    m["median_final_rotation_error_deg"])  # fmt: skip
        ps = ", ".join("-" if p is None else f"{p:.2g}" for p in m["mcnemar_p"])
        head = f"{kind} ({len(m['labels'])} models)"
        print(
            f"{head:>24}: success "
            f"{100 * sr['mean']:.1f} ± {100 * sr['std']:.1f} %  final {t['mean']:.2f} ± "
            f"{t['std']:.2f} mm {r['mean']:.3f} ± {r['std']:.3f} deg (mean ± population std "
            f"of the medians)  McNemar p {ps}"
        )
    doc = {
        "env": env_id,
        "tuned_rules": None if tuned_path is None else str(tuned_path),
        "residual_model": None
        if args.residual_model is None
        else ",".join(str(m) for m in args.residual_model),
        "models": {kind: [str(m) for m in paths] for kind, paths in models.items()},
        "learned_summary": summaries,
        "tuning_budget_episodes": tuning,
        "episodes": args.episodes,
        "seeds": [args.seed, args.seed + args.episodes - 1],
        "tolerance": {"translation_m": tolerance[0], "rotation_deg": tolerance[1]},
        "rows": rows,
    }
    if args.json is not None:
        print(f"json: {write_json(args.json, doc)}")
    if args.out is not None:
        from vsgym.plotting import plot_zoom_comparison

        fig = plot_zoom_comparison(
            rows, focal_traces, dt=1.0 / 30.0, tolerance=tolerance, margin_traces=margin_traces
        )
        print(f"figure: {save_figure(fig, Path(args.out) / 'zoom.png', dpi=110)}")
    return 0
