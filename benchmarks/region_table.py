"""The README's per-target region table from `vsgym study robustness-learned` JSONs.

One column per map (a target in or out of its training box), one row per analytic
variant, the best single variant (chosen on training seeds), the per-cell envelope and
each learned kind (mean ± std over its models, with what it keeps of the best single
variant's region and adds to it). A cell is one map cell with success >= the study's
threshold (90 %).

    python benchmarks/region_table.py "tahri6, box=runs/i13/maps/tahri6-box-variants.json" ...

A column may join maps of the same cells and seeds with "+": one with the variants, others
with learned policies on the best single variant (their "analytic" row must be that
variant's, episode for episode).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vsgym.training.compare import LEARNED


def _cells(success, threshold: float) -> int:
    return int((np.asarray(success) >= threshold).sum())


def column(doc: dict) -> dict[str, str]:
    """Row name -> the text of one map's cell.

    A map without ``--variants`` gives its learned rows only, against its own base.
    """
    table, n = doc["table"], doc["grid"] ** 2
    threshold = table["threshold"]
    out: dict[str, str] = {}
    variants = doc.get("variants")
    ref = "analytic" if variants is None else "best-analytic"
    if variants is not None:
        trained = {r["variant"]: r["success_rate"] for r in variants["selection"]["ranking"]}
        for name, success in variants["success"].items():
            out[f"`{name}`"] = f"{_cells(success, threshold)} ({trained[name]:.0%})"
        out["best single (chosen on training seeds)"] = (
            f"{table['policies']['best-analytic']['cells']} (`{variants['best']}`)"
        )
        out["envelope over the variants"] = str(table["policies"]["envelope"]["cells"])
    seeds = table.get("seeds", {})
    for kind in LEARNED:
        s = seeds.get(kind)
        if s is not None and len(s["models"]) > 1:
            keep = s["contains_reference"][ref]
            out[kind] = (
                f"{s['cells']['mean']:.1f} ± {s['cells']['std']:.1f} ({len(s['models'])} "
                f"seeds); keeps {100 * keep['mean']:.0f} ± {100 * keep['std']:.0f} %, adds "
                f"{100 * s['extension'][ref]['mean']:.0f} %"
            )
        elif kind in table["policies"]:
            cmp = table["comparisons"][kind][ref]
            keep = cmp["contains_reference"]
            out[kind] = (
                f"{table['policies'][kind]['cells']} (1 model); keeps "
                f"{'-' if keep is None else f'{100 * keep:.0f} %'}, adds {cmp['added_cells']}"
            )
    out["cells in the map"] = str(n)
    return out


SAME_CELLS = ("x", "y", "grid", "episodes_per_cell", "seed", "env")


def joined_column(docs: list[dict], names: list[str]) -> dict[str, str]:
    """One column from maps of the same cells: the variants' rows, then the learned ones.

    Raises:
        ValueError: not one map with variants, maps of other cells or seeds, or a learned
            map whose base is not the best single variant, episode for episode.
    """
    with_variants = [d for d in docs if "variants" in d]
    if len(docs) > 1 and len(with_variants) != 1:
        raise ValueError(f"join one map with --variants and learned maps: {' + '.join(names)}")
    if not with_variants:
        return column(docs[0])
    best = with_variants[0]
    out = column(best)
    for doc, name in zip(docs, names):
        if doc is best:
            continue
        other = [k for k in SAME_CELLS if doc[k] != best[k]]
        if other:
            raise ValueError(f"{name} differs from the variants' map in {', '.join(other)}")
        if not np.array_equal(doc["success"]["analytic"], best["success"]["best-analytic"]):
            raise ValueError(f"{name}: its base is not the best single variant on these seeds")
        out.update({k: v for k, v in column(doc).items() if k in LEARNED})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("maps", nargs="+", help='"COLUMN TITLE=PATH.json[+PATH.json...]" per column')
    args = p.parse_args(argv)
    columns = []
    for item in args.maps:
        title, _, paths = item.rpartition("=")
        if not title:
            raise SystemExit(f"give TITLE=PATH, got {item!r}")
        names = paths.split("+")
        docs = [json.loads(Path(n).read_text(encoding="utf-8")) for n in names]
        columns.append((title, joined_column(docs, names)))
    rows = list(dict.fromkeys(r for _, col in columns for r in col))
    rows.append(rows.pop(rows.index("cells in the map")))
    print("| cells >= 90 % (training success) | " + " | ".join(t for t, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for r in rows:
        print(f"| {r} | " + " | ".join(col.get(r, "") for _, col in columns) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
