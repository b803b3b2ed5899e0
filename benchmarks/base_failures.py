"""How an analytic base fails: each failed episode of the base alone, classified.

Runs a residual env's base controller (the zero correction; ``--controller`` a variant,
e.g. tuned: ``points/current/constant@24``) on seeded episodes and sorts its failures:

- ``lost at the start``: a point leaves the image within the first 10 steps (the first
  motion, before the loop has closed: a gain question);
- ``lost later``: a point leaves the image afterwards (the path through the image);
- ``joint limit``: the episode ends at a joint limit;
- time-outs: ``held at a joint limit`` (the arm is at a limit at the horizon); within
  1 cm and 2 deg of the goal, ``slow near the goal`` (still converging: a slow mode of Q
  that the gain cannot speed up without making the fast ones unstable); farther,
  ``stalled`` (a base action below 1e-3: L_hat^+ e = 0 away from the goal, a local
  minimum) or ``moving, no convergence`` (the loop does not close).

    python benchmarks/base_failures.py --env vsgym/ResidualServoMalis7-v0 \\
        --controller points/current/constant@24 --env-kwargs pp_error=120 --json f.json
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import gymnasium as gym
import numpy as np

import vsgym.envs  # noqa: F401  (registers the ids)
from vsgym.commands.evaluate import _kv
from vsgym.controllers.variants import parse_variant
from vsgym.envs.evaluation import run_episode
from vsgym.envs.policies import ZeroAction
from vsgym.io import write_json
from vsgym.training.train import TEST_SEED

START_STEPS = 10
"""A point lost within this many steps is lost at the start."""
STALLED_ACTION = 1e-3
"""A base action below this norm (unit actions) does not move the camera."""
NEAR_M, NEAR_DEG = 0.01, 2.0
"""A time-out this close to the goal is a slow convergence (success: 2 mm, 0.5 deg)."""


def classify(trace: list[dict], at_limit: bool) -> dict:
    """The failure kind of one episode from its infos (None for a success)."""
    last = trace[-1]
    steps = len(trace) - 1
    reason = last.get("end_reason")
    if last.get("is_success"):
        kind = None
    elif reason == "lost_features":
        kind = "lost at the start" if steps <= START_STEPS else "lost later"
    elif reason is not None:
        kind = reason.replace("_", " ")
    elif at_limit:
        kind = "held at a joint limit"
    elif last["pose_error_m"] < NEAR_M and last["rotation_error_deg"] < NEAR_DEG:
        kind = "slow near the goal"
    elif np.linalg.norm(last["base_action"]) < STALLED_ACTION:
        kind = "stalled"
    else:
        kind = "moving, no convergence"
    return {
        "kind": kind,
        "steps": steps,
        "pose_error_m": float(last["pose_error_m"]),
        "rotation_error_deg": float(last["rotation_error_deg"]),
        "base_action_norm": float(np.linalg.norm(last["base_action"])),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", required=True, help="a residual env id")
    p.add_argument("--controller", required=True, help="the base: a variant name")
    p.add_argument("--env-kwargs", nargs="*", type=_kv, default=[])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=TEST_SEED)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    variant = parse_variant(args.controller)
    kwargs = {**dict(args.env_kwargs), **variant.env_kwargs()}
    env = gym.make(args.env, **kwargs)
    rows = []
    for k in range(args.episodes):
        trace = run_episode(env, ZeroAction(), args.seed + k)
        row = classify(trace, env.unwrapped.robot.at_joint_limit())
        rows.append({"seed": args.seed + k, **row})
    env.close()
    kinds = collections.Counter(r["kind"] or "success" for r in rows)
    print(f"{args.controller} on {args.env} {dict(args.env_kwargs)}, seeds {args.seed}+:")
    for kind, n in kinds.most_common():
        print(f"  {kind:24s} {n:4d}")
    if args.json:
        doc = {"env": args.env, "controller": args.controller, "env_kwargs": kwargs,
               "seed": args.seed, "counts": dict(kinds), "episodes": rows}  # fmt: skip
        write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
