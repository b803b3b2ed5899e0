"""Seconds of 3000 steps of ``PinholeServo-v0``, resets included, in four settings.

    python benchmarks/bench_step.py
    python benchmarks/bench_against.py REV benchmarks/bench_step.py   # REV against this tree

Velocity or kinematic control, each with PyBullet's IK of the starts or ``ik="newton"``,
with small (+-0.05) and uniform (+-1) random actions (the protocols of ``bench_envs.py``).
Prints ``RESULT <setting> <seconds>`` and ``DIGEST <setting> <hex>``, a digest of every
observation and reward: two revisions that agree on it roll out the same bits.
"""

import hashlib
import time

import gymnasium as gym
import numpy as np

import vsgym.envs  # noqa: F401

SETTINGS = {
    "velocity": {},
    "kinematic": {"control": "kinematic"},
    "velocity-newton": {"ik": "newton"},
    "kinematic-newton": {"control": "kinematic", "ik": "newton"},
}
PROTOCOLS = {"small": 0.05, "uniform": 1.0}


def main(steps: int = 3000) -> None:
    for name, kwargs in SETTINGS.items():
        for protocol, half in PROTOCOLS.items():
            env = gym.make("vsgym/PinholeServo-v0", **kwargs)
            env.reset(seed=0)
            actions = np.random.default_rng(0).uniform(-half, half, (steps, 6))
            digest = hashlib.sha256()
            t0 = time.perf_counter()
            for a in actions.astype(np.float32):
                obs, reward, terminated, truncated, _ = env.step(a)
                digest.update(obs.tobytes() + np.float64(reward).tobytes())
                if terminated or truncated:
                    env.reset()
            seconds = time.perf_counter() - t0
            env.close()
            print(f"RESULT {name}-{protocol} {seconds:.4f}")
            print(f"DIGEST {name}-{protocol} {digest.hexdigest()[:16]}")


if __name__ == "__main__":
    main()
