"""``vsgym evaluate``: analytic controllers as policies of the PyBullet servo envs."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path


def _kv(text: str) -> tuple[str, object]:
    """KEY=VALUE with VALUE a Python literal (number, string, bool, tuple), else a string."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--env-kwargs takes KEY=VALUE items, got {text!r}")
    key, value = text.split("=", 1)
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` sub-command."""
    p = sub.add_parser(
        "evaluate",
        help="run an analytic controller on a servo env (success rate, errors, figure, video)",
        description="Run an analytic controller as the policy of a PyBullet servo env for "
        "seeded episodes; print and save success rate, final pose errors and steps to "
        "converge, a figure of the trajectories and optionally a video. Needs the [envs] extra.",
    )
    p.add_argument("--env", required=True, help="an id of vsgym.envs.ENV_IDS")
    p.add_argument("--controller", default="sdelta", help="points, sdelta, it, ...")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--gain", type=float, default=1.0, help="lambda, 1/s")
    p.add_argument("--env-kwargs", nargs="*", type=_kv, default=[], metavar="KEY=VALUE")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--out", type=Path, default=None, help="folder for evaluate.png")
    p.add_argument(
        "--video", type=Path, default=None, help="video of the first episode (.mp4/.gif)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate, print the summary, write JSON, figure and video."""
    from vsgym.envs import SERVO_ENV_IDS as ENV_IDS
    from vsgym.envs.evaluation import evaluate_policy
    from vsgym.envs.policies import AnalyticPolicy
    from vsgym.io import write_json

    if args.env not in ENV_IDS:
        raise ValueError(f"--env must be one of {', '.join(ENV_IDS)}; got {args.env!r}")
    if args.episodes <= 0:
        raise ValueError(f"--episodes must be > 0, got {args.episodes}")
    policy = AnalyticPolicy(args.controller, gain=args.gain)
    env_kwargs = dict(args.env_kwargs)
    frames: list = []
    on_frame = None
    if args.video is not None:
        from vsgym.envs.video import grab_frame

        def on_frame(env, episode):
            if episode == 0:  # the video shows the first episode
                frames.append(grab_frame(env))

    result = evaluate_policy(
        args.env,
        policy,
        args.episodes,
        seed=args.seed,
        env_kwargs=env_kwargs,
        progress=True,
        on_frame=on_frame,
    )
    summary = result.summary()
    print(
        f"{args.controller} on {args.env}: success {100 * summary['success_rate']:.1f} % "
        f"of {args.episodes} episodes; end reasons {summary['end_reasons']}\n"
        f"  final error (median): {1e3 * summary['final_translation_error_m']['median']:.2f} mm, "
        f"{summary['final_rotation_error_deg']['median']:.3f} deg; steps to converge "
        f"(median): {summary['steps_to_converge']['median']}"
    )
    if args.json is not None:
        write_json(args.json, summary)
        print(f"  json: {args.json}")
    if args.out is not None:
        import gymnasium as gym

        from vsgym.io import save_figure
        from vsgym.plotting import plot_episodes

        env = gym.make(args.env, **env_kwargs)
        cam, dt = env.unwrapped.camera0, env.unwrapped.robot.dt
        env.close()
        eps = result.episodes
        fig = plot_episodes(
            [e.uv for e in eps],
            eps[0].uv_star,
            [e.pose_errors for e in eps],
            [e.success for e in eps],
            (cam.width, cam.height),
            dt=dt,
            title=f"{args.controller} on {args.env}: {100 * result.success_rate:.0f} % success",
        )
        print(f"  figure: {save_figure(fig, Path(args.out) / 'evaluate.png', dpi=100)}")
    if args.video is not None:
        from vsgym.envs.video import write_video

        print(f"  video: {write_video(args.video, frames, fps=30)}")
    return 0
