"""Wall time of Table I (both rows, 6 x 600 runs, batched) and of the ``bench_freecam``
workload per run-iteration, as ``RESULT`` lines for ``bench_against.py``, and a digest of
Table I's outcome (rates, failure counts, median iterations) as a ``DIGEST`` line.

    python benchmarks/time_table1.py [--repeats 3]

Uses only what every revision has (``convergence_study``, ``run_servo``), so that
``bench_against.py`` can run it on older trees.
"""

import argparse
import hashlib
import json
import time

import numpy as np
from bench_freecam import workload

from vsgym.commands._common import make_camera
from vsgym.controllers.studies.convergence import convergence_study
from vsgym.freecam import run_servo
from vsgym.targets import get_target


def table1() -> tuple[float, str]:
    """Seconds for Table I, and a digest of what its two rows report."""
    t0 = time.perf_counter()
    rows = [
        convergence_study(
            get_target("square"),
            make_camera("pinhole"),
            ["sdelta", "it", "points"],
            runs=600,
            seed=0,
            noisy=noisy,
        )  # fmt: skip
        for noisy in (False, True)
    ]
    seconds = time.perf_counter() - t0
    outcome = [[r.rates, r.failures, r.median_iterations] for r in rows]
    return seconds, hashlib.sha256(json.dumps(outcome, sort_keys=True).encode()).hexdigest()[:16]


def per_run_iteration(repeats: int) -> float:
    """Seconds per run-iteration of ``bench_freecam``'s 200 batched IBVS runs (best)."""
    ctrl, cam, tgt, starts = workload(200)
    n = run_servo(ctrl, cam, tgt, starts, max_iter=300, record=False).iterations.sum()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_servo(ctrl, cam, tgt, starts, max_iter=300, record=False)
        best = min(best, time.perf_counter() - t0)
    return best / n


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"RESULT run-iteration {per_run_iteration(args.repeats):.6g}", flush=True)
    seconds, digest = table1()
    print(f"RESULT table1 {seconds:.4g}", flush=True)
    print(f"DIGEST table1 {digest}", flush=True)


if __name__ == "__main__":
    main()
