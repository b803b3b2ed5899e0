"""CLI tests of issue 4: the Malis 2003 experiment and the robustness study."""

import json

import numpy as np
import pytest

from vsgym.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def test_experiment_malis2003_writes_summary_and_figure(tmp_path, capsys):
    js = tmp_path / "malis.json"
    assert main(["experiment", "malis2003", "--out", str(tmp_path), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert "converged after" in printed and "true focal: 1670 px at the start" in printed
    data = json.loads(js.read_text())
    assert data["converged"] and data["f_hat_px"] == 600.0
    assert data["final_translation_error_m"] < 1e-3 and data["final_rotation_error_deg"] < 0.1
    assert data["max_focal_px"] - data["min_focal_px"] > 500
    png = (tmp_path / "malis2003.png").read_bytes()
    assert png[:8] == PNG and len(png) > 30_000


def test_study_robustness_writes_grids(tmp_path, capsys):
    js = tmp_path / "rob.json"
    argv = ["study", "robustness", "--controller", "invariant", "--target", "malis7"]
    argv += ["--x", "focal:-0.8:0.8", "--y", "depthdist:-0.05:0.05", "--grid", "7"]
    argv += ["--max-iter", "400", "--claims", "--json", str(js), "--out", str(tmp_path)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "eig(Q) stable" in printed and "smallest per-point depth error" in printed
    data = json.loads(js.read_text())
    grids = data["grids"]
    for name in ("margin", "eig_stable", "bauer_fike_certified", "kharitonov", "converged"):
        assert np.array(grids[name]).shape == (7, 7), name
    stable = np.array(grids["eig_stable"])
    assert not (np.array(grids["bauer_fike_certified"]) & ~stable).any()
    assert data["checks"]["kharitonov_boxes_all_eig_stable"] is True
    assert 0 < data["fractions"]["eig_stable"] < 1
    assert data["x"]["values"][0] == -0.8 and len(data["depth_direction"]) == 7
    claims = data["claims"]
    assert 0 < claims["critical_depth_error"] < 0.1
    assert claims["focal_error_certified"][0] == pytest.approx(-0.5, abs=1e-3)
    p10, p50, _ = claims["random_directions"]["percentiles_10_50_90"]
    assert claims["critical_depth_error"] <= p10 <= p50
    assert (tmp_path / "robustness.png").read_bytes()[:8] == PNG


@pytest.mark.parametrize(
    "argv, message",
    [
        (["study", "robustness", "--x", "zoom:0:1"], "got 'zoom'"),
        (["study", "robustness", "--x", "focal:0.5:0.1"], "high must be > low"),
        (["study", "robustness", "--grid", "1"], "--grid must be >= 2, got 1"),
        (["study", "robustness", "--x", "xi:-0.1:0.1"], "the xi axis needs a unified camera"),
        (["study", "robustness", "--controller", "lines"], "invalid choice: 'lines'"),
        (["experiment", "malis2003", "--f-hat", "-1"], "must be a finite number > 0"),
        (["experiment", "malis2003", "--max-iter", "0"], "--max-iter must be > 0, got 0"),
    ],
)
def test_bad_arguments_exit_2_naming_the_value(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
