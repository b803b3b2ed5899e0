"""Env steps per second, as ratios measured in one run: the batched numpy env at N = 1, 64
and 1024 sub-envs, the PyBullet env (velocity and kinematic control) and panda-gym's
PandaReach-v3, each with small actions and with uniform random actions (resets included);
the batched env also at N = 1024 with ``start_draws="fast"``.

    python benchmarks/bench_batched.py [--steps 2000] [--repeats 3] [--json runs/bench.json]

A protocol is one sequence of actions: "small", uniform in +-0.05 (the README's env
benchmark), or "uniform", uniform in the whole action box as at the start of RL training,
where episodes end (and resets cost) often. An episode that ends is reset (the batched
env resets its sub-envs itself). Each rate is the best of ``--repeats`` timings.
Needs panda-gym in the same environment (``make bench`` builds .venv-bench with it).
"""

import argparse
import os
import time

import gymnasium as gym
import numpy as np
from bench_envs import PROTOCOLS, steps_per_second  # the same single-env protocol

import vsgym.envs  # noqa: F401
from vsgym.io import write_json

ENV_ID = "vsgym/PinholeServo-v0"
SIZES = (1, 64, 1024)


def batched_rate(n, scale, steps, repeats, seed=0, **kwargs):
    """Sub-env steps/s of ``gym.make_vec(..., num_envs=n)`` (autoreset), best of ``repeats``."""
    envs = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    envs.reset(seed=seed)
    calls = max(20, steps // n)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-scale, scale, (calls,) + envs.action_space.shape).astype(np.float32)
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in actions:
            envs.step(a)
        best = max(best, calls * n / (time.perf_counter() - t0))
    envs.close()
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=2000, help="steps per timing (single envs)")
    ap.add_argument("--batched-steps", type=int, default=100_000, help="sub-env steps (N=1024)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None, help="also write the rates and ratios here")
    args = ap.parse_args()
    import panda_gym  # noqa: F401

    out = {"load_average": os.getloadavg(), "rates": {}, "ratios": {}}
    rates = out["rates"]
    for proto, scale in PROTOCOLS.items():
        rates[f"panda/{proto}"] = steps_per_second(
            "PandaReach-v3", {}, args.steps, proto, repeats=args.repeats
        )
        for control in ("velocity", "kinematic"):
            rates[f"pybullet-{control}/{proto}"] = steps_per_second(
                ENV_ID, {"control": control}, args.steps, proto, repeats=args.repeats
            )
        for n in SIZES:
            steps = args.steps if n == 1 else max(args.steps, args.batched_steps * n // 1024)
            rates[f"batched-{n}/{proto}"] = batched_rate(n, scale, steps, args.repeats)
        rates[f"batched-1024-fast/{proto}"] = batched_rate(
            1024, scale, args.batched_steps, args.repeats, start_draws="fast"
        )
    ratios = out["ratios"]
    print(f"steps/s of {ENV_ID} (true features) and PandaReach-v3, load {out['load_average']}")
    for proto in PROTOCOLS:
        panda = rates[f"panda/{proto}"]
        kin, vel = rates[f"pybullet-kinematic/{proto}"], rates[f"pybullet-velocity/{proto}"]
        print(f"\n{proto} actions (+-{PROTOCOLS[proto]}), resets included")
        print(f"  {'PandaReach-v3':28s} {panda:10,.0f}")
        for name, rate in (("PyBullet velocity", vel), ("PyBullet kinematic", kin)):
            ratios[f"{name}/{proto} vs panda"] = rate / panda
            print(f"  {name:28s} {rate:10,.0f}   {rate / panda:7.2f}x PandaReach")
        ratios[f"kinematic vs velocity/{proto}"] = kin / vel
        print(f"  kinematic / velocity: {kin / vel:.2f}x")
        for n in (*SIZES, "1024-fast"):
            rate = rates[f"batched-{n}/{proto}"]
            name = "batched N=1024, fast starts" if n == "1024-fast" else f"batched N={n}"
            ratios[f"{name}/{proto} vs panda"] = rate / panda
            ratios[f"{name}/{proto} vs kinematic"] = rate / kin
            print(
                f"  {name:28s} {rate:10,.0f}   {rate / panda:7.1f}x PandaReach"
                f"   {rate / kin:6.1f}x kinematic   {rate / vel:6.1f}x velocity"
            )
    if args.json:
        write_json(args.json, out)


if __name__ == "__main__":
    main()
