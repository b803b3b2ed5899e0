"""PyBullet eye-in-hand world and the Gymnasium environments (``vsgym.envs``).

Depends on ``vsgym`` core and ``vsgym.controllers``; needs the ``[envs]`` extra. Every
environment id is registered here, in one place, and listed in ``ENV_IDS``::

    import gymnasium as gym
    import vsgym.envs  # registers the ids
    env = gym.make("vsgym/FisheyeServo-v0", feature_source="detected")
"""

from gymnasium.envs.registration import register

ENTRY_POINT = "vsgym.envs.servo_env:ServoEnv"

_SPECS = {
    "vsgym/PinholeServo-v0": {"camera": "pinhole"},
    "vsgym/ZoomServo-v0": {"camera": "pinhole", "zoom": True},
    "vsgym/FisheyeServo-v0": {"camera": "fisheye"},
}
MAX_EPISODE_STEPS = 300

for _id, _kwargs in _SPECS.items():
    register(id=_id, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS, kwargs=_kwargs)

SERVO_ENV_IDS: tuple[str, ...] = tuple(_SPECS)
"""The ids of ``ServoEnv`` (twist actions, ``obs_mode`` features / image / dict)."""

ZOOM_CONTROL_HORIZON = 200
register(
    id="vsgym/ZoomControl-v0",
    entry_point="vsgym.envs.zoom_control:ZoomControlEnv",
    max_episode_steps=ZOOM_CONTROL_HORIZON,
    kwargs={"horizon": ZOOM_CONTROL_HORIZON},
)

ENV_IDS: tuple[str, ...] = SERVO_ENV_IDS + ("vsgym/ZoomControl-v0",)
"""Every registered environment id; the env checker tests run over this list."""
