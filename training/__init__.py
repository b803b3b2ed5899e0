"""Training, evaluation and comparisons with stable-baselines3 (``vsgym.training``).

Depends on ``vsgym.envs``; needs the ``[train]`` extra (install torch==2.13.0 first).
``train`` runs ``vsgym train`` (PPO, SAC, sb3-contrib's TQC: ``algorithms``):
hyperparameters from ``hyperparams/<algo>.yml`` (``vsgym.training.config``), run folders,
checkpoints, held-out evaluation, records beside the models and resume
(``vsgym.training.train``); ``curves`` reads the runs' evaluations for ``vsgym plot``;
``load_agent`` runs a shipped model (by short name) or any zip with its normalization
(``vsgym.training.agents``).
Importing this package does not import torch or SB3.
"""

from vsgym.training.agents import Agent, load_agent, shipped_agents
from vsgym.training.config import ALGOS, load_hyperparams, make_config
from vsgym.training.train import EVAL_SEED, TrainResult, train

__all__ = [
    "ALGOS",
    "Agent",
    "EVAL_SEED",
    "TrainResult",
    "load_agent",
    "load_hyperparams",
    "make_config",
    "shipped_agents",
    "train",
]
