"""Any SB3 or sb3-contrib model zip: its algorithm read from the zip, evaluated by the CLI."""

import json
import zipfile

import pytest

from vsgym.cli import main
from vsgym.training.algorithms import (
    ALGORITHMS,
    algorithm_from_zip,
    algorithm_of_model,
    get_algorithm,
    load_model,
)
from vsgym.training.train import make_env

ENV = "vsgym/PinholeServo-v0"
CHEAP = {"control": "kinematic", "horizon": 5}
SMALL = {"net_arch": [8]}
# a DDPG zip reads as TD3: the same policy class and attributes, the same actor
EXPECTED = {name: ("td3" if name == "ddpg" else name) for name in ALGORITHMS}


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    """An untrained model of every algorithm of the registry, saved without a record."""
    folder = tmp_path_factory.mktemp("zips")
    env = make_env(ENV, **CHEAP)
    paths = {}
    for name, algo in ALGORITHMS.items():
        kwargs = {"policy_kwargs": dict(SMALL), "device": "cpu", "seed": 0}  # SB3 adds to it
        if algo.off_policy:
            kwargs["buffer_size"] = 100
        model = algo.sb3_class()("MlpPolicy", env, **kwargs)
        paths[name] = folder / f"{name}.zip"
        model.save(paths[name])
    env.close()
    return paths


def test_the_algorithm_of_every_registered_kind_of_zip_is_read_from_its_data(zips):
    for name, path in zips.items():
        assert algorithm_from_zip(path) == EXPECTED[name], name
        assert algorithm_of_model(path) == EXPECTED[name]  # no record: the zip's data
        model = load_model(path)
        assert isinstance(model, get_algorithm(EXPECTED[name]).sb3_class())


def test_a_record_beside_the_zip_names_the_algorithm(zips, tmp_path):
    path = tmp_path / "agent.zip"
    path.write_bytes(zips["ddpg"].read_bytes())
    path.with_suffix(".json").write_text(json.dumps({"algo": "DDPG"}))
    assert algorithm_of_model(path) == "ddpg"
    assert type(load_model(path)).__name__ == "DDPG"
    path.with_suffix(".json").write_text(json.dumps({"algo": "dqn"}))
    with pytest.raises(ValueError, match="agent.json, the record of agent.zip: algo must be"):
        algorithm_of_model(path)


def test_a_file_that_is_no_sb3_zip_is_refused_naming_it(tmp_path):
    text = tmp_path / "notes.zip"
    text.write_text("not a zip")
    with pytest.raises(ValueError, match="notes.zip is not a stable-baselines3 model zip"):
        algorithm_from_zip(text)
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as archive:
        archive.writestr("data", json.dumps({"policy_class": {"__module__": "my.policies"}}))
    with pytest.raises(ValueError, match="'my.policies', which none of the algorithms"):
        algorithm_from_zip(other)


def test_evaluate_runs_any_model_without_controller(zips, tmp_path, capsys):
    """`vsgym evaluate --model` implies the model controller, for an A2C as for a TD3."""
    for name in ("a2c", "td3"):
        out = tmp_path / f"{name}.json"
        kwargs = [f"{k}={v}" for k, v in CHEAP.items()]
        argv = ["evaluate", "--env", ENV, "--model", str(zips[name]), "--episodes", "2",
                "--env-kwargs", *kwargs, "--json", str(out)]  # fmt: skip
        assert main(argv) == 0
        doc = json.loads(out.read_text())
        assert (doc["controller"], doc["algo"], doc["episodes"]) == ("model", name, 2)
        assert doc["model"] == str(zips[name])
        assert f"({name})" in capsys.readouterr().out
    bad = tmp_path / "bad.zip"
    bad.write_text("nope")
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--env", ENV, "--model", str(bad), "--episodes", "1"])
    assert exc.value.code == 2 and "bad.zip" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # a model of the residual env on the pinhole env
        main(["evaluate", "--env", "vsgym/ResidualServoErrorGain-v0", "--model",
              str(zips["a2c"]), "--episodes", "1"])  # fmt: skip
    assert exc.value.code == 2 and "expects observations of shape" in capsys.readouterr().err


def test_a_cnn_model_evaluates_on_the_pixel_env(tmp_path):
    """SB3 trains image models on (C, H, W) and transposes (H, W, C) observations itself."""
    from stable_baselines3 import PPO

    from vsgym.envs import PIXEL_ENV_ID

    env = make_env(PIXEL_ENV_ID, control="kinematic", horizon=3)
    model = PPO("CnnPolicy", env, n_steps=8, batch_size=8, device="cpu", seed=0,
                policy_kwargs={"features_extractor_kwargs": {"features_dim": 16}})  # fmt: skip
    assert model.observation_space.shape == (3, 84, 84)
    model.save(tmp_path / "cnn.zip")
    env.close()
    out = tmp_path / "cnn.json"
    argv = ["evaluate", "--env", PIXEL_ENV_ID, "--model", str(tmp_path / "cnn.zip"), "--episodes",
            "1", "--env-kwargs", "control=kinematic", "horizon=3", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(out.read_text())["episodes"] == 1
