"""benchmarks/paired_heldout.py --recorded: a new baseline paired with an earlier record."""

import importlib.util
import json
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location(
    "paired_heldout", Path(__file__).resolve().parents[2] / "benchmarks" / "paired_heldout.py"
)
paired_heldout = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(paired_heldout)

ENV = "vsgym/ResidualServoMalis7-v0"
KWARGS = {"base": "points", "base_interaction": "current", "base_depth": "constant",
          "base_gain": 4, "pp_error": 40, "max_episode_steps": 8}  # fmt: skip
RUN = ["--episodes", "2", "--seed", "20000"]


@pytest.fixture(scope="module")
def base_episodes():
    """What the base gives on the two seeds, run directly."""
    result = paired_heldout.evaluate_policy(ENV, paired_heldout.ZeroAction(), 2, seed=20000,
                                            env_kwargs=KWARGS)  # fmt: skip
    return paired_heldout.outcomes(result)


def write(path, base, *others):
    rows = [{"label": "base", "episodes": base}] + [{"label": k, "episodes": v} for k, v in others]
    path.write_text(json.dumps({"env": ENV, "env_kwargs": KWARGS, "seed": 20000, "rows": rows}))
    return str(path)


def test_recorded_rows_join_and_pair_with_a_new_baseline(tmp_path, base_episodes):
    residual = [[True, 7, "success"], [False, 8, None]]
    out = tmp_path / "out.json"
    record = write(tmp_path / "r.json", base_episodes, ("a residual", residual))
    argv = ["--recorded", record, "--baseline", "points/current/constant@6", *RUN]
    assert paired_heldout.main(argv + ["--json", str(out)]) == 0
    base, gain6, old = json.loads(out.read_text())["rows"]
    assert base["episodes"] == base_episodes and gain6["env_kwargs"]["base_gain"] == 6.0
    assert old["label"] == "recorded a residual" and old["episodes"] == residual
    assert old["success_rate"] == 0.5 and set(old["vs"]) == {"base", gain6["label"]}
    won = sum(not e[0] for e in base_episodes[:1])  # seed 20000: the residual won it
    assert old["vs"]["base"]["this_only"] == won


def test_a_record_whose_base_no_longer_reproduces_is_refused(tmp_path, base_episodes):
    changed = [[not base_episodes[0][0], 3, "success"], base_episodes[1]]
    with pytest.raises(ValueError, match="no longer gives the episodes"):
        paired_heldout.main(["--recorded", write(tmp_path / "r.json", changed), *RUN])


def test_bad_records_are_named(tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"paired_test": {"a": {"rows": []}}}))
    with pytest.raises(ValueError, match=r"no paired_test 'b'; it has \['a'\]"):
        paired_heldout.main(["--recorded", f"{path}:b", *RUN])
    with pytest.raises(ValueError, match="not a paired record"):
        paired_heldout.main(["--recorded", f"{path}:a", *RUN])
    with pytest.raises(ValueError, match="ran 1 seeds from 20000, not 2 from 20000"):
        paired_heldout.main(["--recorded", write(path, [[False, 1, None]]), *RUN])
    with pytest.raises(SystemExit):
        paired_heldout.main(RUN)  # neither models nor a record
