"""The README's per-target region table from `vsgym study robustness-learned` JSONs.

One column per map (a target in or out of its training box), one row per analytic
variant, the best single variant (chosen on training seeds), the per-cell envelope and
each learned kind (mean ± std over its models, with what it keeps of the best single
variant's region and adds to it). A cell is one map cell with success >= the study's
threshold (90 %).

    python benchmarks/region_table.py "tahri6, box=runs/i13/maps/tahri6-box-variants.json" ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _cells(success, threshold: float) -> int:
    return int((np.asarray(success) >= threshold).sum())


def column(doc: dict) -> dict[str, str]:
    """Row name -> the text of one map's cell."""
    table, n = doc["table"], doc["grid"] ** 2
    threshold = table["threshold"]
    out: dict[str, str] = {}
    variants = doc.get("variants")
    if variants is None:
        raise ValueError("a map without --variants has no best single variant or envelope")
    trained = {r["variant"]: r["success_rate"] for r in variants["selection"]["ranking"]}
    for name, success in variants["success"].items():
        out[f"`{name}`"] = f"{_cells(success, threshold)} ({trained[name]:.0%})"
    best = variants["best"]
    out["best single (chosen on training seeds)"] = (
        f"{table['policies']['best-analytic']['cells']} (`{best}`)"
    )
    out["envelope over the variants"] = str(table["policies"]["envelope"]["cells"])
    seeds = table.get("seeds", {})
    for kind in ("residual", "rl"):
        s = seeds.get(kind)
        if s is not None and len(s["models"]) > 1:
            keep = s["contains_reference"]["best-analytic"]
            out[kind] = (
                f"{s['cells']['mean']:.1f} ± {s['cells']['std']:.1f} ({len(s['models'])} "
                f"seeds); keeps {100 * keep['mean']:.0f} ± {100 * keep['std']:.0f} %, adds "
                f"{100 * s['extension']['best-analytic']['mean']:.0f} %"
            )
        elif kind in table["policies"]:
            cmp = table["comparisons"][kind]["best-analytic"]
            keep = cmp["contains_reference"]
            out[kind] = (
                f"{table['policies'][kind]['cells']} (1 model); keeps "
                f"{'-' if keep is None else f'{100 * keep:.0f} %'}, adds {cmp['added_cells']}"
            )
    out["cells in the map"] = str(n)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("maps", nargs="+", help='"COLUMN TITLE=PATH.json" per map')
    args = p.parse_args(argv)
    columns = []
    for item in args.maps:
        title, _, path = item.rpartition("=")
        if not title:
            raise SystemExit(f"give TITLE=PATH, got {item!r}")
        columns.append((title, column(json.loads(Path(path).read_text(encoding="utf-8")))))
    rows = list(dict.fromkeys(r for _, col in columns for r in col))
    print("| cells >= 90 % (training success) | " + " | ".join(t for t, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for r in rows:
        print(f"| {r} | " + " | ".join(col.get(r, "") for _, col in columns) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
