"""benchmarks/region_table.py: a column joined from a variants map and a learned map."""

import importlib.util
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location(
    "region_table", Path(__file__).resolve().parents[2] / "benchmarks" / "region_table.py"
)
region_table = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(region_table)

FULL, HALF = [[1.0, 1.0], [1.0, 1.0]], [[1.0, 0.5], [1.0, 0.5]]
CELLS = {
    "x": {"name": "focal"},
    "y": {"name": "depthdist"},
    "grid": 2,
    "seed": 40000,
    "episodes_per_cell": 30,
    "env": "vsgym/ResidualServoTahri6-v0",
}


def variants_map(best_success):
    return {
        **CELLS,
        "success": {"analytic": best_success, "best-analytic": best_success},
        "variants": {
            "best": "it/current/constant",
            "success": {"it/current/constant": best_success, "points/current/estimated": HALF},
            "selection": {
                "ranking": [
                    {"variant": "it/current/constant", "success_rate": 1.0},
                    {"variant": "points/current/estimated", "success_rate": 0.5},
                ]
            },
        },
        "table": {
            "threshold": 0.9,
            "policies": {"best-analytic": {"cells": 2}, "envelope": {"cells": 2}},
        },
    }


def residual_map(base_success, **changes):
    stats = {"mean": 0.5, "std": 0.0, "values": [0.5, 0.5]}
    return {
        **CELLS,
        **changes,
        "success": {"analytic": base_success, "residual-1": HALF, "residual-2": HALF},
        "table": {
            "threshold": 0.9,
            "policies": {"analytic": {"cells": 2}},
            "seeds": {
                "residual": {
                    "models": ["residual-1", "residual-2"],
                    "cells": {"mean": 2.0, "std": 0.0},
                    "contains_reference": {"analytic": stats},
                    "extension": {"analytic": {"mean": 0.0, "std": 0.0}},
                }
            },
        },
    }


def test_a_learned_map_joins_the_variants_map_of_its_base():
    col = region_table.joined_column([variants_map(HALF), residual_map(HALF)], ["v", "r"])
    assert col["best single (chosen on training seeds)"] == "2 (`it/current/constant`)"
    assert col["`points/current/estimated`"] == "2 (50%)"
    assert col["residual"].startswith("2.0 ± 0.0 (2 seeds); keeps 50 ± 0 %")


def test_a_learned_map_on_another_base_or_other_seeds_is_refused():
    with pytest.raises(ValueError, match="r: its base is not the best single variant"):
        region_table.joined_column([variants_map(HALF), residual_map(FULL)], ["v", "r"])
    with pytest.raises(ValueError, match="r differs from the variants' map in seed"):
        region_table.joined_column([variants_map(HALF), residual_map(HALF, seed=20000)], ["v", "r"])
    with pytest.raises(ValueError, match="join one map with --variants"):
        region_table.joined_column([residual_map(HALF), residual_map(HALF)], ["a", "b"])
