"""``vsgym train``: train an SB3 agent (PPO, SAC, TQC) on a vsgym env, or resume a run."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from vsgym.commands.evaluate import _kv

FINAL_EPISODES = 100
"""``--final-episodes`` of a new run."""


def add_run_args(p: argparse.ArgumentParser, *, resumable: bool = False) -> None:
    """The arguments of a training run shared by ``vsgym train`` and ``vsgym sweep``.

    ``resumable`` (``vsgym train``): ``--env`` and ``--algo`` may come from the run folder of
    ``--resume RUN_DIR``, and the run arguments default to None, so that a resumed run
    takes its recorded values and a new one ``vsgym.training.train.RUN_DEFAULTS``.
    """
    from_run = " (with --resume RUN_DIR: the run's)" if resumable else ""
    p.add_argument(
        "--env",
        required=not resumable,
        help="an id of vsgym.envs.ENV_IDS or MODEL_ENV_IDS: the env trained is exactly "
        "gym.make(ENV) with --env-kwargs" + from_run,
    )
    p.add_argument(
        "--algo",
        required=not resumable,
        help="ppo, sac or tqc (any case; vsgym.training.algorithms)" + from_run,
    )
    p.add_argument(
        "--timesteps", type=int, default=None, help="total env steps (default: the config's)"
    )
    p.add_argument(
        "--log-folder",
        type=Path,
        default=Path("logs"),
        help="the root of the run folders <log-folder>/<algo>/<env-name>_<n> (default logs)",
    )
    p.add_argument(
        "--hyperparams", type=Path, default=None, help="a yml file instead of the packaged one"
    )
    p.add_argument(
        "--env-kwargs",
        nargs="*",
        type=_kv,
        default=[],
        metavar="KEY=VALUE",
        help="env arguments, Python literals (difficulty=0.5 ik=newton): gym.make(ENV, ...)",
    )
    kept = "; a resumed run keeps its own" if resumable else ""
    for flag, default, what in (
        ("--eval-freq", 10_000, "env steps between evaluations"),
        ("--eval-episodes", 10, "episodes per evaluation"),
        ("--save-freq", 10_000, "env steps between checkpoints"),
    ):
        p.add_argument(
            flag,
            type=int,
            default=None if resumable else default,
            help=f"{what} (default {default}{kept})",
        )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train`` sub-command."""
    p = sub.add_parser(
        "train",
        help="train an SB3 agent (ppo, sac, tqc) on a vsgym env; checkpoints, TensorBoard, resume",
        description="Train a stable-baselines3 (or sb3-contrib TQC) agent on exactly "
        "gym.make(ENV) plus --env-kwargs, with the hyperparameters of "
        "training/hyperparams/<algo>.yml (keyed by env id, with a default entry) and --set "
        "overrides. Each run gets <log-folder>/<algo>/<env-name>_<n>/ with config.yml, "
        "args.yml, command.txt, TensorBoard logs, checkpoints, evaluations.json (held-out "
        "seeds 10000+: steps, success rate, return, wall time), best_model.zip (success "
        "rate, then return) and model.zip with their records (.json), and the best model's "
        "evaluation on the test seeds 20000+ (final_evaluation.json, printed at the end). "
        "--resume continues the latest run from its last checkpoint. Needs the [train] "
        "extra.",
    )
    add_run_args(p, resumable=True)
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        type=_override,
        default=[],
        metavar="KEY=VALUE",
        help="a hyperparameter on top of the file's entry (repeat for more): "
        "--set learning_rate=1e-3 --set policy_kwargs.net_arch=[32,32]; a new run only",
    )
    p.add_argument(
        "--final-episodes",
        type=int,
        default=None,
        help="episodes of the best model's final evaluation on the test seeds (0: none; "
        f"default {FINAL_EPISODES}; a resumed run keeps its own)",
    )
    p.add_argument("--seed", type=int, default=None, help="training seed (default 0)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: config)")
    p.add_argument(
        "--resume",
        nargs="?",
        const=True,
        default=False,
        metavar="RUN_DIR",
        help="continue the latest run of --env and --algo under --log-folder (or RUN_DIR, "
        "whose env and algo are then read from it) from its last checkpoint, with its "
        "recorded arguments; an argument given that differs from the record is refused; "
        "--timesteps is then the new total budget",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--vec",
        choices=("pybullet", "batched"),
        default=None,
        help="training envs: --n-envs PyBullet envs, or the batched numpy sub-envs of "
        "vsgym.envs.batched (feature servo ids; evaluation stays on PyBullet; default "
        "pybullet; a resumed run keeps its own)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (default 1: the policies are small MLPs, and on a busy "
        "machine more threads wait on each other; rl-zoo3's --num-threads)",
    )
    p.set_defaults(func=run)


def _override(text: str) -> tuple[str, object]:
    """KEY=VALUE of ``--set``: ``vsgym sweep``'s parser, one value only."""
    from vsgym.commands.sweep import _values

    key, values = _values(text)
    if len(values) != 1:
        raise argparse.ArgumentTypeError(
            f"--set takes one value per key in vsgym train (vsgym sweep takes several), "
            f"got {text!r}; bracket a list: --set policy_kwargs.net_arch=[32,32]"
        )
    return key, values[0]


def command_line(args: argparse.Namespace) -> str:
    """The ``vsgym train`` command line that repeats ``args`` (every option spelled out)."""
    words = ["vsgym", "train"]
    for name in ("env", "algo"):
        if getattr(args, name) is not None:
            words += [f"--{name}", getattr(args, name)]
    for name in ("timesteps", "seed", "n_envs", "log_folder", "hyperparams"):
        value = getattr(args, name)
        if value is not None:
            words += [f"--{name.replace('_', '-')}", str(value)]
    if args.env_kwargs:
        words.append("--env-kwargs")
        for key, value in args.env_kwargs:  # plain words where they parse back the same
            plain = f"{key}={value}"
            words.append(plain if _kv(plain) == (key, value) else f"{key}={value!r}")
    from vsgym.commands.sweep import _word

    for key, value in getattr(args, "overrides", []):
        words += ["--set", f"{key}={_word(value)}"]
    for name in ("eval_freq", "eval_episodes", "save_freq", "final_episodes"):
        if getattr(args, name) is not None:
            words += [f"--{name.replace('_', '-')}", str(getattr(args, name))]
    if args.resume is not False:
        words += ["--resume"] + ([] if args.resume is True else [str(args.resume)])
    if args.no_progress:
        words.append("--no-progress")
    if getattr(args, "vec", None) is not None:
        words += ["--vec", args.vec]
    if getattr(args, "threads", 1) != 1:
        words += ["--threads", str(args.threads)]
    return shlex.join(words)


def _from_run_folder(args: argparse.Namespace) -> None:
    """``--env`` and ``--algo`` of ``--resume RUN_DIR`` from its ``args.yml``, where not given.

    Raises:
        ValueError: RUN_DIR is not a run folder, or names another env or algo than given.
    """
    import yaml

    record = Path(args.resume) / "args.yml"
    if not record.is_file():
        raise ValueError(f"--resume {str(args.resume)!r} is not a run folder (no args.yml)")
    saved = yaml.safe_load(record.read_text(encoding="utf-8")) or {}
    for name in ("env", "algo"):
        if getattr(args, name) is None:
            setattr(args, name, saved.get(name))


def run(args: argparse.Namespace) -> int:
    """Train, print where the run is."""
    from vsgym.io import check_folder
    from vsgym.training.algorithms import trainable_algorithm
    from vsgym.training.train import train

    if args.resume not in (False, True) and (args.env is None or args.algo is None):
        _from_run_folder(args)  # --resume RUN_DIR: its env and algo
    for name in ("env", "algo"):
        if getattr(args, name) is None:
            raise ValueError(f"--{name} is required (unless --resume RUN_DIR names the run)")
    # --algo PPO is ppo: one run folder per algorithm
    args.algo = trainable_algorithm(args.algo).name
    check_folder(args.log_folder, what="--log-folder")
    if args.resume is False and args.final_episodes is None:
        args.final_episodes = FINAL_EPISODES
    if args.final_episodes is not None and args.final_episodes < 0:
        raise ValueError(f"--final-episodes must be >= 0, got {args.final_episodes}")
    overrides = dict(args.overrides)
    if len(overrides) < len(args.overrides):
        keys = [k for k, _ in args.overrides]
        raise ValueError(
            f"--set names a key twice: {sorted({k for k in keys if keys.count(k) > 1})}"
        )
    saved = {
        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "func"
    }
    saved["env_kwargs"] = dict(args.env_kwargs)
    saved["overrides"] = overrides
    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    import torch

    torch.set_num_threads(args.threads)  # this process is the run: no need to restore
    try:
        result = train(
            args.env,
            args.algo,
            timesteps=args.timesteps,
            seed=args.seed,
            n_envs=args.n_envs,
            log_folder=args.log_folder,
            hyperparams=args.hyperparams,
            env_kwargs=dict(args.env_kwargs),
            eval_freq=args.eval_freq,
            eval_episodes=args.eval_episodes,
            save_freq=args.save_freq,
            resume=args.resume,
            progress_bar=not args.no_progress,
            args=saved,
            command=command_line(args),
            overrides=overrides or None,
            final_episodes=args.final_episodes,
            vec=args.vec,
        )
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (vsgym.parallel.Interrupted)
        run_dir = getattr(exc, "run_dir", None)
        if run_dir is None:  # stopped before its folder: nothing to continue
            print("\ninterrupted before the run started", file=sys.stderr)
        else:  # the run's recorded arguments are the continuation's
            print(
                f"\ninterrupted: a checkpoint was saved; continue with: "
                f"{shlex.join(['vsgym', 'train', '--resume', str(run_dir)])}",
                file=sys.stderr,
            )
        return 128 + getattr(exc, "signum", 2)
    print(
        f"{args.algo} on {args.env}: {result.num_timesteps} steps"
        + (f" (resumed from {result.resumed_from})" if result.resumed_from else "")
        + f"\n  run folder: {result.run_dir}\n  model: {result.run_dir / 'model.zip'}"
    )
    final = result.final_evaluation
    if final is not None:
        low, high = final["success_rate_ci95"]
        steps = final["steps_to_converge"]["median"]
        print(
            f"  held-out success of {final['model']}: {100 * final['success_rate']:.1f} % "
            f"(95 % CI {100 * low:.1f}-{100 * high:.1f}) of {final['episodes']} episodes, "
            f"seeds {final['seed']}-{final['seed'] + final['episodes'] - 1}; final error "
            f"(median) {1e3 * final['final_translation_error_m']['median']:.2f} mm, "
            f"{final['final_rotation_error_deg']['median']:.3f} deg; steps to converge "
            f"(median) {'-' if steps is None else steps}\n"
            f"  evaluation: {result.run_dir / 'final_evaluation.json'}"
        )
    return 0
