"""Analytic variants in the envs: the residual env's base and ``vsgym evaluate``."""

import json

import numpy as np
import pytest

from vsgym.cli import main
from vsgym.training.train import make_env


def test_residual_env_takes_every_feature_set_of_the_family_as_base():
    env = make_env(
        "vsgym/ResidualServo-v0", base="it", base_interaction="mean", base_depth="constant"
    )
    try:
        obs, info = env.reset(seed=3)
        assert np.isfinite(info["base_action"]).all() and np.abs(info["base_action"]).max() > 0
        obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert np.isfinite(obs).all()
    finally:
        env.close()


def test_evaluate_takes_a_variant_name(tmp_path, capsys):
    common = ["evaluate", "--env", "vsgym/PinholeServo-v0", "--episodes", "2", "--seed", "7"]
    common += ["--env-kwargs", "max_episode_steps=40"]
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    assert main([*common, "--controller", "points/mean/constant@3", "--json", str(a)]) == 0
    argv = ["--controller", "points", "--interaction", "mean", "--depth", "constant"]
    assert main([*common, *argv, "--gain", "3", "--json", str(b)]) == 0
    # ViSP's adaptive gain with 3 at 0 and at infinity: the same episodes, its own record
    assert main([*common, "--controller", "points/mean/constant@3:3", "--json", str(c)]) == 0
    assert "points/mean/constant@3 on vsgym/PinholeServo-v0" in capsys.readouterr().out
    drop = ("seconds", "wall_time_s", "controller")
    ja, jb, jc = (
        {k: v for k, v in json.loads(p.read_text()).items() if k not in drop} for p in (a, b, c)
    )
    assert ja == jb and (ja["interaction"], ja["depth"], ja["gain"]) == ("mean", "constant", 3.0)
    assert jc.pop("gain") == "3:3:30" and {**ja, "gain": None} == {**jc, "gain": None}
    with pytest.raises(SystemExit) as exc:
        main([*common, "--controller", "points/now/constant"])
    assert exc.value.code == 2


def test_best_analytic_on_training_conditions_is_the_constant_depth_on_the_square():
    """The issue's finding, on training seeds and the env's own errors: one constant depth
    beats the per-point depths on the square (the map's direction sums to zero)."""
    from vsgym.training.compare import select_best_analytic

    sel = select_best_analytic(
        "vsgym/ResidualServo-v0",
        ["points/current/desired", "points/current/constant"],
        env_kwargs={"max_episode_steps": 150},
        episodes=6,
    )
    assert sel["best"] == "points/current/constant" and sel["seeds"] == [0, 5]
    rates = {r["variant"]: r["success_rate"] for r in sel["ranking"]}
    assert rates["points/current/constant"] > rates["points/current/desired"]
    with pytest.raises(ValueError, match="at least one variant"):
        select_best_analytic("vsgym/ResidualServo-v0", [])
