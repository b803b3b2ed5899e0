"""Speed-up of the local process pool and of Ray over one worker, in one run.

    python benchmarks/bench_parallel.py                 # evaluation + convergence study
    python benchmarks/bench_parallel.py --episodes 40 --json runs/bench_parallel.json

1. A PyBullet-in-the-loop evaluation, the work of
   ``vsgym evaluate --env vsgym/PinholeServo-v0 --controller sdelta --episodes 40
   --env-kwargs feature_source=detected``: rendering, blob detection and the arm's
   physics at every step; run in-process (one worker), on a local pool of 2 workers, on
   a local Ray of 2 CPUs started by the call (what ``--backend ray`` does without an
   address) and on a Ray that is already up (``--address auto`` on a running cluster).
2. Tahri's Table I convergence study (3 feature sets x 600 runs), 1 vs 2 local workers.

Every timing includes what a user waits for: pool start (spawn, imports), Ray start when
the call starts it, the tasks, the gathering. The results of every backend are checked
identical (timing fields aside). The machine's load average and its two-process scaling
(a pure-Python loop alone and two at once, ``cpu_scaling``) are recorded before and
after: on a shared machine the ratios only mean something when it is idle.
"""

from __future__ import annotations

import argparse
import os
import time


def _cpu() -> tuple[float, float]:
    """CPU seconds of this process and of its reaped children (the pool's workers)."""
    import resource

    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _cpu_timed(fn):
    """(wall, CPU of this process, CPU of the children) of fn()."""
    c0 = _cpu()
    wall, out = _timed(fn)
    c1 = _cpu()
    return wall, c1[0] - c0[0], c1[1] - c0[1], out


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t0


def cpu_scaling(n: int = 20_000_000) -> dict:
    """What the machine gives two processes right now: a pure-Python loop alone, then
    two copies at once; 2 x alone / together is the best speed-up any 2-worker run
    could reach at this moment (2.0 on an idle 2-core machine)."""
    import multiprocessing

    alone = _spin(n)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])  # the processes are up before timing
        t0 = time.perf_counter()
        pool.map(_spin, [n, n])
        together = time.perf_counter() - t0
    return {"alone_s": alone, "two_at_once_s": together, "available": 2 * alone / together}


def bench_evaluate(episodes: int, repeats: int) -> dict:
    from vsgym.envs.evaluation import evaluate_policy
    from vsgym.envs.policies import AnalyticPolicy

    kwargs = {"feature_source": "detected"}

    def run(**backend):
        summary = evaluate_policy(
            "vsgym/PinholeServo-v0",
            AnalyticPolicy("sdelta"),
            episodes,
            seed=0,
            env_kwargs=kwargs,
            **backend,
        ).summary()
        summary.pop("seconds")
        return summary

    import ray

    rows: dict[str, list[float]] = {"local-1": [], "local-2": [], "ray-2": [], "ray-2-up": []}
    results = {}
    cpu: dict[str, list] = {"local-1": [], "local-2": []}
    for _ in range(repeats):  # interleaved, so a change of load hits every variant alike
        for name, backend in (
            ("local-1", {"workers": 1}),
            ("local-2", {"workers": 2}),
            ("ray-2", {"backend": "ray", "workers": 2}),
        ):
            if name in cpu:
                seconds, mine, kids, results[name] = _cpu_timed(lambda b=backend: run(**b))
                cpu[name].append((mine, kids))
            else:
                seconds, results[name] = _timed(lambda b=backend: run(**b))
            rows[name].append(seconds)
        ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
        try:
            seconds, results["ray-2-up"] = _timed(lambda: run(backend="ray", workers=2))
            rows["ray-2-up"].append(seconds)
        finally:
            ray.shutdown()
    same = all(r == results["local-1"] for r in results.values())
    best = {k: min(v) for k, v in rows.items()}
    # On a loaded machine the wall clock says little; the CPU seconds of each worker do:
    # on an idle machine the run lasts about as long as its busiest worker's CPU time
    # (this process and its one child here), so this ratio estimates the idle speed-up.
    one = min(m for m, _ in cpu["local-1"])
    two = min(max(m, k) for m, k in cpu["local-2"])
    return {
        "work": f"vsgym evaluate PinholeServo-v0 sdelta detected, {episodes} episodes",
        "cpu_seconds_local_1": one,
        "cpu_seconds_local_2_per_worker": cpu["local-2"],
        "idle_speedup_estimate_local_2": one / two,
        "success_rate": results["local-1"]["success_rate"],
        "seconds": rows,
        "best_seconds": best,
        "speedup_vs_local_1": {k: best["local-1"] / v for k, v in best.items()},
        "identical_results": same,
    }


def bench_convergence(runs: int, repeats: int) -> dict:
    from vsgym.commands._common import make_camera
    from vsgym.controllers.studies.convergence import convergence_study
    from vsgym.targets import get_target

    camera, target = make_camera("pinhole", size=800), get_target("square")
    rows: dict[str, list[float]] = {"local-1": [], "local-2": []}
    results = {}
    for _ in range(repeats):
        for name, workers in (("local-1", 1), ("local-2", 2)):
            seconds, res = _timed(
                lambda w=workers: convergence_study(target, camera, runs=runs, workers=w)
            )
            rows[name].append(seconds)
            results[name] = (res.rates, res.failures)
    best = {k: min(v) for k, v in rows.items()}
    return {
        "work": f"Tahri Table I, square, 3 feature sets x {runs} runs",
        "rates": results["local-1"][0],
        "seconds": rows,
        "best_seconds": best,
        "speedup_vs_local_1": {k: best["local-1"] / v for k, v in best.items()},
        "identical_results": results["local-1"] == results["local-2"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--runs", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=1, help="best of N, interleaved")
    parser.add_argument("--skip-convergence", action="store_true")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread per worker everywhere
    report = {"cpus": os.cpu_count(), "load_average_before": os.getloadavg()}
    report["cpu_scaling_before"] = cpu_scaling()
    report["evaluate"] = bench_evaluate(args.episodes, args.repeats)
    if not args.skip_convergence:
        report["convergence"] = bench_convergence(args.runs, args.repeats)
    report["load_average_after"] = os.getloadavg()
    report["cpu_scaling_after"] = cpu_scaling()
    for part in ("evaluate", "convergence"):
        if part not in report:
            continue
        r = report[part]
        print(f"{r['work']} (identical results: {r['identical_results']})")
        for name, seconds in r["best_seconds"].items():
            print(f"  {name:9s} {seconds:7.1f} s   x{r['speedup_vs_local_1'][name]:.2f}")
        if "idle_speedup_estimate_local_2" in r:
            print(
                f"  CPU seconds: 1 worker {r['cpu_seconds_local_1']:.1f}; 2 workers (this "
                f"process, child) {r['cpu_seconds_local_2_per_worker']}: idle-machine "
                f"estimate x{r['idle_speedup_estimate_local_2']:.2f}"
            )
    print(
        f"load average (1, 5, 15 min) before {report['load_average_before']}, "
        f"after {report['load_average_after']} on {report['cpus']} CPUs; two-process "
        f"scaling of a pure loop before x{report['cpu_scaling_before']['available']:.2f}, "
        f"after x{report['cpu_scaling_after']['available']:.2f} (x2.00 when idle)"
    )
    if args.json:
        from vsgym.io import write_json

        write_json(args.json, report)
        print(f"json: {args.json}")


if __name__ == "__main__":
    main()
