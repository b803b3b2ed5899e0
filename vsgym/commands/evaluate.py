"""``vsgym evaluate``: analytic controllers and trained models as policies of the envs."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

from vsgym.commands._common import output_path
from vsgym.commands._preflight import check_env_policy, check_outputs
from vsgym.parallel import add_backend_args, backend_options


def _literal(text: str) -> object:
    """A Python literal (number, string, bool, tuple, list), else the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _kv(text: str) -> tuple[str, object]:
    """KEY=VALUE with VALUE a Python literal (number, string, bool, tuple), else a string."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--env-kwargs takes KEY=VALUE items, got {text!r}")
    key, value = text.split("=", 1)
    return key, _literal(value)


def _trained_on(model: Path) -> tuple[str, dict] | None:
    """(env id, env_kwargs) of a model's record beside its zip, where it has one."""
    import json

    record = model.with_suffix(".json")
    if not record.is_file():
        return None
    meta = json.loads(record.read_text(encoding="utf-8"))
    if not isinstance(meta, dict) or not isinstance(meta.get("env_id"), str):
        return None
    if "base_env_id" in meta:  # the variant id holds its env_kwargs already
        return meta["env_id"], {}
    return meta["env_id"], dict(meta.get("env_kwargs") or {})


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` sub-command."""
    p = sub.add_parser(
        "evaluate",
        help="run an analytic controller or a trained SB3 model on an env (success rate, "
        "errors, figure, video)",
        description="Run an analytic controller, or a trained stable-baselines3 / sb3-contrib "
        "model (--model PATH: PPO, SAC, TQC, A2C, TD3, DDPG, ...; its algorithm read from "
        "its record PATH.json, else from the zip), as the policy of a PyBullet env for "
        "seeded episodes; print and save success rate, final pose errors and steps to "
        "converge, a figure of the trajectories and optionally a video. Needs the [envs] "
        "extra ([train] for a model).",
    )
    p.add_argument(
        "--env",
        default=None,
        help="an id of vsgym.envs.ENV_IDS or MODEL_ENV_IDS (default with --model: the id its "
        "record names)",
    )
    p.add_argument(
        "--controller",
        default=None,
        help="an analytic controller (points, sdelta, it, invariant, ...; or a variant "
        "FEATURES/INTERACTION/DEPTH such as points/current/constant, which sets --interaction "
        "and --depth, and with @GAIN (points/current/constant@6) --gain) or, on "
        "vsgym/ZoomControl-v0, a zoom policy: fixed-zoom (with --env-kwargs "
        "initial_focal=F), zoom-to (--policy-kwargs focal=F), heuristic-zoom, margin-zoom "
        "or zoom-agent; on vsgym/ResidualServo-v0, zero (the base controller alone); on "
        "any env, model (an SB3 zip, --model). Default: model with --model, else sdelta",
    )
    p.add_argument(
        "--interaction",
        choices=("current", "desired", "mean", "broyden"),
        default="current",
        help="analytic controllers: L_hat at the current or desired features, or their mean; "
        "broyden: the current one corrected on line from the motion it produced",
    )
    p.add_argument(
        "--depth",
        choices=("estimated", "constant", "desired"),
        default="estimated",
        help="analytic controllers: the depths in L_hat, from the nominal model: scaled by "
        "the apparent size, their mean for every point, or those at the goal",
    )
    p.add_argument(
        "--policy-kwargs",
        nargs="*",
        type=_kv,
        default=[],
        metavar="KEY=VALUE",
        help="zoom policies' parameters, e.g. focal=1200 (zoom-to), size_band=(0.6,0.7) "
        "zoom_in_margin=0.1 gain=3 (heuristic-zoom), out_margin=0.08 (margin-zoom); "
        "an analytic controller's saturation=scale (the twist scaled down as a whole "
        "past the unit action, keeping its direction; default clip)",
    )
    p.add_argument(
        "--model",
        default=None,
        help="an SB3 model zip or a shipped model's name (pinhole-ppo, fisheye-ppo, "
        "zoom-agent, ...: vsgym.training.shipped_agents) (implies --controller model), or "
        "the zip of zoom-agent (default: the shipped one); on the env it was trained on, "
        "the env_kwargs of its record (ZIP.json) apply, under --env-kwargs",
    )
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--gain", type=float, default=1.0, help="lambda, 1/s")
    p.add_argument("--env-kwargs", nargs="*", type=_kv, default=[], metavar="KEY=VALUE")
    p.add_argument("--json", type=output_path, default=None)
    p.add_argument("--out", type=output_path, default=None, help="folder for evaluate.png")
    p.add_argument(
        "--video", type=output_path, default=None, help="video of the first episode (.mp4/.gif)"
    )
    p.add_argument(
        "--episodes-per-task",
        type=int,
        default=None,
        help="episodes of one parallel task (default 2; results do not depend on it)",
    )
    add_backend_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate, print the summary, write JSON, figure and video."""
    from vsgym.envs import ENV_IDS, MODEL_ENV_IDS
    from vsgym.envs.evaluation import EPISODES_PER_TASK, evaluate_policy
    from vsgym.envs.policies import AnalyticPolicy, ModelPolicy, make_policy
    from vsgym.io import check_output, write_json

    check_outputs(args, "evaluate.png")  # before any work: a bad path fails now
    if args.controller is None:
        args.controller = "model" if args.model is not None else "sdelta"
    if args.model is not None:
        from vsgym.training.agents import model_path

        args.model = model_path(args.model)  # a file, or a shipped model's name
    if args.env is None:
        recorded = None if args.model is None else _trained_on(args.model)
        if recorded is None:
            raise ValueError("--env is required (only a model with a record names its env)")
        args.env = recorded[0]
    env_ids = ENV_IDS + MODEL_ENV_IDS
    if args.env not in env_ids:
        raise ValueError(f"--env must be one of {', '.join(env_ids)}; got {args.env!r}")
    if args.episodes <= 0:
        raise ValueError(f"--episodes must be > 0, got {args.episodes}")
    if args.video is not None:
        check_output(args.video, suffixes=(".mp4", ".gif"), what="--video")
    from vsgym.controllers.variants import full_variant

    controller, interaction, depth = args.controller, args.interaction, args.depth
    variant = full_variant(controller)
    if variant is not None:
        controller, interaction, depth = variant.features, variant.interaction, variant.depth
    gain = args.gain if variant is None or variant.gain is None else variant.gain
    policy = make_policy(
        controller,
        args.env,
        gain=gain,
        model=args.model,
        interaction=interaction,
        depth=depth,
        policy_kwargs=dict(args.policy_kwargs),
    )
    env_kwargs = dict(args.env_kwargs)
    recorded = _trained_on(policy.path) if isinstance(policy, ModelPolicy) else None
    if recorded is not None and recorded[0] == args.env and recorded[1]:
        # the env it was trained on is gym.make(id, **its env_kwargs): yours override them
        env_kwargs = {**recorded[1], **env_kwargs}
        print(f"env_kwargs from the model's record: {recorded[1]} (yours override them)")
    if args.episodes_per_task is not None and args.episodes_per_task <= 0:
        raise ValueError(f"--episodes-per-task must be > 0, got {args.episodes_per_task}")
    # one env with these arguments and the policy's model, before any task
    check_env_policy(args.env, env_kwargs, policy, seed=args.seed)
    result = evaluate_policy(
        args.env,
        policy,
        args.episodes,
        seed=args.seed,
        env_kwargs=env_kwargs,
        progress=True,
        frames_of=0 if args.video is not None else None,  # the video shows episode 0
        episodes_per_task=args.episodes_per_task or EPISODES_PER_TASK,
        **backend_options(args),
    )
    summary = result.summary()
    summary["episode_success"] = [bool(e.success) for e in result.episodes]  # seed, seed + 1, ...
    if isinstance(policy, AnalyticPolicy):  # the law that ran, whatever it was named by
        from vsgym.controllers import gain_json

        summary.update(
            interaction=policy.interaction, depth=policy.depth, gain=gain_json(policy.gain)
        )
    title = args.controller
    if isinstance(policy, ModelPolicy):  # which model, in the JSON and the figure
        summary.update(model=str(policy.path), algo=policy.algorithm)
        title = f"{policy.algorithm} {policy.path.name}"
    print(
        f"{args.controller} on {args.env}: success {100 * summary['success_rate']:.1f} % "
        f"of {args.episodes} episodes; end reasons {summary['end_reasons']}\n"
        f"  final error (median): {1e3 * summary['final_translation_error_m']['median']:.2f} mm, "
        f"{summary['final_rotation_error_deg']['median']:.3f} deg; steps to converge "
        f"(median): {summary['steps_to_converge']['median']}"
    )
    if isinstance(policy, ModelPolicy):
        print(f"  model: {policy.path} ({policy.algorithm})")
        missing = object()
        if recorded is not None and (  # another env, or a training argument overridden
            recorded[0] != args.env
            or any(env_kwargs.get(k, missing) != v for k, v in recorded[1].items())
        ):
            print(
                f"  note: its record says it was trained on {recorded[0]} with env_kwargs "
                f"{recorded[1]}; this evaluation ran {args.env} with {env_kwargs}"
            )
    if args.json is not None:
        write_json(args.json, summary)
        print(f"  json: {args.json}")
    if args.out is not None:
        import gymnasium as gym

        from vsgym.io import save_figure
        from vsgym.plotting import plot_episodes

        env = gym.make(args.env, **env_kwargs)
        servo = getattr(env.unwrapped, "servo", env.unwrapped)  # the residual env's
        cam, dt = servo.camera0, servo.robot.dt
        env.close()
        eps = result.episodes
        fig = plot_episodes(
            [e.uv for e in eps],
            eps[0].uv_star,
            [e.pose_errors for e in eps],
            [e.success for e in eps],
            (cam.width, cam.height),
            dt=dt,
            title=f"{title} on {args.env}: {100 * result.success_rate:.0f} % success",
        )
        print(f"  figure: {save_figure(fig, Path(args.out) / 'evaluate.png', dpi=100)}")
    if args.video is not None:
        from vsgym.envs.video import write_video

        print(f"  video: {write_video(args.video, result.frames, fps=30)}")
    return 0
