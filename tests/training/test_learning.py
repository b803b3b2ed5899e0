"""The real learning check: PPO from scratch on the batched env, judged on the PyBullet env.

A cheap setting (start displacements at half the default, 5 mm / 1 deg tolerances,
100-step episodes) and the shipped recipe of ``ppo.yml`` for the feature servo envs.
"""

import pytest

from vsgym.training.train import train


@pytest.fixture
def one_thread():
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_ppo_on_the_batched_env_servos_the_pybullet_env(tmp_path, one_thread):
    kwargs = {"difficulty": 0.5, "success_translation": 0.005, "success_rotation": 1.0,
              "horizon": 100}  # fmt: skip
    result = train("vsgym/PinholeServo-v0", "ppo", timesteps=250_000, log_folder=tmp_path,
                   env_kwargs=kwargs, vec="batched", eval_freq=10**7, save_freq=10**7,
                   final_episodes=20, seed=0)  # fmt: skip
    final = result.final_evaluation
    print("held-out success on the PyBullet env:", final["success_rate"])
    assert final["episodes"] == 20
    assert final["success_rate"] >= 0.8
