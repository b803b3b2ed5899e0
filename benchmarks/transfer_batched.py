"""Transfer check: PPO trained on the batched numpy env, evaluated on the PyBullet env.

    python benchmarks/transfer_batched.py [--env vsgym/PinholeServo-v0] [--minutes 2]
        [--n-envs 64] [--episodes 100] [--seed 0] [--json runs/transfer.json]

PPO (SB3, CPU; MLP 128x128, ``VecNormalize``, 64 sub-envs x 128 steps per update, batch
1024, 5 epochs) learns on ``--n-envs`` batched sub-envs (``vsgym.envs.sb3_vec``) until
``--timesteps`` or ``--minutes`` of wall time; the deterministic policy is then run on
the same ``--episodes`` held-out seeds (``EVAL_SEED`` + k, never a training seed) of
the batched env and of the PyBullet env with kinematic and with velocity control, and
the success rates are compared (the batched env starts where the PyBullet env starts
for the same seed). Wall times are printed beside them.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import vsgym.envs  # noqa: F401
from vsgym.io import write_json

EVAL_SEED = 10_000  # vsgym.training.train.EVAL_SEED


def evaluate_pybullet(policy, env_id, control, episodes, seed0=EVAL_SEED):
    """Success rate and mean episode length of ``policy(obs)`` on the PyBullet env."""
    env = gym.make(env_id, control=control)
    successes, lengths = [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed0 + k)
        terminated = truncated = False
        n = 0
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = env.step(policy(obs))
            n += 1
        successes.append(info["end_reason"] == "success")
        lengths.append(n)
    env.close()
    return float(np.mean(successes)), float(np.mean(lengths)), successes


def evaluate_batched(policy, env_id, episodes, seed0=EVAL_SEED):
    """The same held-out seeds on the batched env, one sub-env per seed, in one batch."""
    envs = gym.make_vec(
        env_id, num_envs=episodes, vectorization_mode="vector_entry_point",
        autoreset_mode="Disabled",
    )  # fmt: skip
    obs, _ = envs.reset(seed=seed0)
    done = np.zeros(episodes, bool)
    success = np.zeros(episodes, bool)
    lengths = np.zeros(episodes, int)
    while not done.all():
        obs, _, terminated, truncated, info = envs.raw_step(policy(obs))
        ended = (terminated | truncated) & ~done
        success[ended] = info["is_success"][ended]
        lengths[~done] += 1
        done |= ended
    return float(success.mean()), float(lengths.mean()), success.tolist()


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--env", default="vsgym/PinholeServo-v0")
    ap.add_argument("--n-envs", type=int, default=64)
    ap.add_argument("--minutes", type=float, default=2.0, help="wall-time budget of training")
    ap.add_argument("--timesteps", type=int, default=5_000_000)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-steps", type=int, default=128)
    ap.add_argument("--batch-size", type=int, default=1024)
    ap.add_argument("--n-epochs", type=int, default=5)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--ent-coef", type=float, default=0.0)
    ap.add_argument("--log-std-init", type=float, default=-1.0)
    ap.add_argument("--net", type=int, nargs="+", default=[128, 128], help="hidden layers")
    ap.add_argument(
        "--normalize",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="VecNormalize (observations and rewards; the policy sees normalized ones)",
    )
    ap.add_argument("--start-draws", default="exact", choices=("exact", "fast"))
    ap.add_argument("--save", default=None, help="save the model here (zip)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from vsgym.envs.sb3_vec import make_batched_vec_env

    torch.set_num_threads(1)

    class WallClock(BaseCallback):
        """Stop after ``seconds``; print the training episodes' success every 15 s."""

        def __init__(self, seconds):
            super().__init__()
            self.seconds, self.t0, self.next = seconds, time.perf_counter(), 15.0

        def _on_step(self):
            elapsed = time.perf_counter() - self.t0
            if elapsed > self.next:
                self.next += 15.0
                m = self.model
                success = np.mean(m.ep_success_buffer) if m.ep_success_buffer else 0.0
                length = np.mean([e["l"] for e in m.ep_info_buffer]) if m.ep_info_buffer else 0
                print(
                    f"  {elapsed:5.0f} s {m.num_timesteps:9d} steps: training success "
                    f"{100 * success:5.1f} %, length {length:.0f}",
                    flush=True,
                )
            return elapsed < self.seconds

    venv = VecMonitor(
        make_batched_vec_env(args.env, args.n_envs, seed=args.seed, start_draws=args.start_draws)
    )
    if args.normalize:
        venv = VecNormalize(venv, gamma=args.gamma)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        learning_rate=args.lr,
        gamma=args.gamma,
        ent_coef=args.ent_coef,
        policy_kwargs={"net_arch": list(args.net), "log_std_init": args.log_std_init},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=WallClock(60 * args.minutes))
    train_s = time.perf_counter() - t0
    if args.save:
        model.save(args.save)
        if args.normalize:
            venv.save(os.path.splitext(args.save)[0] + "-vecnormalize.pkl")

    def policy(obs):
        """The deterministic policy on raw observations (normalized as in training)."""
        if args.normalize:
            obs = venv.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]

    out = {"env": args.env, "args": vars(args), "train_seconds": train_s}
    out["timesteps"] = int(model.num_timesteps)
    print(f"PPO on batched {args.env}: {model.num_timesteps} steps in {train_s:.1f} s")
    t0 = time.perf_counter()
    out["batched"] = evaluate_batched(policy, args.env, args.episodes)
    print(
        f"  batched:   success {100 * out['batched'][0]:5.1f} %, "
        f"length {out['batched'][1]:.1f} ({time.perf_counter() - t0:.1f} s)"
    )
    for control in ("kinematic", "velocity"):
        t0 = time.perf_counter()
        out[control] = evaluate_pybullet(policy, args.env, control, args.episodes)
        print(
            f"  {control:9s}: success {100 * out[control][0]:5.1f} %, "
            f"length {out[control][1]:.1f} ({time.perf_counter() - t0:.1f} s)"
        )
    paired = np.array([out["batched"][2], out["kinematic"][2], out["velocity"][2]])
    print(f"  same outcome batched vs kinematic: {np.mean(paired[0] == paired[1]):.2f}")
    if args.json:
        write_json(args.json, out)


if __name__ == "__main__":
    main()
