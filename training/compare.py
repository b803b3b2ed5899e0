"""Learned policies against the analytic robustness domain, cell by cell in PyBullet.

For every cell of a grid over two parameter-error axes (the axes of
``vsgym.controllers.robustness``: ``focal``, ``pp``, ``depth``, ``depthdist``, ``xi``)
each policy runs the same seeded episodes of ``vsgym/ResidualServo-v0`` with the cell's
errors fixed (``reset(options={"errors": ...})``), and the success rate is recorded:

- "analytic": the base controller alone (the residual env with a zero action);
- "residual": a residual model (base + learned correction);
- "rl": a pure RL model (the same env with ``base="none"``).

Several models of a learned kind (e.g. one per training seed) are "residual-1",
"residual-2", ... (``load_policy_specs``); the region table sums them up per kind, mean
± std over the models (``region_table``'s ``seeds``).

Against the strongest analytic baseline, not one chosen after the fact
(``vsgym.controllers.variants``: every feature set x L_hat x depth model):

- "best-analytic": the one variant with the highest success rate on *training*
  conditions (``select_best_variant``: seeds below ``EVAL_SEED``, errors drawn from the
  env's own distribution; ties broken by the median steps of the successful episodes),
  then run on the map like any policy;
- "envelope": the per-cell oracle envelope over the variants (``oracle_envelope``: the
  best success of any variant in each cell), an upper bound no single controller reaches.

The axes mean exactly what they mean in the robustness module, so its regions (eig(Q)
stable, Bauer-Fike certified) overlay the success maps: ``depthdist`` errors are
Z_hat_i = Z_i (1 + e d_i) along the direction d of ``robustness_map`` (the worst one
at the critical error of the base controller, with the env's true camera and target).

The work is a list of ``CellTask`` (one per policy and cell, each with its seeds) run by
the top-level function ``run_cell``, so that any task runner can spread it over
processes: ``run_tasks`` runs them in a plain loop.

(Over 500 lines: the policy specs, the cell and training tasks, the choice of the best
variant, the envelope and the region table are one study on shared spec and task types.)
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from vsgym._checks import positive_int
from vsgym.training.algorithms import ALGOS, get_algorithm

__all__ = [
    "POLICIES",
    "SHIPPED_MODELS",
    "PolicySpec",
    "CellTask",
    "run_cell",
    "run_tasks",
    "shipped_model",
    "load_policy_spec",
    "load_policy_specs",
    "cell_errors",
    "make_tasks",
    "region_table",
    "variant_spec",
    "training_tasks",
    "select_best_variant",
    "select_best_analytic",
    "oracle_envelope",
    "learned_robustness_map",
]

POLICIES: tuple[str, ...] = ("analytic", "residual", "rl")
"""Policy kinds of the comparison."""

LEARNED: tuple[str, ...] = ("residual", "rl")
"""The learned kinds, compared against every analytic reference."""

MODELS_DIR = Path(__file__).parent / "models"
SHIPPED_MODELS: dict[str, str] = {
    "residual": "residual-points-ppo",
    "rl": "rl-ppo",
}
"""Shipped models (``training/models/<name>.zip`` with its ``<name>.json``) by kind."""


@dataclass(frozen=True)
class PolicySpec:
    """One policy of the comparison: its kind, model file (None: analytic) and env kwargs.

    ``name`` tells apart policies of one kind (the analytic variants: their names);
    ``label``, the key of its results, is the name or else the kind.
    """

    kind: str
    model: str | None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    algo: str = "ppo"
    name: str | None = None

    @property
    def label(self) -> str:
        """The key of the policy's results."""
        return self.kind if self.name is None else self.name


@dataclass(frozen=True)
class CellTask:
    """The episodes of one policy in one cell: everything ``run_cell`` needs, picklable.

    Attributes:
        policy: the policy.
        env_id: the residual env id.
        iy, ix: the cell's row (y axis) and column (x axis); -1, -1 for training
            conditions (``training_tasks``).
        errors: the cell's fixed errors, in ``ServoEnv.reset``'s ``options["errors"]``;
            None: every error drawn by the env (its own distribution).
        seeds: the episodes' seeds (the same in every cell and for every policy).
    """

    policy: PolicySpec
    env_id: str
    iy: int
    ix: int
    errors: dict[str, Any] | None
    seeds: tuple[int, ...]

    @property
    def seed(self) -> int:
        """The first episode's seed (``vsgym.parallel`` reports a failed task with it)."""
        return self.seeds[0]

    @property
    def label(self) -> str:
        """The task in a failure report."""
        return f"{self.policy.label}, cell ({self.iy}, {self.ix})"


def shipped_model(kind: str) -> Path:
    """The path of the shipped model of a kind ("residual" or "rl")."""
    if kind not in SHIPPED_MODELS:
        raise ValueError(f"shipped models are {', '.join(SHIPPED_MODELS)}; got {kind!r}")
    return MODELS_DIR / f"{SHIPPED_MODELS[kind]}.zip"


def _id_kwargs(env_id: str | None, path: Path) -> dict[str, Any]:
    """The arguments a residual env id registers on top of ``vsgym/ResidualServo-v0``.

    A model trained on a variant id (``vsgym.envs.MODEL_ENV_IDS``) runs in the comparison
    on ``vsgym/ResidualServo-v0`` with those arguments: the same env.
    """
    from vsgym.envs import RESIDUAL_ENV_ID

    kwargs = residual_id_kwargs(env_id)
    if kwargs is None:
        raise ValueError(
            f"the model {str(path)!r} was trained on {env_id!r}, not on {RESIDUAL_ENV_ID} "
            "or a variant of it: the comparison runs residual-env policies only"
        )
    return kwargs


def residual_id_kwargs(env_id: str | None) -> dict[str, Any] | None:
    """What a residual variant id registers on top of ``vsgym/ResidualServo-v0``.

    {} for that id itself (or None), None for an id that is not a residual env (an
    unknown id included): e.g. ``vsgym/ResidualServoTahri6-v0`` is the residual env with
    its target, depth draws and varying true system.
    """
    from gymnasium.envs.registration import registry

    from vsgym.envs import RESIDUAL_ENV_ID

    if env_id is None or env_id == RESIDUAL_ENV_ID:
        return {}
    spec, base = registry.get(env_id), registry[RESIDUAL_ENV_ID]
    if spec is None or spec.entry_point != base.entry_point:
        return None
    missing = object()
    return {k: v for k, v in spec.kwargs.items() if base.kwargs.get(k, missing) != v}


def training_box(axes: Sequence[Any], env_kwargs: dict[str, Any]) -> dict[str, Any] | None:
    """The box of errors the residual env of ``env_kwargs`` draws, on two study axes.

    ``{"x": [-r_x, r_x], "y": [-r_y, r_y]}`` with r the half-ranges of the env's nominal
    errors (``ErrorRanges.half_range``; ``error_scale`` left out: training's own box),
    or None where an axis is not one the env draws (k1).
    """
    from vsgym.envs.residual_env import ResidualServoEnv

    kwargs = {k: v for k, v in env_kwargs.items() if k != "error_scale"}
    ranges, _ = ResidualServoEnv.error_box(**kwargs)
    try:
        half = [ranges.half_range(axis.name) for axis in axes]
    except ValueError:
        return None
    return {"x": [-half[0], half[0]], "y": [-half[1], half[1]]}


def load_policy_spec(kind: str, model: str | Path | None = None) -> PolicySpec:
    """A ``PolicySpec`` of a kind, its env kwargs read next to the model.

    The env of a model comes from ``<model>.json`` (the records of the shipped models and
    of ``vsgym train`` runs: ``env_id``, ``env_kwargs``, ``algo``) or, for a model inside
    a ``vsgym train`` run folder without records, from the run's ``args.yml`` (env id,
    algorithm) and ``config.yml`` (``env_kwargs``). A variant id's own arguments
    (``_id_kwargs``) come first, then the recorded ``env_kwargs``. "analytic" has no model.
    """
    if kind not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)}; got {kind!r}")
    if kind == "analytic":
        return PolicySpec("analytic", None, {})
    path = Path(model) if model is not None else shipped_model(kind)
    if not path.is_file():
        raise ValueError(f"the {kind} model {str(path)!r} does not exist")
    record = path.with_suffix(".json")
    if record.is_file():
        meta = json.loads(record.read_text(encoding="utf-8"))
        kwargs = {**_id_kwargs(meta.get("env_id"), path), **meta["env_kwargs"]}
        return PolicySpec(kind, str(path), kwargs, meta.get("algo", "ppo"))
    config = path.parent / "config.yml"
    if config.is_file():
        import yaml

        meta = yaml.safe_load(config.read_text(encoding="utf-8"))
        args = path.parent / "args.yml"
        args = yaml.safe_load(args.read_text(encoding="utf-8")) if args.is_file() else {}
        algo = args.get("algo", path.parent.parent.name)
        if not isinstance(algo, str) or algo.lower() not in ALGOS:
            raise ValueError(
                f"the algorithm of {str(path)!r} must be one of {', '.join(ALGOS)}, got {algo!r}"
            )
        algo = algo.lower()
        kwargs = {**_id_kwargs(args.get("env"), path), **(meta.get("env_kwargs") or {})}
        return PolicySpec(kind, str(path), kwargs, algo)
    raise ValueError(f"no {record.name} nor config.yml next to {str(path)!r}: env unknown")


_UNSET = object()  # an argument that one of two envs does not set


def load_policy_specs(kind: str, models: Sequence[str | Path | None]) -> list[PolicySpec]:
    """The ``PolicySpec`` of each model of one learned kind, e.g. one per training seed.

    One model keeps the plain label (the kind: "residual" or "rl"); several are named
    ``<kind>-1``, ``<kind>-2``, ... in the given order. All models of a kind must run in
    the same env (the same ``env_kwargs`` after ``load_policy_spec``): the study compares
    them cell by cell on the same episodes.

    Raises:
        ValueError: no model, the same model twice, or two models whose env differs
            (naming both and the arguments that differ).
    """
    if kind not in LEARNED:
        raise ValueError(f"several models are for the learned kinds {', '.join(LEARNED)}; "
                         f"got {kind!r}")  # fmt: skip
    models = list(models)
    if not models:
        raise ValueError(f"at least one {kind} model is needed")
    specs = [load_policy_spec(kind, m) for m in models]
    paths = [s.model for s in specs]
    if len(set(paths)) != len(paths):
        twice = next(p for p in paths if paths.count(p) > 1)
        raise ValueError(f"the {kind} model {twice!r} is given twice")
    first = specs[0]
    for spec in specs[1:]:
        if spec.env_kwargs != first.env_kwargs:
            keys = sorted(set(first.env_kwargs) | set(spec.env_kwargs))
            diff = ", ".join(
                f"{k}: {first.env_kwargs.get(k, '(unset)')!r} vs "
                f"{spec.env_kwargs.get(k, '(unset)')!r}"
                for k in keys
                if first.env_kwargs.get(k, _UNSET) != spec.env_kwargs.get(k, _UNSET)
            )
            raise ValueError(
                f"the {kind} models {first.model!r} and {spec.model!r} run in different envs "
                f"({diff}): all models of a kind must share the env"
            )
    if len(specs) == 1:
        return specs
    return [replace(s, name=f"{kind}-{i}") for i, s in enumerate(specs, start=1)]


def cell_errors(
    names: tuple[str, str], values: tuple[float, float], direction: np.ndarray | None
) -> dict[str, Any]:
    """The env's fixed errors of a cell, with the robustness module's axis conventions.

    The cell's ``ModelError`` (``robustness.axis_errors``) as ``reset``'s
    ``options["errors"]``: the errors of the two axes, the others drawn by the env.
    """
    from vsgym.controllers.robustness import axis_errors

    return axis_errors(dict(zip(names, (float(v) for v in values))), direction).to_dict()


# one env and one model per process, reused by the tasks that run there
_CACHE: dict[str, Any] = {}


def _env(env_id: str, env_kwargs: dict[str, Any]):
    key = json.dumps([env_id, env_kwargs], sort_keys=True)
    if _CACHE.get("env_key") != key:
        if "env" in _CACHE:
            _CACHE["env"].close()
        from vsgym.training.train import make_env

        _CACHE["env"], _CACHE["env_key"] = make_env(env_id, **env_kwargs), key
    return _CACHE["env"]


def _model(spec: PolicySpec):
    if _CACHE.get("model_key") != spec.model:
        cls = get_algorithm(spec.algo).sb3_class()
        _CACHE["model"], _CACHE["model_key"] = cls.load(spec.model, device="cpu"), spec.model
    return _CACHE["model"]


def run_cell(task: CellTask) -> dict[str, Any]:
    """Run one policy's episodes in one cell; returns successes and end reasons.

    The result depends only on the task (seeded resets, deterministic policies), not on
    which process or in which order tasks run.
    """
    env = _env(task.env_id, task.policy.env_kwargs)
    model = None if task.policy.kind == "analytic" else _model(task.policy)
    from vsgym.envs.evaluation import run_episode

    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    successes, reasons, steps = [], {}, []

    def policy(obs):
        return zero if model is None else model.predict(obs, deterministic=True)[0]

    options = None if task.errors is None else {"errors": task.errors}
    for seed in task.seeds:
        trace = run_episode(env, policy, seed, options=options)
        info, n = trace[-1], len(trace) - 1
        successes.append(bool(info["is_success"]))
        key = info["end_reason"] or "time_limit"
        reasons[key] = reasons.get(key, 0) + 1
        steps.append(n)
    return {
        "policy": task.policy.label,
        "iy": task.iy,
        "ix": task.ix,
        "success_rate": float(np.mean(successes)),
        "end_reasons": reasons,
        "mean_steps": float(np.mean(steps)),
        "successes": successes,
        "steps": steps,
    }


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any]) -> list[Any]:
    """Run ``fn`` on every task, in order, in this process (``vsgym.parallel.run_tasks``)."""
    from vsgym.parallel import run_tasks as run

    return run(fn, list(tasks), progress=False)


def make_tasks(
    specs: Sequence[PolicySpec],
    env_id: str,
    names: tuple[str, str],
    x_values: np.ndarray,
    y_values: np.ndarray,
    direction: np.ndarray | None,
    episodes: int,
    seed: int,
) -> list[CellTask]:
    """One task per policy and cell; episode k of every cell has seed ``seed + k``."""
    seeds = tuple(seed + k for k in range(positive_int("episodes", episodes)))
    tasks = []
    for spec in specs:
        for iy, ey in enumerate(y_values):
            for ix, ex in enumerate(x_values):
                errors = cell_errors(names, (float(ex), float(ey)), direction)
                tasks.append(CellTask(spec, env_id, iy, ix, errors, seeds))
    return tasks


def _versus(learned: np.ndarray, reference: np.ndarray, eig_stable: np.ndarray) -> dict[str, Any]:
    """How much of the reference region the learned one keeps and how much it adds."""
    n_ref = int(reference.sum())
    return {
        "contains_reference": float((reference & learned).sum() / n_ref) if n_ref else None,
        "extension": float((learned & ~reference).sum() / n_ref) if n_ref else None,
        "added_cells": int((learned & ~reference).sum()),
        "added_cells_eig_unstable": int((learned & ~reference & ~eig_stable).sum()),
        "lost_cells": int((reference & ~learned).sum()),
    }


def _learned_kind(label: str) -> str | None:
    """The learned kind of a label: "residual", "residual-2" -> "residual"; else None."""
    m = re.fullmatch(r"(residual|rl)(-\d+)?", label)
    return None if m is None else m.group(1)


def _spread(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean and std (ddof=0) over the models of a kind; None where no value is defined."""
    known = [v for v in values if v is not None]
    if not known:
        return {"mean": None, "std": None, "values": list(values)}
    return {"mean": float(np.mean(known)), "std": float(np.std(known)), "values": list(values)}


def region_table(
    success: dict[str, np.ndarray],
    eig_stable: np.ndarray,
    cell_area: float,
    *,
    threshold: float = 0.9,
    references: dict[str, np.ndarray] | None = None,
    kinds: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Area of the success >= ``threshold`` region per policy, and its part outside eig(Q).

    The part outside eig(Q) is counted against ``eig_stable`` (the study's controller),
    for an analytic reference of ``references`` against its own eig(Q).

    With an "analytic" and a "residual" map, also how much of the analytic region the
    residual one keeps (``contains_analytic``) and how much it adds (``extension``,
    relative to the analytic area), with the added cells where eig(Q) is unstable.

    ``references`` maps the analytic references among ``success`` ("analytic",
    "best-analytic", "envelope") to their own eig(Q)-stable grids (default: "analytic"
    with ``eig_stable``); ``comparisons[learned][reference]`` holds the same containment
    (``contains_reference``) and extension of every learned policy against each of them,
    the added cells counted as eig-unstable against that reference's own prediction.

    The learned policies are those whose kind is "residual" or "rl": ``kinds`` maps
    labels of ``success`` to their kinds (default: read from the label, "residual",
    "residual-1", "rl-2", ...). ``seeds[kind]`` sums up the models of each learned kind
    (e.g. one per training seed): ``models`` (their labels, in ``success``' order),
    ``cells`` and ``area`` of their regions, and per reference ``contains_reference``
    and ``extension``, each as ``{"mean", "std", "values"}``: ``values`` per model in
    the order of ``models``, ``std`` the population std (ddof=0), so 0.0 for one model;
    a containment or extension is None where the reference has no cell, and its mean and
    std are over the models where it is defined (None if none).
    """
    table: dict[str, Any] = {"threshold": threshold, "policies": {}}
    regions = {k: v >= threshold for k, v in success.items()}
    refs = {"analytic": eig_stable} if references is None else references
    for kind, region in regions.items():
        n = int(region.sum())
        # a reference's region against its own eig(Q), a learned one against the study's
        outside = int((region & ~np.asarray(refs.get(kind, eig_stable), dtype=bool)).sum())
        table["policies"][kind] = {
            "cells": n,
            "area": n * cell_area,
            "fraction_of_grid": float(region.mean()),
            "cells_outside_eig_stable": outside,
            "fraction_outside_eig_stable": outside / n if n else 0.0,
        }
    if "analytic" in regions and "residual" in regions:
        cmp = _versus(regions["residual"], regions["analytic"], eig_stable)
        cmp = {"contains_analytic": cmp.pop("contains_reference"), **cmp}  # the historical key
        table["residual_vs_analytic"] = cmp
    kinds = dict(kinds or {})
    learned = {}  # label -> kind, in the order of success
    for label in regions:
        kind = kinds[label] if label in kinds else _learned_kind(label)
        if kind in LEARNED:
            learned[label] = kind
    comparisons = {
        label: {
            ref: _versus(regions[label], regions[ref], np.asarray(stable, dtype=bool))
            for ref, stable in refs.items()
            if ref in regions
        }
        for label in learned
    }
    if any(comparisons.values()):
        table["comparisons"] = comparisons
    seeds = {}
    for kind in LEARNED:
        models = [label for label, k in learned.items() if k == kind]
        if not models:
            continue
        rows = [table["policies"][m] for m in models]
        summary: dict[str, Any] = {
            "models": models,
            "cells": _spread([r["cells"] for r in rows]),
            "area": _spread([r["area"] for r in rows]),
        }
        for key in ("contains_reference", "extension"):
            summary[key] = {
                ref: _spread([comparisons[m][ref][key] for m in models])
                for ref in refs
                if ref in regions
            }
        seeds[kind] = summary
    if seeds:
        table["seeds"] = seeds
    return table


def variant_spec(variant: Any, env_kwargs: dict[str, Any] | None = None) -> PolicySpec:
    """The analytic policy of a variant (a ``Variant`` or its name) on the residual env.

    The residual env's base is the variant (``base``, ``base_interaction``,
    ``base_depth``) with a zero correction; ``env_kwargs`` are the env's other arguments.
    """
    from vsgym.controllers.variants import parse_variant

    v = parse_variant(variant)
    return PolicySpec("analytic", None, {**(env_kwargs or {}), **v.env_kwargs()}, name=v.name)


def training_tasks(
    specs: Sequence[PolicySpec],
    env_id: str,
    episodes: int,
    *,
    seed: int = 0,
    episodes_per_task: int = 10,
) -> list[CellTask]:
    """Tasks of the policies on training conditions: seeds ``seed`` .. ``seed + episodes - 1``.

    Every error is drawn by the env from its own distribution (no fixed cell errors), as
    in training; the seeds must stay below ``vsgym.training.train.EVAL_SEED`` (the
    evaluation and the maps use held-out seeds).

    Raises:
        ValueError: a seed at or above ``EVAL_SEED``, or non-positive counts.
    """
    from vsgym.training.train import EVAL_SEED

    episodes = positive_int("episodes", episodes)
    per_task = positive_int("episodes_per_task", episodes_per_task)
    if seed < 0 or seed + episodes > EVAL_SEED:
        raise ValueError(
            f"training seeds must lie in [0, {EVAL_SEED}): got {seed} .. {seed + episodes - 1}"
        )
    seeds = [seed + k for k in range(episodes)]
    return [
        CellTask(spec, env_id, -1, -1, None, tuple(seeds[i : i + per_task]))
        for spec in specs
        for i in range(0, episodes, per_task)
    ]


def select_best_variant(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The variant with the highest success rate in ``run_cell`` results of training tasks.

    Ties go to the lower median number of steps of the successful episodes (the faster
    controller), then to the first variant in the results' order.

    Returns:
        ``best`` (its name) and ``ranking``: per variant, best first, the episodes, the
        success rate and the median steps of its successful episodes (None if none).
    """
    pooled: dict[str, dict[str, list]] = {}
    for r in results:
        entry = pooled.setdefault(r["policy"], {"successes": [], "steps": []})
        entry["successes"] += list(r["successes"])
        entry["steps"] += list(r["steps"])
    if not pooled:
        raise ValueError("no training results to select a variant from")
    keyed = []
    for order, (name, entry) in enumerate(pooled.items()):
        ok = np.asarray(entry["successes"], dtype=bool)
        steps = np.asarray(entry["steps"], dtype=float)[ok]
        median = float(np.median(steps)) if steps.size else None
        row = {
            "variant": name,
            "episodes": int(ok.size),
            "success_rate": float(ok.mean()),
            "median_success_steps": median,
        }
        keyed.append(((-row["success_rate"], np.inf if median is None else median, order), row))
    rows = [row for _, row in sorted(keyed, key=lambda item: item[0])]
    return {"best": rows[0]["variant"], "ranking": rows}


def select_best_analytic(
    env_id: str,
    variants: Sequence[Any],
    *,
    env_kwargs: dict[str, Any] | None = None,
    episodes: int = 100,
    seed: int = 0,
    runner: Callable[[Callable, list], list] = run_tasks,
) -> dict[str, Any]:
    """Run the variants on training conditions and pick the best (``select_best_variant``).

    Args:
        env_id: the residual env id (its base is each variant in turn, zero correction).
        variants: ``Variant`` or names.
        env_kwargs: the env's other arguments (target, camera, error ranges, ...).
        episodes: training episodes per variant, seeds ``seed`` .. ``seed + episodes - 1``.
        seed: the first seed (all below ``EVAL_SEED``).
        runner: ``runner(run_cell, tasks)`` -> results in order.

    Returns:
        ``select_best_variant``'s ``best`` and ``ranking``, with the ``episodes`` and
        ``seeds`` used.
    """
    specs = [variant_spec(v, env_kwargs) for v in variants]
    if not specs:
        raise ValueError("at least one variant is needed")
    selection = select_best_variant(
        runner(run_cell, training_tasks(specs, env_id, episodes, seed=seed))
    )
    return {**selection, "episodes": episodes, "seeds": [seed, seed + episodes - 1]}


def oracle_envelope(success: dict[str, np.ndarray]) -> tuple[np.ndarray, list[list[str]]]:
    """The per-cell best success over the variants' maps, and which variant gives it.

    An upper bound no single controller reaches: each cell picks its own variant, which
    needs the cell's errors (the oracle). Ties go to the first variant of ``success``.
    """
    if not success:
        raise ValueError("the envelope needs at least one variant's map")
    names = list(success)
    stack = np.stack([np.asarray(success[n], dtype=float) for n in names])
    best = np.argmax(stack, axis=0)
    return stack.max(axis=0), [[names[i] for i in row] for row in best]


def learned_robustness_map(
    env_id: str,
    specs: Sequence[PolicySpec],
    x,
    y,
    *,
    grid: int = 9,
    episodes: int = 20,
    seed: int = 0,
    controller: Any = None,
    env_kwargs: dict[str, Any] | None = None,
    runner: Callable[[Callable, list], list] = run_tasks,
    variants: str | Sequence[Any] = (),
    select_episodes: int = 100,
    select_seed: int = 0,
    min_imbalance: float = 0.0,
    gains: Sequence[float] = (),
) -> dict[str, Any]:
    """Success maps of the policies over two error axes, with the analytic regions.

    Args:
        env_id: ``vsgym/ResidualServo-v0`` or a variant id of it (its registered
            arguments join ``env_kwargs``), e.g. ``vsgym/ResidualServoMalis7-v0``.
        specs: the policies (``load_policy_spec``; several models of one kind, e.g. one
            per training seed, from ``load_policy_specs``: each label once). The
            "analytic" base runs in the env of the first residual model, else of the
            first RL model.
        x: ``ErrorAxis`` of the columns (``vsgym.controllers.robustness``).
        y: ``ErrorAxis`` of the rows.
        grid: cells per axis.
        episodes: seeded episodes per cell and policy.
        seed: seed of the first episode.
        controller: the analytic base, a variant (``vsgym.controllers.variants``: a
            ``Variant`` or its name; a bare feature set has the env's default
            current/estimated) run as "analytic"; its eig(Q) and Bauer-Fike regions are
            the study's overlay (default: the residual model's base with its
            ``base_interaction`` and ``base_depth``, else points/current/estimated).
        env_kwargs: env arguments on top of each policy's own (e.g. ``target``).
        runner: ``runner(run_cell, tasks)`` -> results in order.
        variants: analytic variants (``Variant`` or names, or a selection string of
            ``select_variants`` such as "all", read for the env's target) for the fair
            "best-analytic" and the "envelope"; none: neither is computed.
        select_episodes: training episodes per variant for the choice of the best.
        select_seed: the first of their seeds (all below ``EVAL_SEED``).
        gains: every variant at each of these base gains (1/s, ``with_gains``): the best
            single one is then tuned on its gain too, on the same training episodes.
        min_imbalance: the depthdist axis' direction: the worst one (0) or the worst
            sign vertex whose depth-weighted sum is at least this fraction (0.25: the
            residual env's "unbalanced" draws; ``robustness_map``).

    Returns:
        The study's JSON document (grids as nested lists, row = y value);
        ``training_box``, the errors the learned policies were trained on (of the
        first learned policy's env, else of ``env_kwargs`` without ``error_scale``;
        ``training_box``), drawn on the maps: cells outside it are out of
        distribution. With ``variants``, ``success`` and ``table`` also hold
        "best-analytic" and
        "envelope", and ``variants`` every variant's map, the training ranking, which
        variant wins each cell of the envelope and each local class' eig(Q) regions.
    """
    from vsgym.controllers import as_gain
    from vsgym.controllers.robustness import ErrorAxis, robustness_map
    from vsgym.controllers.variants import Variant, parse_variant, select_variants, with_gains
    from vsgym.envs import RESIDUAL_ENV_ID

    study_id, id_kwargs = env_id, residual_id_kwargs(env_id)
    if id_kwargs is None:
        raise ValueError(
            f"env must be {RESIDUAL_ENV_ID!r} or a variant id of it (the learned policies "
            f"act there); got {env_id!r}"
        )
    env_id = RESIDUAL_ENV_ID  # the variant's arguments join the study's
    if not isinstance(x, ErrorAxis) or not isinstance(y, ErrorAxis):
        raise TypeError("x and y must be ErrorAxis (see parse_axis)")
    if x.name == y.name:
        raise ValueError(f"the two axes must differ, got {x.name!r} twice")
    if not specs:
        raise ValueError("at least one policy is needed")
    grid = positive_int("grid", grid)
    if grid < 2:
        raise ValueError(f"grid must be >= 2, got {grid}")
    extra = {**id_kwargs, **dict(env_kwargs or {})}
    if controller is None:  # the residual model's base, with its L_hat and depths
        kw = next((s.env_kwargs for s in specs if s.kind == "residual"), {})
        controller = Variant(
            kw.get("base", "points"),
            kw.get("base_interaction", "current"),
            kw.get("base_depth", "estimated"),
            as_gain(kw["base_gain"]) if "base_gain" in kw else None,  # text if adaptive
        )
    base = parse_variant(controller)
    # the analytic base runs in the env of the learned policies (camera, target, control)
    learned = [s.env_kwargs for s in specs if s.kind == "residual"] or [
        s.env_kwargs for s in specs if s.kind == "rl"
    ]
    common = dict(learned[0]) if learned else {}
    specs = [
        replace(
            s,
            env_kwargs={**common, **extra, **base.env_kwargs()}
            if s.kind == "analytic"
            else {**s.env_kwargs, **extra},
        )
        for s in specs
    ]
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"every policy needs its own label (PolicySpec.name), got {labels}")
    # the analytic regions, for the env's true camera and target at the goal
    from vsgym.envs.servo_env import env_parts

    sensor, parts_task = env_parts(env_id, **{**specs[0].env_kwargs, **base.env_kwargs()})
    camera, target = sensor.camera(), parts_task.target
    if isinstance(variants, str):
        variants = select_variants(variants, target.n_points)
    variants = tuple(dict.fromkeys(parse_variant(v) for v in variants))
    if len(gains):
        variants = with_gains(variants, gains)
    if variants:
        select_episodes = positive_int("select_episodes", select_episodes)
    var_specs = [variant_spec(v, {**common, **extra}) for v in variants]
    # training conditions: the box the learned policies were trained on, never enlarged
    trained = common if learned else extra
    trained = {k: v for k, v in trained.items() if k != "error_scale"}
    box = training_box((x, y), trained)
    var_train = [variant_spec(v, {**common, **trained}) for v in variants]
    rmap = robustness_map(
        base, camera, target, x, y, grid=grid, empirical=False, min_imbalance=min_imbalance
    )
    # one map per local class: eig(Q) cannot tell apart the variants within one (see
    # vsgym.controllers.variants); every map on the study's cells (its depth direction)
    class_maps = {base.local_class: rmap}
    for v in variants:
        if v.local_class not in class_maps:
            class_maps[v.local_class] = robustness_map(
                v, camera, target, x, y, grid=grid, empirical=False, direction=rmap.direction
            )
    # a variant that is the "analytic" policy runs the same seeded episodes: run them once
    analytic = next((s for s in specs if s.kind == "analytic"), None)
    same = {
        s.label for s in var_specs if analytic is not None and s.env_kwargs == analytic.env_kwargs
    }
    tasks = make_tasks(
        specs + [s for s in var_specs if s.label not in same], env_id, (x.name, y.name),
        rmap.x_values, rmap.y_values, rmap.direction, episodes, seed,
    )  # fmt: skip
    if variants:
        tasks += training_tasks(var_train, env_id, select_episodes, seed=select_seed)
    results = runner(run_cell, tasks)
    labels = [s.label for s in specs + var_specs]
    success = {k: np.zeros((grid, grid)) for k in labels}
    reasons: dict[str, dict[str, int]] = {k: {} for k in labels}
    for r in results:
        if r["iy"] < 0:
            continue  # training conditions: the choice of the best variant
        success[r["policy"]][r["iy"], r["ix"]] = r["success_rate"]
        for k, v in r["end_reasons"].items():
            reasons[r["policy"]][k] = reasons[r["policy"]].get(k, 0) + v
    for label in same:
        success[label], reasons[label] = success["analytic"].copy(), dict(reasons["analytic"])
    var_success = {s.label: success.pop(s.label) for s in var_specs}
    var_reasons = {s.label: reasons.pop(s.label) for s in var_specs}
    dx = (x.high - x.low) / (grid - 1)
    dy = (y.high - y.low) / (grid - 1)
    references = {"analytic": rmap.eig_stable}
    variants_doc = None
    if variants:
        selection = select_best_variant([r for r in results if r["iy"] < 0])
        best = parse_variant(selection["best"])
        envelope, winners = oracle_envelope(var_success)
        success["best-analytic"], success["envelope"] = var_success[best.name], envelope
        # a cell counts as predicted stable for the envelope if some variant's eig(Q) is
        references["best-analytic"] = class_maps[best.local_class].eig_stable
        references["envelope"] = np.logical_or.reduce(
            [class_maps[v.local_class].eig_stable for v in variants]
        )
        variants_doc = {
            "names": [v.name for v in variants],
            "best": best.name,
            "selection": {
                "episodes_per_variant": select_episodes,
                "seeds": [select_seed, select_seed + select_episodes - 1],
                "errors": "drawn by the env from its own distribution (training conditions)",
                "rule": "highest success rate; ties: lower median steps of the successes",
                "ranking": selection["ranking"],
            },
            "success": var_success,
            "end_reasons": var_reasons,
            "envelope_winner": winners,
            "regions": {
                "/".join(key): {
                    "eig_stable": m.eig_stable,
                    "bauer_fike_certified": m.certified,
                    "margin": m.margin,
                }
                for key, m in class_maps.items()
            },
            "best_local_class": "/".join(best.local_class),
        }
    kinds = {s.label: s.kind for s in specs}
    table = region_table(success, rmap.eig_stable, dx * dy, references=references, kinds=kinds)
    doc = {
        "study": "robustness-learned",
        "env": study_id,
        "controller": base.name,
        "policies": [
            {
                "kind": s.kind,
                "label": s.label,
                "model": None if s.model is None else Path(s.model).name,
                "algo": s.algo,
                "env_kwargs": s.env_kwargs,
            }
            for s in specs
        ],  # fmt: skip
        "x": {"name": x.name, "low": x.low, "high": x.high, "values": rmap.x_values},
        "y": {"name": y.name, "low": y.low, "high": y.high, "values": rmap.y_values},
        "grid": grid,
        "episodes_per_cell": episodes,
        "seed": seed,
        "depth_direction": rmap.direction,
        "depth_min_imbalance": min_imbalance,
        "cell_area": dx * dy,
        "training_box": box,
        "analytic_regions": {
            "eig_stable": rmap.eig_stable,
            "bauer_fike_certified": rmap.certified,
            "margin": rmap.margin,
        },
        "success": success,
        "end_reasons": reasons,
        "table": table,
    }
    if variants_doc is not None:
        doc["variants"] = variants_doc
    return doc
