"""Full Table I of Tahri 2010 (600 runs, sdelta / it / points, perfect and noisy), batched
vs the same work one run at a time, as a ratio measured in one process.

    python benchmarks/bench_convergence.py [--runs 600] [--sample N]

``--sample N`` times only the first N runs one at a time and scales the time by
runs / N (a quick estimate); by default the whole table is run both ways.
"""

import argparse
import time

from vsgym.commands._common import make_camera
from vsgym.controllers.studies.convergence import convergence_study
from vsgym.targets import get_target

FEATURES = ["sdelta", "it", "points"]


def table(runs, one_by_one):
    t0 = time.perf_counter()
    rows = [
        convergence_study(
            get_target("square"),
            make_camera("pinhole"),
            FEATURES,
            runs=runs,
            seed=0,
            noisy=noisy,
            one_by_one=one_by_one,
        )
        for noisy in (False, True)
    ]
    return time.perf_counter() - t0, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=600)
    ap.add_argument("--sample", type=int, default=None)
    args = ap.parse_args()
    t_batch, rows = table(args.runs, one_by_one=False)
    n_single = args.sample or args.runs
    t_single, _ = table(n_single, one_by_one=True)
    t_single *= args.runs / n_single
    for r in rows:
        print(
            ("noisy  " if r.noisy else "perfect"),
            {k: f"{100 * v:.2f} %" for k, v in r.rates.items()},
        )
    note = f" (estimated from {n_single} runs)" if args.sample else ""
    print(f"Table I, {args.runs} runs x 3 feature sets x 2 rows")
    print(f"  batched:          {t_batch:7.1f} s")
    print(f"  one run at a time: {t_single:7.1f} s{note}")
    print(f"  speed-up of batching: {t_single / t_batch:.1f}x")


if __name__ == "__main__":
    main()
