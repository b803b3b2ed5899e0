"""A timing of this tree against another revision's, alternated in one run.

    python benchmarks/bench_against.py REV SCRIPT [--repeats 3] [-- SCRIPT_ARGS...]

REV (a commit, a tag) is exported with ``git archive`` into a temporary folder laid out
as the installed package (``[tool.setuptools.package-dir]``: ``vsgym/`` with
``controllers``, ``envs`` and ``training`` inside), and SCRIPT runs ``--repeats`` times
with each tree in turn, REV first (``PYTHONPATH`` puts REV's package ahead of this
checkout's editable install). SCRIPT prints lines ``RESULT <name> <seconds>``; the best
of each name and tree, and their ratio, are printed. Lines ``DIGEST <name> <value>`` (a
digest of what the timed work computed) are compared: the trees must agree on them.
Alternating makes a change of the machine's load reach both trees alike (a shared 2-core
machine swings 2x in minutes).

Example, Table I before and after a change::

    python benchmarks/bench_against.py 27f9626 benchmarks/time_table1.py
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SUBPACKAGES = ("controllers", "envs", "training")
"""Top-level folders installed as ``vsgym.<name>`` (pyproject's package-dir)."""


def export(rev: str, dest: Path) -> Path:
    """REV's sources as an importable ``vsgym`` package under ``dest``; returns ``dest``."""
    src = dest / "src"
    src.mkdir()
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    pkg = dest / "pkg"
    pkg.mkdir()
    (src / "vsgym").rename(pkg / "vsgym")
    for name in SUBPACKAGES:
        (src / name).rename(pkg / "vsgym" / name)
    return pkg


def timings(script: str, args: list[str], pythonpath: str | None) -> tuple[dict, dict]:
    """SCRIPT's ``RESULT`` timings {name: seconds} and ``DIGEST`` values {name: text}."""
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    out = subprocess.run(
        [sys.executable, script, *args], env=env, cwd=tempfile.gettempdir(),
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    found = {
        kind: dict(re.findall(rf"^{kind} (\S+) (\S+)$", out, re.M)) for kind in ("RESULT", "DIGEST")
    }
    return {k: float(v) for k, v in found["RESULT"].items()}, found["DIGEST"]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("rev")
    ap.add_argument("script")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("script_args", nargs="*")
    args = ap.parse_args()
    script = str(Path(args.script).resolve())
    best = {"before": {}, "after": {}}
    digests = {"before": set(), "after": set()}
    with tempfile.TemporaryDirectory() as tmp:
        pkg = str(export(args.rev, Path(tmp)))
        for r in range(args.repeats):
            for label, path in (("before", pkg), ("after", None)):
                times, digest = timings(script, args.script_args, path)
                digests[label].update(digest.items())
                for name, t in times.items():
                    best[label][name] = min(t, best[label].get(name, float("inf")))
                    print(f"round {r + 1} {label:6s} {name}: {t:.4g} s", flush=True)
    print(f"best of {args.repeats}, {args.rev} (before) against this tree (after):")
    for name, t in best["after"].items():
        t0 = best["before"].get(name, float("nan"))
        print(f"  {name}: {t0:.4g} s -> {t:.4g} s   {t0 / t:.2f}x")
    if digests["before"] or digests["after"]:
        same = digests["before"] == digests["after"]
        print(
            "digests:",
            "the same" if same else f"DIFFER {sorted(digests['before'] ^ digests['after'])}",
        )


if __name__ == "__main__":
    main()
