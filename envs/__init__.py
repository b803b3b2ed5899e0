"""PyBullet eye-in-hand world and the Gymnasium environments (``vsgym.envs``).

Depends on ``vsgym`` core and ``vsgym.controllers``; needs the ``[envs]`` extra.
The environments are registered here, in one place, as they land.
"""

ENV_IDS: tuple[str, ...] = ()
"""Every registered environment id; the env tests run over this list."""
