"""``vsgym study robustness-learned`` on a tiny grid: reproducible, figure, table."""

import json

import numpy as np
import pytest

from vsgym.cli import main
from vsgym.training.compare import region_table

TINY = ["study", "robustness-learned", "--grid", "2", "--episodes-per-cell", "1",
        "--x", "focal:-0.3:0.3", "--y", "depthdist:-0.3:0.3",
        "--env-kwargs", "max_episode_steps=60"]  # fmt: skip


def test_tiny_study_is_reproducible_and_draws_its_figure(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(TINY + ["--json", str(a), "--out", str(tmp_path / "fig")]) == 0
    printed = capsys.readouterr().out
    assert "analytic" in printed and "cells >= 90 %" in printed
    assert main(TINY + ["--json", str(b), "--workers", "2"]) == 0
    assert a.read_text() == b.read_text()  # same command and seed, same file, any workers
    data = json.loads(a.read_text())
    assert set(data["success"]) == {"analytic", "residual", "rl"}
    assert np.array(data["success"]["rl"]).shape == (2, 2)
    assert np.array(data["analytic_regions"]["eig_stable"]).shape == (2, 2)
    assert len(data["depth_direction"]) == 4
    png = (tmp_path / "fig" / "robustness-learned.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_ray_backend_gives_the_same_maps(tmp_path):
    pytest.importorskip("ray")  # the [ray] extra; make test installs it
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    small = TINY + ["--policies", "analytic,residual"]
    assert main(small + ["--json", str(a)]) == 0
    assert main(small + ["--json", str(b), "--backend", "ray", "--workers", "2"]) == 0
    assert a.read_text() == b.read_text()


def test_bad_arguments_exit_with_code_2(tmp_path):
    for extra in (
        ["--policies", "analytic,pid"],
        ["--grid", "1"],
        ["--env", "vsgym/PinholeServo-v0"],
        ["--residual-model", str(tmp_path / "none.zip")],
        ["--x", "depthdist:-0.1:0.1"],
    ):
        with pytest.raises(SystemExit) as exc:
            main(TINY + extra)
        assert exc.value.code == 2


def test_region_table_counts_containment_and_extension():
    stable = np.array([[True, False], [True, False]])
    success = {
        "analytic": np.array([[1.0, 0.0], [0.95, 0.0]]),
        "residual": np.array([[1.0, 0.9], [0.5, 0.95]]),
    }
    t = region_table(success, stable, 0.5)
    assert t["policies"]["residual"]["cells"] == 3
    assert t["policies"]["residual"]["area"] == 1.5
    assert t["policies"]["residual"]["cells_outside_eig_stable"] == 2
    cmp = t["residual_vs_analytic"]
    assert cmp["contains_analytic"] == 0.5 and cmp["extension"] == 1.0
    assert cmp["added_cells_eig_unstable"] == 2 and cmp["lost_cells"] == 1
