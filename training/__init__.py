"""Training, evaluation and comparisons with stable-baselines3 (``vsgym.training``).

Depends on ``vsgym.envs``; needs the ``[train]`` extra (install torch==2.13.0 first).
"""
