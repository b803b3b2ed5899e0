"""The README's zoom table from a `vsgym study zoom` JSON (Markdown, one row per policy).

Success with its Wilson 95 % interval, median final errors with their bootstrap
intervals, the cost (tuning or training episodes), and the paired comparison with the
best rule: exact McNemar (episodes only the rule wins / only this policy wins, p) and
the paired bootstrap of the median error difference; then the mean ± std of each group
of learned models.

    python benchmarks/zoom_table.py runs/zoom-track-study2/zoom.json
    python benchmarks/zoom_table.py A.json B.json [--reference LABEL]

Several JSONs of the same env and seeds make one table: the episodes are seeded and every
policy deterministic, so rows of separate studies pair episode by episode as rows of one
study do. Every row is then paired against the best rule of them all (or ``--reference``),
as ``vsgym study zoom`` pairs its own (a tie on success goes to the lower median error);
a policy twice (the same kind and the same episodes, bit for bit) is kept once, as it
comes first, and a label that two different rows share gets its file's name.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _ci(values) -> str:
    return f"[{values[0]:.2f}, {values[1]:.2f}]"


def rows(doc: dict) -> list[str]:
    """The table's lines."""
    out = [
        "| policy | cost | success (95 % CI) | final translation error, median (95 % CI) "
        "| final rotation error, median | paired against the best rule |",
        "|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        ci = r["success_rate_ci95"]
        t, rot = r["final_translation_error_mm"], r["final_rotation_error_deg"]
        cost = r.get("cost", {})
        cost_text = "-" if not cost.get("value") else f"{cost['value']} {cost['unit']}"
        v = r.get("vs_reference", {})
        if v.get("reference") == r["label"]:
            paired = "the reference"
        elif v:
            d = v.get("final_translation_error_mm_difference")
            paired = f"{v['reference_only']} / {v['this_only']}, p = {v['mcnemar_p']:.2g}"
            if d is not None:
                paired += f"; {d['estimate']:+.2f} mm {_ci(d['ci95'])}"
        else:
            paired = ""
        out.append(
            f"| {r['label']} | {cost_text} | {100 * r['success_rate']:.1f} % "
            f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}] | {t['median']:.2f} mm {_ci(t['ci95'])} "
            f"| {rot['median']:.3f} deg | {paired} |"
        )
    for group, m in doc.get("learned_summary", {}).items():
        sr, t = m["success_rate"], m["median_final_translation_error_mm"]
        out.append(
            f"| {group}: mean ± std over {len(m['labels'])} models | | "
            f"{100 * sr['mean']:.1f} ± {100 * sr['std']:.1f} % | {t['mean']:.2f} ± "
            f"{t['std']:.2f} mm | | |"
        )
    return out


def merged(docs: dict[str, dict], reference: str | None = None) -> dict:
    """One study document of the rows of several (same env and seeds), paired anew.

    Raises:
        ValueError: studies of other envs or seeds, or an unknown ``reference`` label.
    """
    import numpy as np

    from vsgym.commands.zoom_study import LEARNED, _learned_summary
    from vsgym.stats import paired_against

    first = next(iter(docs.values()))
    out, seen = [], {}
    for name, doc in docs.items():
        if (doc["env"], doc["seeds"]) != (first["env"], first["seeds"]):
            raise ValueError(
                f"{name}: {doc['env']} seeds {doc['seeds']} do not pair with "
                f"{first['env']} seeds {first['seeds']}"
            )
        for row in doc["rows"]:
            # the same policy twice: the same kind, the same episodes bit for bit (a model
            # saved twice by two runs, a rule in two studies)
            key = (row["policy"], tuple(row["successes"]),
                   tuple(row["final_translation_errors_mm"]))  # fmt: skip
            if key in seen:
                continue
            row = dict(row)
            if any(r["label"] == row["label"] for r in out):
                row["label"] = f"{row['label']} [{name}]"
            seen[key] = row
            out.append(row)
    rules = [r for r in out if r["policy"] not in LEARNED]
    if reference is not None:
        ref = next((r for r in out if r["label"] == reference), None)
        if ref is None:
            raise ValueError(f"no row {reference!r}; rows: {[r['label'] for r in out]}")
    else:
        ref = max(  # ties: the lower median final error
            rules, key=lambda r: (r["success_rate"], -r["final_translation_error_mm"]["median"])
        )
    paired_against(out, ref, np.random.default_rng(1))
    groups = dict.fromkeys(r["group"] for r in out if r.get("group"))
    summary = {g: s for g in groups if (s := _learned_summary(out, g)) is not None}
    return {**first, "rows": out, "learned_summary": summary}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("json", type=Path, nargs="+", help="`vsgym study zoom --json` files")
    p.add_argument("--reference", help="the label of the row to pair against (default: "
                   "the best rule by success)")  # fmt: skip
    args = p.parse_args(argv)
    docs = {path.stem if path.stem != "zoom" else path.parent.name:
            json.loads(path.read_text(encoding="utf-8")) for path in args.json}  # fmt: skip
    if len(docs) != len(args.json):
        raise ValueError(f"two files of the same name: {[str(p) for p in args.json]}")
    doc = (
        docs[next(iter(docs))]
        if len(docs) == 1 and args.reference is None
        else merged(docs, args.reference)
    )
    print("\n".join(rows(doc)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
