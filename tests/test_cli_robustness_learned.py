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
        ["--depth-imbalance", "1.5"],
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


def test_region_table_compares_every_learned_policy_with_each_reference():
    stable = np.array([[True, False], [False, False]])
    success = {
        "residual": np.array([[1.0, 1.0], [0.5, 0.0]]),
        "analytic": np.array([[1.0, 0.0], [0.0, 0.0]]),
        "best-analytic": np.array([[1.0, 0.0], [1.0, 0.0]]),
        "envelope": np.array([[1.0, 1.0], [1.0, 1.0]]),
    }
    refs = {"analytic": stable, "best-analytic": stable, "envelope": np.ones((2, 2), bool)}
    t = region_table(success, stable, 1.0, references=refs)
    c = t["comparisons"]["residual"]
    assert c["analytic"]["contains_reference"] == 1.0 and c["analytic"]["extension"] == 1.0
    assert c["best-analytic"]["contains_reference"] == 0.5
    assert c["best-analytic"]["lost_cells"] == 1 and c["best-analytic"]["added_cells"] == 1
    assert c["envelope"]["contains_reference"] == 0.5 and c["envelope"]["extension"] == 0.0
    assert c["envelope"]["added_cells_eig_unstable"] == 0
    assert t["residual_vs_analytic"]["contains_analytic"] == 1.0  # the historical record
    assert t["policies"]["envelope"]["cells"] == 4
    # a reference's region is read against its own eig(Q)
    assert t["policies"]["envelope"]["cells_outside_eig_stable"] == 0
    assert t["policies"]["best-analytic"]["cells_outside_eig_stable"] == 1
    assert t["policies"]["residual"]["cells_outside_eig_stable"] == 1


def test_best_variant_selection_and_envelope():
    from vsgym.training.compare import oracle_envelope, select_best_variant

    def result(name, successes, steps):
        return {"policy": name, "iy": -1, "ix": -1, "successes": successes, "steps": steps}

    results = [
        result("a", [True, False], [50, 300]),
        result("b", [True, True], [90, 80]),
        result("c", [True, True], [40, 60]),
        result("a", [True, True], [30, 30]),  # a second task of "a": pooled
    ]
    sel = select_best_variant(results)
    assert sel["best"] == "c"  # b and c tie on success; c is faster
    assert [r["variant"] for r in sel["ranking"]] == ["c", "b", "a"]
    assert sel["ranking"][2] == {
        "variant": "a",
        "episodes": 4,
        "success_rate": 0.75,
        "median_success_steps": 30.0,
    }
    env, winners = oracle_envelope(
        {"a": np.array([[0.2, 0.9]]), "b": np.array([[0.5, 0.9]]), "c": np.array([[0.1, 1.0]])}
    )
    np.testing.assert_array_equal(env, [[0.5, 1.0]])
    assert winners == [["b", "c"]]
    with pytest.raises(ValueError, match="no training results"):
        select_best_variant([])


def test_training_tasks_stay_on_training_seeds():
    from vsgym.training.compare import training_tasks, variant_spec

    spec = variant_spec("points/current/constant", {"max_episode_steps": 60})
    assert spec.label == "points/current/constant"
    assert spec.env_kwargs == {
        "max_episode_steps": 60,
        "base": "points",
        "base_interaction": "current",
        "base_depth": "constant",
    }
    tasks = training_tasks([spec], "vsgym/ResidualServo-v0", 25, seed=5, episodes_per_task=10)
    assert [t.seeds[0] for t in tasks] == [5, 15, 25] and len(tasks[-1].seeds) == 5
    assert all(t.errors is None and t.iy == -1 for t in tasks)
    with pytest.raises(ValueError, match="training seeds must lie in"):
        training_tasks([spec], "vsgym/ResidualServo-v0", 20, seed=9990)


def test_tiny_study_with_variants_reports_the_best_and_the_envelope(tmp_path, capsys):
    js = tmp_path / "v.json"
    argv = TINY[:]
    argv[argv.index("max_episode_steps=60")] = "max_episode_steps=150"
    argv += ["--policies", "analytic,residual", "--controller", "points/current/constant"]
    argv += ["--variants", "points/current/constant,points/current/desired"]
    argv += ["--select-episodes", "3", "--json", str(js)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "best analytic on 3 training episodes" in out
    assert "of the envelope cells" in out or "residual vs envelope" in out
    data = json.loads(js.read_text())
    for name, success in data["variants"]["success"].items():  # each variant's region, printed
        cells = int((np.asarray(success) >= 0.9).sum())
        assert f"{name:<28} {cells:>3d} cells >= 90 %" in out
    assert data["controller"] == "points/current/constant"
    kwargs = data["policies"][0]["env_kwargs"]
    assert (kwargs["base"], kwargs["base_interaction"], kwargs["base_depth"]) == (
        "points", "current", "constant",
    )  # fmt: skip
    v = data["variants"]
    assert v["names"] == ["points/current/constant", "points/current/desired"]
    assert v["best"] in v["names"] and len(v["selection"]["ranking"]) == 2
    assert v["selection"]["seeds"] == [0, 2]
    # the analytic row is the constant variant (run once); run as a variant it gives the same
    js2 = tmp_path / "v2.json"
    argv2 = argv[:]
    argv2[argv2.index("points/current/constant")] = "points/current/desired"
    argv2[argv2.index(str(js))] = str(js2)
    assert main(argv2) == 0
    data2 = json.loads(js2.read_text())
    v2 = data2["variants"]
    assert data["success"]["analytic"] == v2["success"]["points/current/constant"]
    assert data2["success"]["analytic"] == v["success"]["points/current/desired"]
    assert v2["selection"] == v["selection"]
    maps = np.array([v["success"][n] for n in v["names"]])
    np.testing.assert_array_equal(np.array(data["success"]["envelope"]), maps.max(axis=0))
    assert data["success"]["best-analytic"] == v["success"][v["best"]]
    assert set(v["regions"]) == {"points/constant", "points/per-point"}
    assert np.array(v["regions"]["points/constant"]["eig_stable"]).all()
    assert set(data["table"]["comparisons"]["residual"]) == {
        "analytic", "best-analytic", "envelope",
    }  # fmt: skip
    for bad in (["--variants", "points/now/constant"], ["--select-episodes", "0"],
                ["--controller", "points/current/oracle"]):  # fmt: skip
        with pytest.raises(SystemExit) as exc:
            main(TINY + bad)
        assert exc.value.code == 2


def test_gains_tune_the_variants_and_reach_the_env(tmp_path, capsys):
    js = tmp_path / "g.json"
    argv = TINY[:]
    argv[argv.index("max_episode_steps=60")] = "max_episode_steps=150"
    argv += ["--policies", "analytic", "--controller", "points/current/constant@3"]
    # 3:3, ViSP's adaptive gain with the same gain at 0 and at infinity, is the gain 3
    argv += ["--variants", "points/current/constant", "--gains", "1,3,3:3"]
    argv += ["--select-episodes", "4", "--json", str(js)]
    assert main(argv) == 0
    data = json.loads(js.read_text())
    v = data["variants"]
    assert v["names"] == [
        "points/current/constant@1",
        "points/current/constant@3",
        "points/current/constant@3:3:30",
    ]
    assert (
        v["success"]["points/current/constant@3:3:30"] == v["success"]["points/current/constant@3"]
    )
    assert data["policies"][0]["env_kwargs"]["base_gain"] == 3.0
    # the analytic policy is the @3 variant: the same episodes, run once
    assert data["success"]["analytic"] == v["success"]["points/current/constant@3"]
    ranking = {r["variant"]: r for r in v["selection"]["ranking"]}
    slow, fast = ranking["points/current/constant@1"], ranking["points/current/constant@3"]
    adaptive = ranking["points/current/constant@3:3:30"]
    assert adaptive["median_success_steps"] == fast["median_success_steps"]
    assert fast["success_rate"] > 0 and slow["success_rate"] > 0
    assert fast["median_success_steps"] < slow["median_success_steps"] / 2  # 3x the gain
    with pytest.raises(SystemExit) as exc:
        main(TINY + ["--gains", "1,3"])  # nothing to tune
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(TINY + ["--variants", "points", "--gains", "1,-3"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(TINY + ["--variants", "points", "--gains", "1,3:24"])  # L0 < LINF
    assert exc.value.code == 2


def test_the_default_analytic_policy_is_the_residual_models_base():
    from vsgym.controllers.robustness import parse_axis
    from vsgym.training.compare import PolicySpec, learned_robustness_map

    def fake_runner(fn, tasks):  # no episodes: only the specs and the tasks are read
        return [
            {"policy": t.policy.label, "iy": t.iy, "ix": t.ix, "success_rate": 0.0,
             "end_reasons": {}, "successes": [False] * len(t.seeds), "steps": [1] * len(t.seeds)}
            for t in tasks
        ]  # fmt: skip

    residual = PolicySpec("residual", "x.zip", {"base": "points", "base_depth": "constant"})
    doc = learned_robustness_map(
        "vsgym/ResidualServo-v0",
        [PolicySpec("analytic", None), residual],
        parse_axis("focal:-0.3:0.3"),
        parse_axis("depthdist:-0.3:0.3"),
        grid=2,
        episodes=1,
        runner=fake_runner,
    )
    assert doc["controller"] == "points/current/constant"
    assert doc["policies"][0]["env_kwargs"]["base_depth"] == "constant"
    assert np.array(doc["analytic_regions"]["eig_stable"]).all()  # its own Q on the square


def test_a_varying_plant_id_maps_with_its_training_box(tmp_path, capsys):
    """The non-planar ids run as the residual env with their arguments; the maps carry the
    training box (also under a larger evaluation box, error_scale) and draw it."""
    js = tmp_path / "m.json"
    argv = ["study", "robustness-learned", "--grid", "2", "--episodes-per-cell", "1",
            "--env", "vsgym/ResidualServoMalis7-v0", "--policies", "analytic",
            "--x", "focal:-0.9:0.9", "--y", "depthdist:-0.6:0.6",
            "--env-kwargs", "max_episode_steps=30", "error_scale=1.5", "--depth-imbalance", "0.25",
            "--json", str(js), "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    assert "on vsgym/ResidualServoMalis7-v0" in capsys.readouterr().out
    data = json.loads(js.read_text())
    assert data["env"] == "vsgym/ResidualServoMalis7-v0"
    assert data["training_box"] == {"x": [-0.6, 0.6], "y": [-0.4, 0.4]}
    assert len(data["depth_direction"]) == 7 and data["depth_min_imbalance"] == 0.25
    assert (tmp_path / "robustness-learned.png").read_bytes()[:4] == b"\x89PNG"


def _three_residual_seeds():
    """Analytic references and three residual models on a 2x2 grid (cell area 0.5)."""
    stable = np.array([[True, False], [False, False]])
    success = {
        "analytic": np.array([[1.0, 0.95], [0.0, 0.0]]),  # 2 cells
        "residual-1": np.array([[1.0, 1.0], [1.0, 0.0]]),  # 3 cells, keeps 2, adds 1
        "residual-2": np.array([[1.0, 0.0], [0.0, 0.0]]),  # 1 cell, keeps 1, adds 0
        "residual-3": np.array([[1.0, 1.0], [1.0, 1.0]]),  # 4 cells, keeps 2, adds 2
        "rl": np.zeros((2, 2)),
        "envelope": np.array([[1.0, 1.0], [1.0, 1.0]]),  # 4 cells
    }
    refs = {"analytic": stable, "envelope": np.ones((2, 2), bool)}
    return success, stable, refs


def test_region_table_sums_up_the_models_of_each_learned_kind():
    success, stable, refs = _three_residual_seeds()
    t = region_table(success, stable, 0.5, references=refs)
    assert set(t["comparisons"]) == {"residual-1", "residual-2", "residual-3", "rl"}
    assert t["comparisons"]["residual-1"]["analytic"]["extension"] == 0.5
    assert "residual_vs_analytic" not in t  # the historical key is the single model's
    res = t["seeds"]["residual"]
    assert res["models"] == ["residual-1", "residual-2", "residual-3"]
    assert res["cells"] == {"mean": 8 / 3, "std": float(np.std([3, 1, 4])), "values": [3, 1, 4]}
    assert res["area"]["values"] == [1.5, 0.5, 2.0] and res["area"]["mean"] == 4 / 3
    assert res["area"]["std"] == pytest.approx(np.sqrt(((1.5 - 4 / 3) ** 2 + (0.5 - 4 / 3) ** 2
                                                        + (2 - 4 / 3) ** 2) / 3))  # fmt: skip
    keep = res["contains_reference"]["analytic"]
    assert keep == {"mean": 5 / 6, "std": float(np.std([1.0, 0.5, 1.0])), "values": [1.0, 0.5, 1.0]}
    ext = res["extension"]["analytic"]
    assert ext["values"] == [0.5, 0.0, 1.0] and ext["mean"] == 0.5
    assert ext["std"] == float(np.std([0.5, 0.0, 1.0]))  # ddof=0
    assert res["contains_reference"]["envelope"]["values"] == [0.75, 0.25, 1.0]
    assert res["extension"]["envelope"] == {"mean": 0.0, "std": 0.0, "values": [0.0, 0.0, 0.0]}
    rl = t["seeds"]["rl"]  # one model: std 0
    assert rl["models"] == ["rl"] and rl["cells"] == {"mean": 0.0, "std": 0.0, "values": [0]}
    # a reference without cells: no containment, so no mean either
    t = region_table({"analytic": np.zeros((2, 2)), "residual": np.ones((2, 2))}, stable, 1.0)
    assert t["seeds"]["residual"]["contains_reference"]["analytic"] == {
        "mean": None, "std": None, "values": [None],
    }  # fmt: skip
    assert t["residual_vs_analytic"]["added_cells"] == 4
    # labels of any name, their kinds given
    t = region_table({"analytic": success["analytic"], "s0": success["residual-1"]}, stable, 0.5,
                     kinds={"analytic": "analytic", "s0": "residual"})  # fmt: skip
    assert t["seeds"]["residual"]["models"] == ["s0"] and "s0" in t["comparisons"]


def _model_copies(tmp_path, n, kind="residual", **changed):
    """n copies of the shipped model (the same weights: same maps), the last one's record
    with ``changed`` env arguments."""
    import shutil

    from vsgym.training.compare import shipped_model

    src = shipped_model(kind)
    paths = []
    for i in range(n):
        dst = tmp_path / f"seed{i}.zip"
        shutil.copy(src, dst)
        record = json.loads(src.with_suffix(".json").read_text())
        if i == n - 1:
            record["env_kwargs"].update(changed)
        dst.with_suffix(".json").write_text(json.dumps(record))
        paths.append(str(dst))
    return paths


def test_several_models_of_a_kind_are_named_in_order_and_share_their_env(tmp_path):
    from vsgym.training.compare import load_policy_specs

    paths = _model_copies(tmp_path, 3)
    specs = load_policy_specs("residual", paths)
    assert [s.label for s in specs] == ["residual-1", "residual-2", "residual-3"]
    assert [s.model for s in specs] == paths
    assert [s.label for s in load_policy_specs("residual", paths[:1])] == ["residual"]
    (tmp_path / "bad").mkdir()
    bad = _model_copies(tmp_path / "bad", 2, error_gain=10.0)
    with pytest.raises(ValueError, match=r"seed0\.zip.*seed1\.zip.*error_gain: 50\.0 vs 10\.0"):
        load_policy_specs("residual", bad)
    with pytest.raises(ValueError, match="given twice"):
        load_policy_specs("residual", [paths[0], paths[0]])
    for extra in (["--residual-model", ",".join(bad)], ["--residual-model", ","]):
        with pytest.raises(SystemExit) as exc:
            main(TINY + extra)
        assert exc.value.code == 2


def test_tiny_study_of_three_residual_seeds(tmp_path, capsys):
    paths = _model_copies(tmp_path, 3)
    js = tmp_path / "s.json"
    argv = TINY + ["--policies", "analytic,residual", "--residual-model", ",".join(paths),
                   "--json", str(js), "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "residual (3 seeds)" in out and "residual-3" in out
    data = json.loads(js.read_text())
    assert set(data["success"]) == {"analytic", "residual-1", "residual-2", "residual-3"}
    assert [p["label"] for p in data["policies"]] == ["analytic", "residual-1", "residual-2",
                                                      "residual-3"]  # fmt: skip
    seeds = data["table"]["seeds"]["residual"]
    assert seeds["models"] == ["residual-1", "residual-2", "residual-3"]
    assert seeds["cells"]["std"] == 0.0  # the same weights: the same maps
    assert len(set(map(str, (data["success"][m] for m in seeds["models"])))) == 1
    assert set(data["table"]["comparisons"]) == set(seeds["models"])
    assert (tmp_path / "robustness-learned.png").read_bytes()[:4] == b"\x89PNG"


def test_the_figure_wraps_nine_panels_into_rows(tmp_path):
    from vsgym.plotting import plot_learned_robustness

    labels = ["analytic", "residual-1", "residual-2", "residual-3", "rl-1", "rl-2", "rl-3",
              "best-analytic", "envelope"]  # fmt: skip
    rng = np.random.default_rng(0)
    success = {k: rng.uniform(0.5, 1.0, (3, 3)) for k in labels}
    stable = np.array([[True, True, False]] * 3)
    regions = {"eig_stable": stable, "margin": np.where(stable, 1.0, -1.0),
               "bauer_fike_certified": np.zeros((3, 3), bool)}  # fmt: skip
    values = [-0.3, 0.0, 0.3]
    summary = {
        "x": {"name": "focal", "values": values}, "y": {"name": "depthdist", "values": values},
        "analytic_regions": regions, "variants": {"regions": {"c": regions},
                                                  "best_local_class": "c"},
        "success": success, "table": region_table(success, stable, 0.09),
        "episodes_per_cell": 1, "env": "vsgym/ResidualServo-v0", "controller": "points",
        "seed": 0, "training_box": {"x": [-0.2, 0.2], "y": [-0.2, 0.2]},
    }  # fmt: skip
    fig = plot_learned_robustness(summary)
    panels = [ax for ax in fig.axes if ax.get_visible() and ax.get_title()]
    assert [ax.get_title().split(":")[0] for ax in panels] == labels
    rows = {round(ax.get_position().y0, 2) for ax in panels}
    assert len(rows) == 3  # 3 rows of 3, not 9 in a row
    fig.savefig(tmp_path / "nine.png", dpi=60)
