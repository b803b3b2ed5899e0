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


def test_the_broyden_base_learns_the_plant_where_the_current_law_fails():
    """malis7 with the principal point up to 120 px off: on a seed where the tuned point
    law does not converge, the same law with L_hat corrected on line does."""
    from vsgym.envs.evaluation import run_episode
    from vsgym.envs.policies import ZeroAction

    ends = {}
    for interaction in ("current", "broyden"):
        env = make_env(
            "vsgym/ResidualServoMalis7-v0",
            pp_error=120,
            base="points",
            base_interaction=interaction,
            base_depth="constant",
            base_gain=24,
        )
        try:
            ends[interaction] = run_episode(env, ZeroAction(), seed=6)[-1]
        finally:
            env.close()
    assert not ends["current"]["is_success"] and ends["broyden"]["is_success"]


def test_the_residual_env_tells_a_broyden_base_what_it_applied():
    """The base learns from the motion the servo env was given (base plus correction)."""
    env = make_env(
        "vsgym/ResidualServoMalis7-v0",
        base="points",
        base_interaction="broyden",
        base_depth="constant",
    )
    try:
        env.reset(seed=0)
        broyden = env.get_wrapper_attr("_policy")._broyden
        e0, J0 = broyden._last
        _, _, _, _, info = env.step(np.full(env.action_space.shape, 0.5, dtype=np.float32))
        applied = info["applied_action"].astype(float)
        assert not np.allclose(applied, info["base_action"])
        model = env.unwrapped.nominal_model
        dx = applied * model.max_twist * model.dt
        e1 = broyden._last[0]
        expected = broyden.rate * np.outer((e1 - e0) - J0 @ dx, dx) / (dx @ dx)
        np.testing.assert_allclose(broyden.D, expected, rtol=1e-12, atol=1e-15)
    finally:
        env.close()


def test_the_broyden_law_is_refused_in_a_zoom_env():
    from vsgym.envs.policies import AnalyticPolicy

    env = make_env("vsgym/ZoomServo-v0")
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="zoom env"):
            AnalyticPolicy("points", interaction="broyden").reset(env)
    finally:
        env.close()
