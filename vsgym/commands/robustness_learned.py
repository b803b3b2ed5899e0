"""``vsgym study robustness-learned``: learned policies' success maps over the analytic regions."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from vsgym.commands._common import output_path
from vsgym.commands._preflight import check_env_policy, check_model, check_outputs
from vsgym.commands.evaluate import _kv
from vsgym.parallel import add_backend_args, backend_options

if TYPE_CHECKING:
    from vsgym.controllers import AdaptiveGain


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``robustness-learned`` study."""
    p = sub.add_parser(
        "robustness-learned",
        help="success maps of analytic, residual and RL policies in PyBullet over two "
        "error axes, against the analytic stability regions",
        description="For each cell of two parameter-error axes (the axes of `vsgym study "
        "robustness`: focal, pp, depth (a uniform scale), depthdist (per-point errors "
        "along the worst direction), xi), run the same seeded episodes of "
        "vsgym/ResidualServo-v0 (or a variant id) with the cell's errors for each policy: "
        "'analytic' (the base controller, zero correction), 'residual' (base + learned "
        "correction), 'rl' (no base). Several models of a kind (--residual-model "
        "a.zip,b.zip,c.zip: e.g. three training seeds) are residual-1, residual-2, ... "
        "with a row of their mean ± std. Prints the table of the success >= 90 % regions; "
        "draws the success maps over the eig(Q)-stable and Bauer-Fike certified regions. "
        "Needs [envs,train].",
    )
    p.add_argument(
        "--env",
        default="vsgym/ResidualServo-v0",
        help="the residual env id or a variant id of it, e.g. vsgym/ResidualServoMalis7-v0 "
        "(non-planar target, unbalanced depth errors, a true system drawn per episode); "
        "the maps mark the learned policies' training box, so --env-kwargs error_scale=K "
        "(a K times larger box for the errors the cells do not fix) evaluates out of "
        "distribution",
    )
    p.add_argument(
        "--policies", default="analytic,residual,rl", help="comma list of analytic,residual,rl"
    )
    for kind in ("residual", "rl"):
        p.add_argument(
            f"--{kind}-model",
            default=None,
            help="zip, or a comma list of zips trained in the same env (e.g. one per "
            f"training seed: {kind}-1, {kind}-2, ... in the table, with their mean ± std); "
            "default: the shipped one",
        )
    p.add_argument(
        "--controller",
        default=None,
        help="the 'analytic' policy and the overlay's eig(Q): a feature set or a variant "
        "FEATURES/INTERACTION/DEPTH, e.g. points/current/constant (the residual env's base "
        "with base_interaction and base_depth; a bare name is NAME/current/estimated); "
        "default: the residual model's base",
    )
    best = p.add_argument_group(
        "best analytic",
        "--variants runs analytic variants on training conditions (seeds below 10000, "
        "errors drawn by the env) to pick the best single one, and on the map for the "
        "per-cell oracle envelope over them; both are compared with the learned policies",
    )
    best.add_argument(
        "--variants",
        default=None,
        help="comma list of variants, * patterns (points/*/constant) or all (the family "
        "of the env's target)",
    )
    best.add_argument(
        "--gains",
        default=None,
        help="comma list of base gains (1/s), e.g. 1,2,4,8, or ViSP adaptive gains "
        "L0:LINF[:SLOPE] (24:3): every variant at each, so the best single one is tuned on "
        "its gain as well (a variant's own @GAIN is replaced)",
    )
    best.add_argument(
        "--select-episodes", type=int, default=100, help="training episodes per variant"
    )
    best.add_argument("--select-seed", type=int, default=0, help="first training seed")
    p.add_argument("--x", default="focal:-0.6:0.6", help="x axis NAME:LOW:HIGH")
    p.add_argument("--y", default="depthdist:-0.4:0.4", help="y axis NAME:LOW:HIGH")
    p.add_argument(
        "--depth-imbalance",
        type=float,
        default=0.0,
        help="the depthdist axis' direction d: 0 (default) the worst one for the base; X > 0 "
        "the worst sign vertex with |sum Z*_i d_i| / sum Z*_i >= X (0.25: the rule of the "
        "env's unbalanced draws; the worst vertex is often nearly balanced, so a constant "
        "depth, their mean, is blind to it)",
    )
    p.add_argument("--grid", type=int, default=9, help="cells per axis")
    p.add_argument(
        "--episodes-per-cell",
        type=int,
        default=20,
        help="episodes of each policy in each cell; every cell runs the same seeds, so one "
        "hard start weighs on all cells at once: a region that carries a claim needs 30 or "
        "more, and a second --seed to show it replicates",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=20_000,
        help="seed of the first episode of a cell (default 20000: held out from training, "
        "which seeds below 10000 and evaluates at 10000)",
    )
    p.add_argument("--env-kwargs", nargs="*", type=_kv, default=[], metavar="KEY=VALUE")
    p.add_argument("--json", type=output_path, default=None, help="write the maps as JSON")
    p.add_argument(
        "--out", type=output_path, default=None, help="folder for robustness-learned.png"
    )
    add_backend_args(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from vsgym.controllers.robustness import parse_axis
    from vsgym.controllers.variants import parse_variant
    from vsgym.io import write_json
    from vsgym.parallel import run_tasks
    from vsgym.training.compare import (
        LEARNED,
        POLICIES,
        learned_robustness_map,
        load_policy_spec,
        load_policy_specs,
    )

    check_outputs(args, "robustness-learned.png")  # before any work: a bad path fails now
    kinds = [k.strip() for k in args.policies.split(",") if k.strip()]
    for k in kinds:
        if k not in POLICIES:
            raise ValueError(f"--policies takes {', '.join(POLICIES)}; got {k!r}")
    if len(set(kinds)) != len(kinds) or not kinds:
        raise ValueError(f"--policies must name each policy once, got {args.policies!r}")
    if args.grid < 2:
        raise ValueError(f"--grid must be >= 2, got {args.grid}")
    if args.episodes_per_cell <= 0:
        raise ValueError(f"--episodes-per-cell must be > 0, got {args.episodes_per_cell}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if not 0.0 <= args.depth_imbalance <= 1.0:
        raise ValueError(f"--depth-imbalance must be in [0, 1], got {args.depth_imbalance}")
    x, y = parse_axis(args.x), parse_axis(args.y)
    gains = _gains(args.gains)
    if gains and not args.variants:
        raise ValueError("--gains tunes the --variants: give --variants too")
    models = {"residual": args.residual_model, "rl": args.rl_model}
    specs = []
    for k in kinds:
        if k in LEARNED:
            specs += load_policy_specs(k, _model_list(f"--{k}-model", models[k]))
        else:
            specs.append(load_policy_spec(k))
    if args.select_episodes <= 0:
        raise ValueError(f"--select-episodes must be > 0, got {args.select_episodes}")
    # before any cell: every model loads, the env takes each policy's arguments and ours
    extra = dict(args.env_kwargs)
    if args.controller is not None:  # a bad name fails here too
        extra.update(parse_variant(args.controller).env_kwargs())
    for spec in specs:
        if spec.model is not None:
            check_model(spec.model, spec.algo)
        check_env_policy(args.env, {**spec.env_kwargs, **extra}, seed=args.seed)
    t0 = time.perf_counter()
    summary = learned_robustness_map(
        args.env,
        specs,
        x,
        y,
        grid=args.grid,
        episodes=args.episodes_per_cell,
        seed=args.seed,
        controller=args.controller,
        env_kwargs=dict(args.env_kwargs),
        variants=args.variants or (),
        select_episodes=args.select_episodes,
        select_seed=args.select_seed,
        gains=gains,
        min_imbalance=args.depth_imbalance,
        runner=lambda fn, tasks: run_tasks(
            fn, tasks, desc="robustness-learned cells", **backend_options(args)
        ),
    )
    seconds = time.perf_counter() - t0
    table = summary["table"]
    print(
        f"robustness-learned: {', '.join(s.label for s in specs)} on {args.env} (base "
        f"'{summary['controller']}'), {x.name} x {y.name}, {args.grid}x{args.grid} cells, "
        f"{args.episodes_per_cell} episodes per cell, seed {args.seed} ({seconds:.0f} s)"
    )
    print(f"  {'policy':<20} {'cells >= 90 %':>14} {'area':>8} {'outside eig(Q) stable':>22}")
    for kind, row in table["policies"].items():
        print(
            f"  {kind:<20} {row['cells']:>14d} {row['area']:>8.4f} "
            f"{row['cells_outside_eig_stable']:>12d} ({row['fraction_outside_eig_stable']:.0%})"
        )
    for kind, seeds in table.get("seeds", {}).items():
        if len(seeds["models"]) > 1:
            cells, area = seeds["cells"], seeds["area"]
            name = f"{kind} ({len(seeds['models'])} seeds)"
            print(f"  {name:<20} {cells['mean']:>7.1f} ± {cells['std']:<4.1f} "
                  f"{area['mean']:>8.4f} ± {area['std']:.4f} (mean ± std)")  # fmt: skip
    if "variants" in summary:
        sel = summary["variants"]["selection"]
        top = sel["ranking"][0]
        print(
            f"  best analytic on {top['episodes']} training episodes (seeds "
            f"{sel['seeds'][0]}-{sel['seeds'][1]}): {top['variant']}, success "
            f"{top['success_rate']:.0%}; envelope over {len(summary['variants']['names'])} "
            "variants"
        )
        import numpy as np

        trained = {r["variant"]: r["success_rate"] for r in sel["ranking"]}
        for name, success in summary["variants"]["success"].items():  # each variant's region
            cells = int((np.asarray(success) >= table["threshold"]).sum())
            print(f"    {name:<28} {cells:>3d} cells >= 90 %; training success "
                  f"{trained[name]:.0%}")  # fmt: skip
    for kind, refs in table.get("comparisons", {}).items():
        for ref, cmp in refs.items():
            if cmp["contains_reference"] is None:
                print(f"  {kind} vs {ref}: the reference has no cell >= 90 %, "
                      f"{kind} has {cmp['added_cells']}")  # fmt: skip
                continue
            print(
                f"  {kind} keeps {cmp['contains_reference']:.0%} of the {ref} cells, adds "
                f"{cmp['added_cells']} ({cmp['extension']:+.0%} of its area; "
                f"{cmp['added_cells_eig_unstable']} where its eig(Q) is unstable)"
            )
    for kind, seeds in table.get("seeds", {}).items():
        if len(seeds["models"]) < 2:
            continue
        for ref, keep in seeds["contains_reference"].items():
            ext = seeds["extension"][ref]
            if keep["mean"] is not None:
                print(
                    f"  {kind} ({len(seeds['models'])} seeds) keeps {keep['mean']:.0%} ± "
                    f"{keep['std']:.0%} of the {ref} cells, extension {ext['mean']:+.0%} ± "
                    f"{ext['std']:.0%}"
                )
    if args.out is not None:
        from vsgym.io import save_figure
        from vsgym.plotting import plot_learned_robustness

        path = Path(args.out) / "robustness-learned.png"
        save_figure(plot_learned_robustness(summary), path, dpi=110)
        print(f"  figure: {path}")
    if args.json is not None:
        write_json(args.json, summary)  # no wall time inside: the file is reproducible
        print(f"  maps: {args.json}")
    return 0


def _model_list(flag: str, value: str | None) -> list[str | None]:
    """The zips of a comma list (``[None]``: the shipped model)."""
    if value is None:
        return [None]
    paths = [v.strip() for v in value.split(",") if v.strip()]
    if not paths:
        raise ValueError(f"{flag} takes a zip or a comma list of zips, got {value!r}")
    return paths


def _gains(text: str | None) -> tuple[float | AdaptiveGain, ...]:
    """The gains of ``--gains`` (empty without it): numbers, or adaptive L0:LINF[:SLOPE]."""
    from vsgym.controllers import as_gain

    if text is None:
        return ()
    usage = f"--gains takes a comma list of numbers > 0 or L0:LINF[:SLOPE], got {text!r}"
    try:
        gains = tuple(as_gain(g.strip()) for g in text.split(",") if g.strip())
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{usage}: {exc}") from None
    if not gains:
        raise ValueError(usage)
    return gains
