"""Every shipped model: its record names its env id, it loads on ``gym.make(id)`` and runs."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import vsgym.envs
from vsgym.envs import MODEL_ENV_IDS, RESIDUAL_ENV_ID
from vsgym.envs.policies import ModelPolicy
from vsgym.training.agents import embedded_normalization
from vsgym.training.algorithms import algorithm_from_zip, get_algorithm
from vsgym.training.compare import SHIPPED_MODELS, load_policy_spec, shipped_model
from vsgym.training.train import EVAL_SEED

ROOT = Path(__file__).resolve().parents[2]
MODELS = sorted((ROOT / "training" / "models").glob("*.zip")) + sorted(
    (ROOT / "envs" / "models").glob("*.zip")
)
# the first held-out evaluation episode (seed EVAL_SEED) succeeded in the run's record
SUCCEEDS = {"residual-points-ppo", "zoom_agent", "pinhole-ppo", "fisheye-ppo", "zoom-ppo",
            "residual-malis7-broyden-ppo"}  # fmt: skip


def test_every_model_folder_is_covered():
    names = {p.stem for p in MODELS}
    assert {"residual-points-ppo", "rl-ppo", "zoom_agent"} <= names
    assert set(SHIPPED_MODELS.values()) <= names


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.stem)
def test_shipped_model_loads_on_its_id_and_runs_an_episode(path):
    assert path.stat().st_size < 2_000_000
    record = json.loads(path.with_suffix(".json").read_text())
    env_id, algo = record["env_id"], record["algo"]
    assert env_id in vsgym.envs.ENV_IDS + MODEL_ENV_IDS
    assert record["command"].startswith(f"vsgym train --env {env_id} --algo {algo}")
    # the id registers exactly the arguments the record lists on its base id
    spec = gym.spec(env_id)
    base = gym.spec(record["base_env_id"]) if "base_env_id" in record else spec
    assert spec.entry_point == base.entry_point
    assert spec.kwargs == {**base.kwargs, **record["env_kwargs"]}
    assert algorithm_from_zip(path) == algo  # the zip's data agrees with its record
    env = gym.make(env_id)
    model = get_algorithm(algo).sb3_class().load(path, env=env, device="cpu")
    obs, info = env.reset(seed=EVAL_SEED)
    # a model trained with normalize: true sees its observations through its statistics
    normalized = embedded_normalization(path) is not None
    assert not path.with_name(f"{path.stem}_vecnormalize.pkl").exists()  # no pickle shipped
    policy = ModelPolicy(path) if normalized else None
    if policy is not None:
        policy.reset(env)
    done, total, steps = False, 0.0, 0
    while not done:
        action = policy(obs) if policy else model.predict(obs, deterministic=True)[0]
        assert env.action_space.contains(action)
        obs, reward, term, trunc, info = env.step(action)
        assert np.isfinite(reward) and env.observation_space.contains(obs)
        total, steps, done = total + reward, steps + 1, term or trunc
    env.close()
    assert np.isfinite(total) and steps > 0
    if path.stem in SUCCEEDS:
        assert info["is_success"], (path.stem, info["end_reason"], steps)


@pytest.mark.parametrize("kind", sorted(SHIPPED_MODELS))
def test_the_comparison_reads_the_shipped_models_env_arguments(kind):
    """``compare`` runs every policy on vsgym/ResidualServo-v0 with the record's arguments."""
    spec = load_policy_spec(kind)
    record = json.loads(shipped_model(kind).with_suffix(".json").read_text())
    assert record["base_env_id"] == RESIDUAL_ENV_ID and spec.algo == record["algo"]
    assert spec.env_kwargs == record["env_kwargs"]
    assert spec.env_kwargs["base"] == ("none" if kind == "rl" else "points")
    env = gym.make(RESIDUAL_ENV_ID, **spec.env_kwargs)
    assert env.observation_space == gym.make(record["env_id"]).observation_space
    env.close()


def test_a_model_refused_on_the_wrong_id_names_its_id(tmp_path):
    from vsgym.envs.policies import ModelPolicy

    policy = ModelPolicy(shipped_model("residual"))
    env = gym.make(RESIDUAL_ENV_ID)  # without the error gain: 41 observations, not 49
    with pytest.raises(ValueError, match="vsgym/ResidualServoErrorGain-v0"):
        policy.reset(env)
    env.close()


def test_evaluate_notes_when_a_model_runs_on_another_env_than_its_record(capsys):
    from vsgym.cli import main
    from vsgym.envs.policies import ZOOM_AGENT_MODEL

    common = ["evaluate", "--model", str(ZOOM_AGENT_MODEL), "--episodes", "1"]
    assert main(common + ["--env", "vsgym/ZoomControlFast-v0", "--env-kwargs", "horizon=3"]) == 0
    out = capsys.readouterr().out
    assert "(ppo)" in out and "note:" not in out
    # rendered detection instead of the fast path it was trained on: said, not refused
    assert main(common + ["--env", "vsgym/ZoomControl-v0", "--env-kwargs", "horizon=3"]) == 0
    assert "note: its record says it was trained on vsgym/ZoomControlFast-v0" in (
        capsys.readouterr().out
    )


def test_evaluate_runs_a_model_with_the_env_kwargs_of_its_record(tmp_path, capsys):
    from vsgym.cli import main

    # pure RL's model, recorded as trained on the residual id with base=none
    zip_path = tmp_path / "rl.zip"
    zip_path.write_bytes(shipped_model("rl").read_bytes())
    record = json.loads(shipped_model("rl").with_suffix(".json").read_text())
    record.pop("base_env_id", None)
    record["env_id"] = RESIDUAL_ENV_ID
    zip_path.with_suffix(".json").write_text(json.dumps(record))
    out_json = tmp_path / "eval.json"
    common = ["evaluate", "--env", RESIDUAL_ENV_ID, "--model", str(zip_path), "--episodes", "1"]
    assert main(common + ["--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert "env_kwargs from the model's record: {'base': 'none', 'residual_scale': 1.0}" in out
    assert "note:" not in out
    summary = json.loads(out_json.read_text())
    assert summary["env_kwargs"] == {"base": "none", "residual_scale": 1.0}
    # a recorded argument overridden on the command line runs, and is said
    assert main(common + ["--env-kwargs", "residual_scale=0.5"]) == 0
    assert "note: its record says" in capsys.readouterr().out


SHIPPED_TABLE = json.loads((ROOT / "docs" / "shipped-models.json").read_text())["rows"]


def test_every_shipped_model_has_a_row_of_the_shipped_models_table():
    from vsgym.training.agents import shipped_agents

    assert {r["model"] for r in SHIPPED_TABLE} == set(shipped_agents())
    readme = (ROOT / "README.md").read_text()
    for row in SHIPPED_TABLE:  # the README's table is the JSON's (benchmarks/shipped_models.py)
        assert f"| `{row['model']}` | `{row['env']}` | {row['observation']} |" in readme, row


@pytest.mark.parametrize(
    "row", SHIPPED_TABLE, ids=lambda r: f"{r['model']}-{r['env'].split('/')[1]}-{r['seed']}"
)
def test_a_row_of_the_shipped_models_table_replays_on_its_first_seeds(row):
    """``vsgym evaluate --model NAME`` on the row's seeds: the recorded episodes again."""
    from vsgym.envs.evaluation import evaluate_policy
    from vsgym.training.agents import model_path

    policy = ModelPolicy(model_path(row["model"]))
    result = evaluate_policy(row["env"], policy, 2, seed=row["seed"], env_kwargs=row["env_kwargs"])
    assert [e.success for e in result.episodes] == row["episode_success"][:2]
    n, wins = len(row["episode_success"]), sum(row["episode_success"])
    assert row["success_rate"] == pytest.approx(wins / n)
