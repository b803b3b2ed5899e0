"""The README's zoom table from a `vsgym study zoom` JSON (Markdown, one row per policy).

Success with its Wilson 95 % interval, median final errors with their bootstrap
intervals, the cost (tuning or training episodes), and the paired comparison with the
best rule: exact McNemar (episodes only the rule wins / only this policy wins, p) and
the paired bootstrap of the median error difference; then the mean ± std of each group
of learned models.

    python benchmarks/zoom_table.py runs/zoom-track-study2/zoom.json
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("json", type=Path, help="a `vsgym study zoom --json` file")
    args = p.parse_args(argv)
    print("\n".join(rows(json.loads(args.json.read_text(encoding="utf-8")))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
