"""PyBullet eye-in-hand world and the Gymnasium environments (``vsgym.envs``).

Depends on ``vsgym`` core and ``vsgym.controllers``; needs the ``[envs]`` extra. Every
environment id is registered here, in one place, and listed in ``ENV_IDS``::

    import gymnasium as gym
    import vsgym.envs  # registers the ids
    env = gym.make("vsgym/FisheyeServo-v0", feature_source="detected")

The envs are made of parts (the Robot / Task / Env split of panda-gym, the camera
configuration of ManiSkill):

- ``sensor``: ``SensorConfig`` (camera model, image size, zoom lens, mount, feature
  source "true" / "detected" / "raster", pixel noise, exposure) and ``EyeInHandCamera``,
  whose ``measure(T_wc)`` gives a ``Measurement`` (pixels, visibility, image);
- ``task``: ``ServoTask`` (target, goal, start sampler, ``ErrorModel`` on
  ``vsgym.errors``, reward terms, success, ``advance(dt)``) and ``MovingTargetTask``;
  ``EpisodeModel``, the nominal model a policy may use;
- ``robot``: the arm (twist -> joints); ``world``: the PyBullet client and the target;
- ``actuation`` and ``layout``: action -> twist and focal rate; ``ObservationLayout``
  with ``pack`` / ``unpack``, the one place that knows index ranges;
- ``servo_env``: ``ServoEnv`` composes them and owns the only step loop;
  ``zoom_control.ZoomControlEnv`` is a configuration of the same parts and
  ``wrappers.ResidualAction`` (``ResidualServoEnv``) a ``gymnasium.Wrapper``, as is
  ``zoom_residual.ZoomResidualEnv`` (a correction of a tuned zoom rule);
- ``policies``, ``evaluation`` (``run_episode``, the one rollout loop), ``video``.

``env.unwrapped.layout.unpack(obs)`` reads a servo observation by name;
``servo_env.env_parts(id, **kwargs)`` gives an id's sensor configuration and task without
opening PyBullet.
"""

from gymnasium.envs.registration import register

ENTRY_POINT = "vsgym.envs.servo_env:ServoEnv"
BATCHED_ENTRY_POINT = "vsgym.envs.batched:BatchedServoEnv"

_SPECS = {
    "vsgym/PinholeServo-v0": {"camera": "pinhole"},
    "vsgym/ZoomServo-v0": {"camera": "pinhole", "zoom": True},
    "vsgym/FisheyeServo-v0": {"camera": "fisheye"},
    # large rolls (up to 180 deg, as in Tahri et al.'s study): IBVS on points retreats
    "vsgym/PinholeServoHard-v0": {"camera": "pinhole", "start_rotation": (10.0, 10.0, 180.0)},
    # a moving target (MovingTargetTask): track it, success judged at the horizon
    "vsgym/PinholeTrackServo-v0": {
        "camera": "pinhole",
        "target_speed": 0.02,
        "difficulty": 0.5,
        "success_translation": 0.02,
        "success_rotation": 2.0,
    },
}
MAX_EPISODE_STEPS = 300
"""The servo envs' default ``horizon``: each env ends its episodes there itself."""

# No ``max_episode_steps``: an env's ``horizon`` argument is its only episode length (a
# registered time limit could cut an episode before the horizon its reward counts on).
for _id, _kwargs in _SPECS.items():
    register(
        id=_id,
        entry_point=ENTRY_POINT,
        kwargs=_kwargs,
        # N sub-envs in numpy (vsgym.envs.batched): gym.make_vec(..., "vector_entry_point")
        vector_entry_point=None if "target_speed" in _kwargs else BATCHED_ENTRY_POINT,
    )

# residual RL: a learned correction of an analytic controller's twist (base="none": pure RL)
RESIDUAL_ENV_ID = "vsgym/ResidualServo-v0"
register(id=RESIDUAL_ENV_ID, entry_point="vsgym.envs.residual_env:ResidualServoEnv")

# zoom control: the invariant controller positions, the agent drives the zoom
ZOOM_CONTROL_ID = "vsgym/ZoomControl-v0"
ZOOM_CONTROL_HORIZON = 200
"""ZoomControl's default ``horizon``."""
register(id=ZOOM_CONTROL_ID, entry_point="vsgym.envs.zoom_control:ZoomControlEnv")

# zoom while tracking: a moving target, motion blur, per-episode target size and distance
ZOOM_TRACK_ID = "vsgym/ZoomTrack-v0"
ZOOM_TRACK_KWARGS = {
    "detection": "fast",
    "target_speed": 0.03,
    "target_acceleration": 0.15,
    "target_turn_time": 1.5,
    "exposure": 1.0 / 30.0,
    "target_scale_range": (0.2, 0.4),
    "goal_distance_range": (0.2, 0.5),
    "success_translation": 0.015,
    "success_rotation": 1.0,
}
"""The arguments that make ``vsgym/ZoomTrack-v0`` of ``ZoomControlEnv``."""
register(
    id=ZOOM_TRACK_ID,
    entry_point="vsgym.envs.zoom_control:ZoomControlEnv",
    kwargs=ZOOM_TRACK_KWARGS,
)

# residual zoom: a learned correction of the best tuned zoom rule's focal rate, on ZoomTrack
ZOOM_TRACK_RESIDUAL_ID = "vsgym/ZoomTrackResidual-v0"
register(
    id=ZOOM_TRACK_RESIDUAL_ID,
    entry_point="vsgym.envs.zoom_residual:ZoomResidualEnv",
    kwargs=ZOOM_TRACK_KWARGS,
)

HARD_ENV_ID = "vsgym/PinholeServoHard-v0"
"""The pinhole servo env with large start rolls (``start_rotation`` (10, 10, 180) deg)."""
TRACK_ENV_ID = "vsgym/PinholeTrackServo-v0"
"""The moving-target servo env (``vsgym.envs.task.MovingTargetTask``)."""

SERVO_ENV_IDS: tuple[str, ...] = tuple(_SPECS)
"""The servo envs (twist actions, every ``obs_mode``; analytic controllers act on them)."""
ZOOM_ENV_IDS: tuple[str, ...] = (ZOOM_CONTROL_ID, ZOOM_TRACK_ID)
"""The zoom-control envs (``ZoomControlEnv``: the agent drives the zoom only)."""
ZOOM_RESIDUAL_ENV_IDS: tuple[str, ...] = (ZOOM_TRACK_RESIDUAL_ID,)
"""The residual zoom envs (``vsgym.envs.zoom_residual.ZoomResidualEnv``: the action
corrects a tuned zoom rule's focal rate; zero is the rule)."""
ENV_IDS: tuple[str, ...] = SERVO_ENV_IDS + (RESIDUAL_ENV_ID,) + ZOOM_ENV_IDS + ZOOM_RESIDUAL_ENV_IDS
"""Every registered environment id."""

# -- the ids of the shipped models' env settings -------------------------------------------
# A model loads and runs on ``gym.make(id)`` of the id its record names, and ``vsgym train
# --env ID`` trains exactly ``gym.make(ID)``: settings a model needs are an id of their own.
# Each is a variant of a registered id (same entry point and arguments, plus
# the ones below), so it follows whatever its base registers.

from gymnasium.envs.registration import registry as _registry  # noqa: E402


def _register_variant(new_id: str, base_id: str, *, batched: bool = False, **kwargs) -> str:
    """Register ``new_id``: ``base_id`` plus ``kwargs`` (and its batched env if ``batched``)."""
    base = _registry[base_id]
    register(
        id=new_id,
        entry_point=base.entry_point,
        max_episode_steps=base.max_episode_steps,
        kwargs={**base.kwargs, **kwargs},
        vector_entry_point=base.vector_entry_point if batched else None,
    )
    return new_id


RESIDUAL_ERROR_GAIN_ID = _register_variant(
    "vsgym/ResidualServoErrorGain-v0",
    RESIDUAL_ENV_ID,
    base="points",
    failure_penalty=40.0,
    error_gain=50.0,
)
"""The residual env of ``training/models/residual-points-ppo.zip``: the points controller
as base, its feature error observed times 50, a failure penalty of 40."""
RESIDUAL_NO_BASE_ID = _register_variant(
    "vsgym/ResidualServoNoBase-v0", RESIDUAL_ENV_ID, base="none", residual_scale=1.0
)
"""Pure RL on the residual env (no base controller, a full unit twist per action): the env
of ``training/models/rl-ppo.zip``."""
ZOOM_CONTROL_FAST_ID = _register_variant(
    "vsgym/ZoomControlFast-v0", ZOOM_CONTROL_ID, detection="fast"
)
"""``vsgym/ZoomControl-v0`` on the fast detection path (``vsgym.envs.raster``, no
rendering): the training env of the shipped zoom agent ``envs/models/zoom_agent.zip``
(evaluated on rendered images, ``vsgym/ZoomControl-v0``)."""

PIXEL_ENV_ID = _register_variant(
    "vsgym/PinholeServoPixels-v0",
    "vsgym/PinholeServo-v0",
    obs_mode="image",
    obs_image_size=(84, 84),
    difficulty=0.5,
)
"""The pinhole servo env seen as 84x84 RGB images (resized from the rendered 128x128
image), at half the default start displacement: the env of the pixel-based (CNN)
agent."""

PRECISE_ENV_ID = _register_variant(
    "vsgym/PinholeServoPrecise-v0",
    "vsgym/PinholeServo-v0",
    batched=True,
    success_translation=0.001,
    success_rotation=0.25,
)
"""The pinhole servo env with half its success tolerance (1 mm, 0.25 deg): the training
env of ``training/models/pinhole-ppo.zip``, which is judged on ``vsgym/PinholeServo-v0``
(trained to stop at 2 mm, PPO creeps up to the tolerance; trained to 1 mm it gets there
sooner, and with margin for detected features)."""

MODEL_ENV_IDS: tuple[str, ...] = (
    RESIDUAL_ERROR_GAIN_ID,
    RESIDUAL_NO_BASE_ID,
    ZOOM_CONTROL_FAST_ID,
    PIXEL_ENV_ID,
    PRECISE_ENV_ID,
)
"""The variants registered for shipped models (``vsgym train`` and ``evaluate`` take them)."""

# -- residual envs without a cancellation trick (issue 13) ---------------------------------
# Non-planar targets, per-point depth errors whose depth-weighted sum is not near zero
# ("unbalanced"), and a true system drawn per episode, so that no fixed correction can
# memorise the plant. The nominal model stays the documented one.
TRUE_SYSTEM_RANGES: dict[str, float] = {
    "focal": 0.1,
    "pp": 4.0,
    "target_points": 0.1,
    "target_scale": 0.1,
    "mount_translation": 0.005,
    "mount_rotation": 2.0,
}
"""The true-system half-ranges of the varying-plant ids (``vsgym.errors.TrueSystemRanges``):
focal +-10 %, principal point +-4 px (128 px image), each target point +-10 % of the
target's radius per coordinate, target scale +-10 %, camera mount +-5 mm and +-2 deg per
axis."""
RESIDUAL_TAHRI6_ID = _register_variant(
    "vsgym/ResidualServoTahri6-v0",
    RESIDUAL_ENV_ID,
    target="tahri6",
    depth_distribution="unbalanced",
    true_system=dict(TRUE_SYSTEM_RANGES),
)
"""The residual env on the six non-coplanar points of Tahri et al. (2010, eq. 41), with
unbalanced depth errors and the varying true system ``TRUE_SYSTEM_RANGES``."""
RESIDUAL_MALIS7_ID = _register_variant(
    "vsgym/ResidualServoMalis7-v0",
    RESIDUAL_ENV_ID,
    target="malis7",
    depth_distribution="unbalanced",
    true_system=dict(TRUE_SYSTEM_RANGES),
)
"""The residual env on Malis' (2003) seven non-coplanar points, with unbalanced depth
errors and the varying true system ``TRUE_SYSTEM_RANGES``."""
TRUE_SYSTEM_ENV_IDS: tuple[str, ...] = (RESIDUAL_TAHRI6_ID, RESIDUAL_MALIS7_ID)
"""The residual ids with a varying true system (``vsgym study robustness-learned`` takes
them)."""
ENV_IDS += TRUE_SYSTEM_ENV_IDS
RESIDUAL_MALIS7_BROYDEN_ID = _register_variant(
    "vsgym/ResidualServoMalis7Broyden-v0",
    RESIDUAL_MALIS7_ID,
    base="points",
    base_interaction="broyden",
    base_depth="constant",
    base_gain=12,
    pp_error=120,
    error_gain=50,
    failure_penalty=40,
)
"""``vsgym/ResidualServoMalis7-v0`` on the broyden law (``points/broyden/constant@12``)
with principal-point errors up to +-120 px, the error x 50 observed and a failure penalty
of 40: the env of ``training/models/residual-malis7-broyden-ppo.zip``."""
MODEL_ENV_IDS += (RESIDUAL_MALIS7_BROYDEN_ID,)
