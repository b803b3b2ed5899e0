"""Baselines a competent engineer would run: constant-depth IBVS, zoom rules on the observation."""

import math

import gymnasium as gym
import numpy as np
import pytest

from vsgym.envs import RESIDUAL_ENV_ID
from vsgym.envs.evaluation import evaluate_policy
from vsgym.envs.policies import MarginZoom, TordoffMurrayPolicy, ZoomToFocal, make_policy
from vsgym.envs.zoom_control import OBSERVATION_NAMES

ZOOM_ID = "vsgym/ZoomControl-v0"


class _Zero:
    """The residual env's zero correction: its base controller alone."""

    name = "zero"

    def reset(self, env):
        """Nothing to prepare."""

    def __call__(self, obs):
        """No correction."""
        return np.zeros(6, dtype=np.float32)


def test_constant_depth_succeeds_where_estimated_depths_fail_on_the_square():
    """The README's residual study (focal +30 %, depth-distribution error 0.4 along
    d = (+1, -1, -1, +1)): per-point estimated depths fail, one constant depth does not
    (the errors sum to zero on a fronto-parallel square, so the mean is exact)."""
    errors = {"focal": 0.3, "depth": [0.4, -0.4, -0.4, 0.4]}
    rates = {}
    for depth in ("estimated", "constant"):
        env = gym.make(RESIDUAL_ENV_ID, base_depth=depth)
        wins = 0
        for seed in range(20_000, 20_003):
            env.reset(seed=seed, options={"errors": errors})
            for _ in range(300):
                _, _, term, trunc, info = env.step(np.zeros(6))
                if term or trunc:
                    break
            wins += info["is_success"]
        env.close()
        rates[depth] = wins
    assert rates == {"estimated": 0, "constant": 3}


def test_bad_depth_modes_are_refused():
    with pytest.raises(ValueError, match="depth"):
        make_policy("points", "vsgym/PinholeServo-v0", depth="true")  # an oracle
    with pytest.raises(ValueError, match="interaction"):
        make_policy("points", "vsgym/PinholeServo-v0", interaction="average")


def _obs(**values):
    obs = np.zeros(len(OBSERVATION_NAMES), dtype=np.float32)
    obs[OBSERVATION_NAMES.index("visible_fraction")] = 1.0
    for name, v in values.items():
        obs[OBSERVATION_NAMES.index(name)] = v
    return obs


def _margins(m):
    return {f"margin_{side}": m for side in ("left", "right", "top", "bottom")}


def test_margin_rule_reads_the_observation_only():
    rule = MarginZoom(out_margin=0.08, in_margin=0.18, gain=8.0)
    rule.reset(None)  # nothing of the env is kept
    assert rule(_obs(**_margins(0.05)))[0] == -1.0  # near the border: out, fast
    assert rule(_obs(**_margins(0.12)))[0] == 0.0  # in the band: hold
    assert rule(_obs(**_margins(0.23)))[0] == pytest.approx(8 * 0.05)
    assert rule(_obs(**_margins(0.4)))[0] == 1.0
    lost = _obs(**_margins(0.4), visible_fraction=6 / 7)
    assert rule(lost)[0] == -1.0
    obs = _obs(**{**_margins(0.3), "margin_top": 0.1})  # the smallest margin counts
    np.testing.assert_array_equal(rule(obs), rule(obs.copy()))
    assert rule(obs)[0] == 0.0
    with pytest.raises(ValueError, match="in_margin"):
        MarginZoom(out_margin=0.2, in_margin=0.1)
    with pytest.raises(ValueError, match="entries"):
        rule(np.zeros(5))


def test_zoom_to_focal_reads_the_focal_from_the_observation():
    env = gym.make(ZOOM_ID)
    env.reset(seed=0)
    policy = ZoomToFocal(1200.0)
    policy.reset(env)
    lens = env.unwrapped.camera0.zoom
    env.close()  # the policy keeps the lens and step only, not the env

    def focal_obs(f):
        return _obs(focal=2 * math.log(f / lens.f_min) / math.log(lens.f_max / lens.f_min) - 1)

    assert policy(focal_obs(lens.f_min))[0] == 1.0  # far below: the fastest rate
    assert policy(focal_obs(1200.0))[0] == pytest.approx(0.0, abs=1e-6)
    assert policy(focal_obs(2400.0))[0] == -1.0
    with pytest.raises(ValueError, match="reset"):
        ZoomToFocal()(focal_obs(600.0))


@pytest.mark.parametrize(
    "name, kwargs",
    [
        ("margin-zoom", {}),
        ("zoom-to", {"focal": 900.0}),
        ("heuristic-zoom", {"gain": 3.0}),
        ("tordoff-murray", {"alpha": 0.05}),
    ],
)
def test_zoom_rules_zoom_in_from_the_widest_focal_and_are_deterministic(name, kwargs):
    policy = make_policy(name, ZOOM_ID, policy_kwargs=kwargs)
    runs = [evaluate_policy(ZOOM_ID, policy, 1, seed=20_000, env_kwargs={"horizon": 30})]
    runs.append(evaluate_policy(ZOOM_ID, policy, 1, seed=20_000, env_kwargs={"horizon": 30}))
    focal = runs[0].episodes[0].focal
    assert focal[-1] > focal[0] + 100
    np.testing.assert_array_equal(focal, runs[1].episodes[0].focal)
    with pytest.raises(ValueError, match="bad policy arguments"):
        make_policy(name, ZOOM_ID, policy_kwargs={"nonsense": 1})


def test_evaluate_runs_the_residual_env_base_and_a_model_zip(tmp_path, capsys):
    """`vsgym evaluate` on the residual env: its base alone ("zero") and an SB3 zip."""
    import json

    from vsgym.cli import main
    from vsgym.training.compare import shipped_model

    common = ["evaluate", "--env", RESIDUAL_ENV_ID, "--episodes", "1", "--seed", "7000"]
    out = tmp_path / "zero.json"
    argv = common + ["--controller", "zero", "--env-kwargs", "base_depth=constant"]
    assert main(argv + ["--json", str(out)]) == 0
    assert json.loads(out.read_text())["success_rate"] == 1.0
    model = shipped_model("residual")
    kwargs = ["--env-kwargs", "error_gain=50", "failure_penalty=40"]
    assert main(common + ["--controller", "model", "--model", str(model)] + kwargs) == 0
    assert "model on vsgym/ResidualServo-v0" in capsys.readouterr().out
    for bad in (["--controller", "points"], ["--controller", "model"]):
        with pytest.raises(SystemExit) as exc:
            main(common + bad)
        assert exc.value.code == 2


def test_zoom_study_pairs_every_row_with_the_reference_on_the_same_seeds():
    from vsgym.stats import paired_against

    ref = {"label": "rule", "successes": [True] * 10 + [False] * 2}
    other = {"label": "agent", "successes": [True] * 2 + [False] * 10}
    paired_against([ref, other], ref)
    assert ref["vs_reference"] == {
        "reference": "rule",
        "reference_only": 0,
        "this_only": 0,
        "mcnemar_p": 1.0,
    }
    v = other["vs_reference"]
    assert (v["reference_only"], v["this_only"]) == (8, 0)
    assert v["mcnemar_p"] == pytest.approx(2 * 0.5**8)


def test_tordoff_murray_policy_reads_the_observation_only():
    env = gym.make(ZOOM_ID)
    env.reset(seed=0)
    policy = TordoffMurrayPolicy()
    policy.reset(env)
    env.close()  # it keeps the image size, lens and step only
    small = _obs(**_margins(0.4), blob_diameter=-1.0)  # a small target in the middle
    assert policy(small)[0] > 0  # zoom in
    lost = _obs(**_margins(0.4), visible_fraction=0.5)
    assert policy(lost)[0] == -1.0  # a lost point: out at the fastest rate
    with pytest.raises(ValueError, match="alpha"):
        TordoffMurrayPolicy(alpha=2.0)


def test_tuning_runs_on_training_seeds_and_the_study_adds_the_tuned_row(tmp_path):
    import json

    from vsgym.cli import main
    from vsgym.envs.tuning import sample_params

    rules = tmp_path / "rules.json"
    argv = ["study", "zoom", "--tune", "--policies", "margin-zoom", "--candidates", "2"]
    assert main(argv + ["--tune-episodes", "1", "--json", str(rules)]) == 0
    doc = json.loads(rules.read_text())["rules"]["margin-zoom"]
    assert doc["budget_episodes"] == 2 and doc["seeds"] == [0, 0]
    assert doc["candidates"][0]["params"] == {}  # the defaults are candidate 0
    assert doc["env_kwargs"] == {"detection": "fast"}  # as the agent trains
    out = tmp_path / "study.json"
    argv = ["study", "zoom", "--episodes", "1", "--policies", "margin-zoom"]
    assert main(argv + ["--tuned", str(rules), "--json", str(out)]) == 0
    labels = [r["label"] for r in json.loads(out.read_text())["rows"]]
    assert labels == ["margin-zoom (tuned)", "margin-zoom"]
    bad = tmp_path / "bad.json"
    bad.write_text('{"rules": {"margin-zoom": {"params": {"gain": -1}}}}')
    with pytest.raises(SystemExit) as exc:  # refused before any episode
        main(argv + ["--tuned", str(bad)])
    assert exc.value.code == 2
    # sampled parameters are valid arguments of their rule
    rng = np.random.default_rng(0)
    for name in ("margin-zoom", "heuristic-zoom", "zoom-to", "tordoff-murray"):
        for _ in range(20):
            make_policy(name, ZOOM_ID, policy_kwargs=sample_params(name, rng))


def test_the_zoom_study_knows_every_zoom_policy():
    from vsgym.commands.zoom_study import DEFAULT_POLICIES, POLICIES
    from vsgym.envs.policies import ZOOM_POLICIES

    assert POLICIES == ZOOM_POLICIES
    assert DEFAULT_POLICIES == tuple(p for p in POLICIES if p != "residual-zoom")


def test_a_model_policy_infers_on_one_torch_thread_unless_told():
    import torch

    from vsgym.envs.policies import ZOOM_AGENT_MODEL, ModelPolicy

    threads = torch.get_num_threads()
    try:
        _ = ModelPolicy(ZOOM_AGENT_MODEL, threads=None).model
        assert torch.get_num_threads() == threads  # left as it was
        _ = ModelPolicy(ZOOM_AGENT_MODEL).model
        assert torch.get_num_threads() == 1  # inference on one thread by default
    finally:
        torch.set_num_threads(threads)
    with pytest.raises(ValueError, match="threads must be > 0"):
        ModelPolicy(ZOOM_AGENT_MODEL, threads=0)


def test_a_model_policy_reads_its_algorithm_from_the_record(tmp_path):
    import json
    import shutil

    from vsgym.envs.policies import ZOOM_AGENT_MODEL, ModelPolicy

    assert ModelPolicy(ZOOM_AGENT_MODEL).algorithm == "ppo"  # zoom_agent.json
    bare = tmp_path / "agent.zip"
    shutil.copy(ZOOM_AGENT_MODEL, bare)
    policy = ModelPolicy(bare)
    assert policy.algorithm == "ppo" and type(policy.model).__name__ == "PPO"  # the zip's data
    (tmp_path / "agent.json").write_text(json.dumps({"algo": "sac"}))
    with pytest.raises(Exception):  # noqa: B017  (SB3's own error of a PPO zip read as SAC)
        _ = ModelPolicy(bare).model  # the record says SAC: loaded as SAC, which it is not
    (tmp_path / "agent.json").write_text(json.dumps({"algo": "dqn"}))
    with pytest.raises(ValueError, match="algo must be one of"):
        _ = ModelPolicy(bare).model


def test_scaled_saturation_keeps_the_twist_direction():
    import gymnasium as gym

    from vsgym.envs.policies import AnalyticPolicy

    env = gym.make("vsgym/PinholeServo-v0", control="kinematic")
    obs, _ = env.reset(seed=3)
    slow = AnalyticPolicy("points", gain=0.01)  # far below the unit action: unsaturated
    slow.reset(env)
    direction = slow(obs) / np.linalg.norm(slow(obs))
    fast = AnalyticPolicy("points", gain=30.0, saturation="scale")
    fast.reset(env)
    a = fast(obs)
    assert np.abs(a).max() == pytest.approx(1.0)
    np.testing.assert_allclose(a / np.linalg.norm(a), direction, atol=1e-5)
    clipped = AnalyticPolicy("points", gain=30.0)
    clipped.reset(env)
    c = clipped(obs)
    assert np.abs(c / np.linalg.norm(c) - direction).max() > 1e-2  # clipping turns it
    with pytest.raises(ValueError, match="saturation"):
        AnalyticPolicy("points", saturation="wrap")
    env.close()
