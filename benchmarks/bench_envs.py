"""Env steps per second through ``gym.make``, beside panda-gym's PandaReach-v3 in the same
run, and the memory growth over a long run.

    python benchmarks/bench_envs.py [--steps 2000] [--repeats 3] [--memory-steps 100000]
        [--no-detected]

Two protocols, resets included in both: "small", actions uniform in +-0.05 (a policy
near the goal; episodes run to the horizon), and "uniform", actions uniform in +-1 (the
start of RL training; episodes end early, so resets weigh more). The feature env runs
with velocity control (motors and physics) and with ``control="kinematic"``, each with
the default inverse kinematics of the starts and with ``ik="newton"`` (faster resets).

Needs panda-gym in the same environment (``make bench`` builds .venv-bench with it).
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import vsgym.envs  # noqa: F401

MODES = {
    "features/true (pinhole)": ("vsgym/PinholeServo-v0", {}),
    "features/true, kinematic": ("vsgym/PinholeServo-v0", {"control": "kinematic"}),
    "features/true, ik=newton": ("vsgym/PinholeServo-v0", {"ik": "newton"}),
    "kinematic, ik=newton": ("vsgym/PinholeServo-v0", {"control": "kinematic", "ik": "newton"}),
    "pinhole 128x128 detected": ("vsgym/PinholeServo-v0", {"feature_source": "detected"}),
    "fisheye 640x480 detected": ("vsgym/FisheyeServo-v0", {"feature_source": "detected"}),
}
PROTOCOLS = {"small": 0.05, "uniform": 1.0}
"""Half-width of the uniform action distribution of each protocol."""


def interleaved_rates(specs, steps, protocol="small", seed=0, repeats=3):
    """Best steps/s over ``repeats`` rounds of each env of ``specs`` ({name: (id, kwargs, n)}).

    Each round times every env once, in turn, so that a change of the machine's load
    during the benchmark reaches every env alike (a shared 2-core machine swings 2x in
    minutes). Each timing is ``n`` random actions of ``protocol``, resets included.
    """
    half = PROTOCOLS[protocol]
    runs = {}
    for name, (env_id, kwargs, n) in specs.items():
        env = gym.make(env_id, **kwargs)
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        runs[name] = (
            env,
            rng.uniform(-half, half, (n,) + env.action_space.shape).astype(np.float32),
        )
    best = dict.fromkeys(specs, 0.0)
    for _ in range(repeats):
        for name, (env, actions) in runs.items():
            t0 = time.perf_counter()
            for a in actions:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()
            best[name] = max(best[name], len(actions) / (time.perf_counter() - t0))
    for env, _ in runs.values():
        env.close()
    return best


def steps_per_second(env_id, kwargs, steps, protocol="small", seed=0, repeats=3):
    """Best of ``repeats`` timings of ``steps`` random actions of ``protocol``, resets included."""
    return interleaved_rates({0: (env_id, kwargs, steps)}, steps, protocol, seed, repeats)[0]


def rss_mb():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096 / 2**20


def memory_growth(steps):
    env = gym.make("vsgym/PinholeServo-v0")
    env.reset(seed=0)
    a = np.zeros(6, np.float32)
    rss0 = None
    for k in range(steps):
        _, _, term, trunc, _ = env.step(a + np.float32(0.02 * np.sin(k / 10)))
        if term or trunc or k % 300 == 299:
            env.reset()
        if k == 1000:
            rss0 = rss_mb()
    rss1 = rss_mb()
    env.close()
    return rss0, rss1


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--memory-steps", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3, help="interleaved timing rounds")
    ap.add_argument(
        "--no-detected", action="store_true", help="skip the rendered (detected) feature envs"
    )
    args = ap.parse_args()
    import panda_gym  # noqa: F401

    from vsgym.envs.render import PinholeRenderer

    for protocol, half in PROTOCOLS.items():
        print(f"actions uniform in +-{half} ({protocol}), resets included:")
        specs = {"PandaReach-v3 (panda-gym)": ("PandaReach-v3", {}, args.steps)}
        for name, (eid, kw) in MODES.items():
            if "detected" in name and (protocol != "small" or args.no_detected):
                continue  # rendering dominates there whatever the actions
            specs[name] = (eid, kw, args.steps if "true" in name else max(200, args.steps // 10))
        rates = interleaved_rates(specs, args.steps, protocol, repeats=args.repeats)
        panda = rates.pop("PandaReach-v3 (panda-gym)")
        print(f"  {'PandaReach-v3 (panda-gym)':28s} {panda:8.0f} steps/s")
        for name, rate in rates.items():
            print(f"  {name:28s} {rate:8.0f} steps/s   {rate / panda:5.2f}x PandaReach")
        kin, vel = rates["features/true, kinematic"], rates["features/true (pinhole)"]
        print(f"  kinematic vs velocity control: {kin / vel:.2f}x")
    print(f"renderer: {getattr(PinholeRenderer, 'last_backend', 'tiny')}")
    if args.memory_steps:
        r0, r1 = memory_growth(args.memory_steps)
        print(
            f"memory over {args.memory_steps} steps with resets: {r0:.1f} MB -> {r1:.1f} MB "
            f"({100 * (r1 / r0 - 1):+.2f} %)"
        )


if __name__ == "__main__":
    main()
