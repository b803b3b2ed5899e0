"""Fixtures shared by the test folders: a tiny PPO hyperparameter file."""

import pytest

TINY_PPO = """
default:
  n_steps: 64
  batch_size: 32
  n_epochs: 1
  policy_kwargs: {net_arch: [16, 16]}
"""


@pytest.fixture
def tiny_ppo(tmp_path):
    """A PPO hyperparameter file (zoo layout) small enough to train in seconds."""
    path = tmp_path / "tiny-ppo.yml"
    path.write_text(TINY_PPO)
    return path
