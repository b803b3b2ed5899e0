"""benchmarks/zoom_table.py: the rows of several zoom studies paired against one reference."""

import importlib.util
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location(
    "zoom_table", Path(__file__).resolve().parents[2] / "benchmarks" / "zoom_table.py"
)
zoom_table = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(zoom_table)


def row(label, policy, successes, model=None, kwargs=None, group=None):
    n = len(successes)
    out = {
        "label": label,
        "policy": policy,
        "policy_kwargs": kwargs or {},
        "model": model,
        "successes": successes,
        "success_rate": sum(successes) / n,
        "success_rate_ci95": [0.0, 1.0],
        "final_translation_errors_mm": [1.0 + k for k in range(n)],
        "final_rotation_errors_deg": [0.1] * n,
        "final_translation_error_mm": {"median": 1.0, "ci95": [0.5, 2.0]},
        "final_rotation_error_deg": {"median": 0.1, "ci95": [0.1, 0.1]},
        "cost": {"value": 10, "unit": "episodes"},
    }
    if group:
        out["group"] = group
    return out


def doc(*rows, seeds=(0, 5)):
    return {"env": "vsgym/ZoomTrack-v0", "seeds": list(seeds), "rows": list(rows)}


def test_rows_of_two_studies_pair_against_the_best_rule_of_both():
    a = doc(
        row("rule (tuned)", "margin-zoom", [1, 0, 0, 1, 0, 1], kwargs={"gain": 1}),
        row("agent-1", "zoom-agent", [1, 1, 1, 1, 0, 1], model="a.zip", group="agent"),
    )
    b = doc(
        row("rule (tuned)", "margin-zoom", [1, 1, 1, 1, 1, 0], kwargs={"gain": 2}),
        row("agent-1", "zoom-agent", [1, 1, 1, 1, 0, 1], model="copy.zip", group="agent"),
        row("agent-2", "zoom-agent", [0, 1, 1, 1, 1, 1], model="b.zip", group="agent"),
    )
    m = zoom_table.merged({"a": a, "b": b})
    labels = [r["label"] for r in m["rows"]]
    assert labels == ["rule (tuned)", "agent-1", "rule (tuned) [b]", "agent-2"]  # agent-1 once
    by = {r["label"]: r["vs_reference"] for r in m["rows"]}
    assert all(v["reference"] == "rule (tuned) [b]" for v in by.values())  # 5/6 beats 3/6
    assert (by["agent-1"]["reference_only"], by["agent-1"]["this_only"]) == (1, 1)
    assert m["learned_summary"]["agent"]["labels"] == ["agent-1", "agent-2"]
    lines = zoom_table.rows(m)
    assert len(lines) == 2 + 4 + 1 and "the reference" in lines[4]
    m = zoom_table.merged({"a": a, "b": b}, reference="agent-2")
    assert m["rows"][0]["vs_reference"]["reference"] == "agent-2"


def test_studies_of_other_seeds_or_an_unknown_reference_are_refused():
    a = doc(row("rule", "margin-zoom", [1, 0, 1]), seeds=(0, 2))
    b = doc(row("rule2", "margin-zoom", [1, 0, 1], kwargs={"gain": 3}), seeds=(10, 12))
    with pytest.raises(ValueError, match="do not pair"):
        zoom_table.merged({"a": a, "b": b})
    with pytest.raises(ValueError, match="no row 'nope'"):
        zoom_table.merged({"a": a}, reference="nope")
