"""The eye-in-hand visual-servoing environments (Gymnasium, PyBullet): parts put together.

``ServoEnv`` composes four parts and owns the only step loop of the servo envs:

- the **sensor** (``vsgym.envs.sensor.EyeInHandCamera``, from a ``SensorConfig``);
- the **task** (``vsgym.envs.task.ServoTask`` or a subclass: target, goal, start,
  error model, reward, success, ``advance(dt)``);
- the **robot** (``vsgym.envs.robot.Robot``: twist -> joints);
- the **actuator** (action -> camera twist and focal rate: ``TwistAction`` here, the
  invariant controller with a zoom action in ``vsgym.envs.zoom_control``) and the
  **observation** (``FeatureObservation`` here, through ``vsgym.envs.layout``).

A new env id is a new configuration of these parts (see ``ZoomControlEnv``), a new task a
``ServoTask`` subclass, a new camera a model of ``vsgym.cameras``.

(About 550 lines: a quarter is ``ServoEnv``'s docstring, the env's spec in the Gymnasium
style, and the read-only properties that keep the env's public attributes.)
"""

from __future__ import annotations

import inspect
import math
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium.utils import EzPickle

from vsgym._checks import all_true, choice, finite_scalar
from vsgym._types import Pose
from vsgym.cameras import Camera, PinholeCamera
from vsgym.envs.actuation import TwistAction
from vsgym.envs.layout import FeatureObservation
from vsgym.envs.plant import TrueSystemVariation
from vsgym.envs.robot import Robot
from vsgym.envs.sensor import EyeInHandCamera, Measurement, SensorConfig
from vsgym.envs.task import (
    EpisodeModel,
    ErrorModel,
    MovingTargetTask,
    Outcome,
    ServoTask,
    StepState,
    feature_error,
    target_motion,
)
from vsgym.envs.world import World

__all__ = [
    "ServoEnv",
    "EpisodeModel",
    "TwistAction",
    "FeatureObservation",
    "RESET_OPTIONS",
    "env_parts",
    "constructor_arguments",
]

CameraKind = Literal["pinhole", "fisheye"]
FeatureSource = Literal["true", "detected", "raster"]
ObsMode = Literal["features", "image", "dict"]
RenderView = Literal["camera", "outside", "side_by_side"]
RENDER_VIEWS: tuple[str, ...] = ("camera", "outside", "side_by_side")

RESET_OPTIONS: tuple[str, ...] = ("errors",)
"""The keys ``reset(options=...)`` accepts."""


def constructor_arguments(cls, args: tuple, kwargs: dict) -> dict[str, Any]:
    """Every constructor argument of ``cls(*args, **kwargs)``, defaults filled in.

    Raises:
        TypeError: an argument ``cls`` does not take (the message names it).
    """
    bound = inspect.signature(cls.__init__).bind(None, *args, **kwargs)
    bound.apply_defaults()
    out = dict(bound.arguments)
    out.pop("self")
    out.update(out.pop("servo_kwargs", {}))  # the residual env's pass-through
    return out


def _servo_parts(a: dict[str, Any]) -> tuple[SensorConfig, ServoTask]:
    """The sensor configuration and the task of ``ServoEnv(**a)``."""
    sensor = SensorConfig(
        a["camera"],
        image_size=a["image_size"],
        focal=a["focal"],
        xi=a["xi"],
        zoom=a["zoom"],
        lens=a["lens"],
        features=a["feature_source"],
        pixel_noise=a["pixel_noise"],
    )
    task_kwargs = dict(
        target_scale=a["target_scale"],
        disc_radius=a["disc_radius"],
        difficulty=a["difficulty"],
        errors=ErrorModel(
            a["focal_error"],
            a["pp_error"],
            a["xi_error"],
            a["depth_error"],
            true_system=a["true_system"],
        ),
        success_translation=a["success_translation"],
        success_rotation=a["success_rotation"],
        failure_penalty=a["failure_penalty"],
        horizon=a["horizon"],
        start_rotation=a["start_rotation"],
    )
    motion = target_motion(a)
    if motion is not None:
        task: ServoTask = MovingTargetTask(target=a["target"], **motion, **task_kwargs)
    else:
        task = ServoTask(a["target"], **task_kwargs)
    return sensor, task


_MAKE_KWARGS = ("max_episode_steps", "disable_env_checker")


def env_parts(env_id: str, **kwargs: Any) -> tuple[SensorConfig, ServoTask]:
    """The sensor configuration and the task of ``gym.make(env_id, **kwargs)``, no PyBullet.

    Raises:
        gymnasium.error.Error: an unknown id.
        TypeError, ValueError: bad arguments, as ``gym.make`` would raise them.
    """
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(env_id)
    cls = load_env_creator(spec.entry_point)
    # arguments of gym.make itself, not of the env
    kwargs = {k: v for k, v in kwargs.items() if k not in _MAKE_KWARGS}
    return cls.parts(**{**spec.kwargs, **kwargs})


class ServoEnv(gym.Env, EzPickle):
    """Eye-in-hand visual servoing with a 6-DOF arm (xArm6) carrying a camera.

    **Task**: bring the camera back to the goal pose, from which the reference image of
    the target was taken, using image features.

    **Action** (``Box(-1, 1, (6,))``, or 7 with zoom): the camera twist (v, omega) in the
    camera frame, scaled by ``max_speed`` (m/s) and ``max_rotation_speed`` (rad/s); with
    ``zoom``, a 7th entry is the focal rate as a fraction of the lens' largest rate. NaN
    or infinite actions raise ``ValueError``; finite ones are clipped to [-1, 1].

    **Observation** (``obs_mode``):
        - "features": ``Box`` of 5N + 1 floats (``vsgym.envs.layout.servo_layout``; read
          them with ``env.unwrapped.layout.unpack(obs)``): current pixels and reference
          pixels, each scaled to [-1, 1] over the image (u / W * 2 - 1, v / H * 2 - 1; 0
          for a lost point), the visibility of each point (0 / 1), and the focal length
          scaled to [-1, 1] over the zoom range (0 without zoom).
        - "image": the camera image, ``Box(0, 255, (H, W, 3), uint8)``.
        - "dict": ``Dict(features=..., image=...)``.

    **Features** (``feature_source``): "true", the exact projection of the target points
    through the true camera; "detected", colour-blob centroids on the rendered image;
    "raster", the discs rasterized through the camera model (the detected pixels without
    rendering). ``pixel_noise`` adds Gaussian noise (px) to the features of every source.

    **Start**: the goal pose displaced by a random translation (normal, std 0.05 m x
    ``difficulty``) and rotation (tilt up to 10 deg x ``difficulty``, roll up to 30 deg x
    ``difficulty``; ``start_rotation``), redrawn until every point is visible and the arm
    reaches it. ``vsgym/PinholeServoHard-v0`` draws the roll up to 180 deg, the large
    rotations of Tahri et al.'s study, where IBVS on points retreats along the optical
    axis and fails (the camera-retreat problem).
    Calibration errors (``focal_error``, ``pp_error``, ``xi_error``) and per-point depth
    errors (``depth_error``) are drawn uniformly in +-range each episode and define the
    nominal model (``nominal_model``, an ``EpisodeModel``) that analytic controllers must
    use; the true model renders.

    **Reward** (``vsgym.envs.task.servo_reward``; each term in ``info["reward_terms"]``):
    ``progress``, 3 x the decrease of log(feature error + 0.001) over the step (feature
    error: mean distance between current and reference points in normalized image
    units, the size of the image; 2 with no point in view; with zoom, the current pixels
    rescaled to the reference image's focal first, so that zooming cannot stand in for
    an approach); ``time``, -0.01 per step;
    ``success``, +10; ``failure`` when a point is lost or a joint reaches its limit:
    -(``failure_penalty`` + 22.8 + 0.01 x the steps left to the horizon). The progress
    is potential-based shaping, so a policy cannot farm it; the failure cost exceeds
    anything the progress could give back plus the time cost of carrying on: ending an
    episode on a failure always returns less than carrying on (holding still included),
    so quitting never pays.

    **Episode end**: terminated on success (camera within ``success_translation`` m and
    ``success_rotation`` deg of the goal), on a lost point or at a joint limit; truncated
    at step ``horizon`` (300; the ids are registered without a separate time limit, so
    the two cannot disagree). ``info`` holds ``pose_error_m``,
    ``rotation_error_deg``, ``feature_error``, ``visible_count``, ``lost_points`` and
    ``end_reason`` ("success", "lost_features", "joint_limit" or None).

    **Moving target** (``target_speed`` > 0, ``vsgym/PinholeTrackServo-v0``): the target
    moves on a smooth random trajectory (``vsgym.envs.task.MovingTargetTask``: speed at
    most ``target_speed``, acceleration at most ``target_acceleration``, a new heading on
    average every ``target_turn_time`` s) and the goal moves with it; success is judged at
    step ``horizon`` (terminated there: the verdict is that step's): every point in view
    and the camera within the tolerances of the moving goal. ``info`` adds
    ``target_offset_m`` and ``target_speed``.

    Args:
        camera: "pinhole" or "fisheye" (unified model).
        zoom: add the focal rate to the action (pinhole only).
        target: a name of ``vsgym.targets.TARGET_NAMES``.
        target_scale: scale of the papers' point sets (they are 1 m away at the goal).
        image_size: (width, height) in pixels.
        focal: true focal length, px (default: the width for a pinhole, 500 px on
            640x480 for the fisheye).
        xi: unified-model parameter of the fisheye.
        feature_source: "true", "detected" or "raster".
        obs_mode: "features", "image" or "dict".
        obs_image_size: (width, height) of the image observation, px, resized from the
            rendered image (e.g. (84, 84) for a CNN policy); None: the camera's size.
        difficulty: scale of the random start displacement.
        start_rotation: largest start rotation (tilt, tilt, roll), deg, times
            ``difficulty``.
        pixel_noise: std of the noise on the features, px.
        focal_error, pp_error, xi_error, depth_error: half-ranges of the per-episode
            calibration errors (relative, px, absolute, relative).
        true_system: per-episode variation of the *true* camera, target and mount
            (``vsgym.errors.TrueSystemRanges`` or a dict of its fields: focal, pp,
            target_points, target_scale, mount_translation, mount_rotation; see
            ``vsgym.envs.plant``); the nominal model stays the documented one, and
            ``reset``'s ``info["true_system"]`` holds the episode's draw. None
            (default): the same true system every episode.
        control: "velocity" (motors + physics) or "kinematic".
        ik: the arm's inverse kinematics of the start poses: "pybullet" (the seeded
            tables' starts) or "newton" (resets about 3x faster, starts within 5e-7 m and
            rad of "pybullet"'s; see ``vsgym.envs.robot.Robot``).
        max_speed, max_rotation_speed: twist of a unit action.
        success_translation, success_rotation: success tolerances (m, deg).
        lens: (f_min, f_max, max_rate) of the zoom lens, px and px/s (default
            (0.5 f, 4 f, 2 f)); ``focal`` is the focal at the start of an episode.
        disc_radius: radius of the target's discs, m (default 25 mm, 6 mm for malis7,
            times ``target_scale`` / 0.3).
        failure_penalty: what a lost point or a joint limit costs beyond the bound
            that makes quitting never pay.
        target_speed: largest speed of a moving target, m/s (0: a static target).
        target_acceleration, target_turn_time: of a moving target (m/s^2, s).
        horizon: steps per episode (truncated there; a moving target's success is
            judged there).
        render_mode: None, "rgb_array" (``render()`` returns an image, see
            ``render_view``) or "human" (PyBullet GUI).
        render_view: what ``render()`` shows: "camera" (the eye-in-hand image),
            "outside" (a fixed camera looking at the arm and the target) or
            "side_by_side" (both, as in ``vsgym evaluate --video``).
        render_width, render_height: size of ``render()``'s image, px (default: the
            view's own size; ``gymnasium.wrappers.RecordVideo`` records it as is).

    Copies (``copy.deepcopy``, pickling) rebuild the env from these arguments
    (``gymnasium.utils.EzPickle``), with a PyBullet client of their own, before any
    ``reset``; an env dropped without ``close()`` disconnects its client when collected.

    Version history: v0, first release (``failure_penalty``, "raster" features, the
    moving target and ``true_system`` added later, defaults unchanged; the reward became
    progress shaping with a horizon-bounded failure cost, and ``horizon`` replaced the
    registered time limit).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30}

    def __init__(
        self,
        camera: CameraKind = "pinhole",
        *,
        zoom: bool = False,
        target: str = "square",
        target_scale: float = 0.3,
        image_size: tuple[int, int] | None = None,
        focal: float | None = None,
        xi: float = 1.71,
        feature_source: FeatureSource = "true",
        obs_mode: ObsMode = "features",
        obs_image_size: tuple[int, int] | None = None,
        difficulty: float = 1.0,
        start_rotation: tuple[float, float, float] = (10.0, 10.0, 30.0),
        pixel_noise: float = 0.0,
        focal_error: float = 0.0,
        pp_error: float = 0.0,
        xi_error: float = 0.0,
        depth_error: float = 0.0,
        true_system: Any = None,
        control: Literal["velocity", "kinematic"] = "velocity",
        ik: Literal["pybullet", "newton"] = "pybullet",
        max_speed: float = 0.1,
        max_rotation_speed: float = 0.5,
        success_translation: float = 0.002,
        success_rotation: float = 0.5,
        lens: tuple[float, float, float] | None = None,
        disc_radius: float | None = None,
        failure_penalty: float = 10.0,
        target_speed: float = 0.0,
        target_acceleration: float = 0.05,
        target_turn_time: float = 2.0,
        horizon: int = 300,
        render_mode: str | None = None,
        render_view: RenderView = "camera",
        render_width: int | None = None,
        render_height: int | None = None,
    ) -> None:
        args = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        EzPickle.__init__(self, **args)
        choice("obs_mode", obs_mode, ("features", "image", "dict"))
        sensor, task = _servo_parts(args)
        max_twist = np.array(
            [finite_scalar("max_speed", max_speed, positive=True)] * 3
            + [finite_scalar("max_rotation_speed", max_rotation_speed, positive=True)] * 3
        )
        self._assemble(
            sensor,
            task,
            TwistAction(max_twist, zoom),
            lambda cam: FeatureObservation(task.n_points, obs_mode, cam, obs_image_size),
            control=control,
            ik=ik,
            render_mode=render_mode,
            render_view=render_view,
            render_size=(render_width, render_height),
        )

    @classmethod
    def parts(cls, *args: Any, **kwargs: Any) -> tuple[SensorConfig, ServoTask]:
        """The sensor configuration and the task of ``cls(*args, **kwargs)``.

        A function of the configuration: no PyBullet client is opened (read the true
        camera with ``sensor.camera()``, the target with ``task.target``).

        Raises:
            TypeError: an argument the env does not take.
            ValueError: a bad value.
        """
        return cls._parts(constructor_arguments(cls, args, kwargs))

    @staticmethod
    def _parts(args: dict[str, Any]) -> tuple[SensorConfig, ServoTask]:
        return _servo_parts(args)

    def _assemble(
        self,
        sensor: SensorConfig,
        task: ServoTask,
        actuator,
        observation,
        *,
        control: str,
        ik: str = "pybullet",
        render_mode: str | None,
        render_view: str = "camera",
        render_size: tuple[int | None, int | None] = (None, None),
    ) -> None:
        """Build the world and the parts (``observation(camera0)`` makes the observation)."""
        gym.Env.__init__(self)
        if render_mode is not None:
            choice("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        self.render_mode = render_mode
        self.render_view = choice("render_view", render_view, RENDER_VIEWS)
        for name, v in zip(("render_width", "render_height"), render_size, strict=True):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v <= 0):
                raise ValueError(f"{name} must be a positive integer or None, got {v!r}")
        self.render_size = render_size
        self.task = task
        self.actuator = actuator
        self.max_twist = actuator.max_twist
        camera0 = sensor.camera()
        self.observation = observation(camera0)
        renders = (
            render_mode is not None or self.observation.needs_image or sensor.features == "detected"
        )
        # an env that renders nothing moves the target's body only for the images users ask
        self.world = World(gui=render_mode == "human", lazy_target=not renders)
        self.robot = Robot(self.world, control=control, hand_eye=sensor.mount, ik=ik)
        task.place(self.world)
        self.sensor = EyeInHandCamera(sensor, self.world, hide=(self.robot.body,))
        self.plant = TrueSystemVariation(task.errors.true_system, self, renders=renders)
        self.q_goal, err = self.robot.inverse_kinematics(task.goal_pose())
        if err > 1e-5:
            raise RuntimeError(f"the goal pose is out of the arm's reach (IK residual {err:.2e})")
        self.action_space = actuator.space
        self.observation_space = self.observation.space
        self.nominal_model: EpisodeModel | None = None
        self.uv_star = np.zeros((task.n_points, 2))
        self._uv_goal: np.ndarray | None = None
        self._T_wc: Pose = task.goal_pose()
        self._last: Measurement | None = None
        self._steps: int | None = None  # None until the first reset
        self._feature_error = 0.0  # of the last measurement: the progress reward's start
        self._view_renderer = None

    # --- the parts' state, read-only for users ----------------------------------------------
    @property
    def layout(self):
        """The ``ObservationLayout`` of the feature vector (``unpack`` reads observations)."""
        return self.observation.layout

    @property
    def n_points(self) -> int:
        """Number of target points."""
        return self.task.n_points

    @property
    def target(self):
        """The (scaled) target."""
        return self.task.target

    @property
    def disc_radius(self) -> float:
        """Radius of the target's discs, m."""
        return self.task.disc_radius

    @property
    def camera0(self) -> Camera:
        """The true camera at the start of an episode."""
        return self.sensor.camera0

    @property
    def camera(self) -> Camera:
        """The true camera now (a zoom changes it)."""
        return self.sensor.camera

    @property
    def zoom(self) -> bool:
        """Whether the camera has a zoom lens."""
        return self.sensor.camera0.zoom is not None

    @property
    def feature_source(self) -> str:
        """Where the features come from ("true", "detected" or "raster")."""
        return self.sensor.config.features

    @property
    def obs_mode(self) -> str:
        """The observation mode."""
        return self.observation.mode

    @property
    def camera_pose(self) -> Pose:
        """The camera pose T_wc now (world frame)."""
        return self._T_wc

    @property
    def T_wt(self) -> Pose:
        """The target's pose now (world frame)."""
        return self.world.target_pose

    @property
    def T_wc_goal(self) -> Pose:
        """The camera's goal pose now (world frame)."""
        return self.task.goal_pose()

    @property
    def success_translation(self) -> float:
        """Success tolerance in translation, m."""
        return self.task.success_translation

    @property
    def success_rotation(self) -> float:
        """Success tolerance in rotation, radians."""
        return self.task.success_rotation

    @property
    def steps(self) -> int:
        """Steps since the last reset (0 before the first)."""
        return self._steps or 0

    @property
    def last_measurement(self) -> Measurement | None:
        """The measurement of the last reset or step."""
        return self._last

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode from a random displacement of the goal pose.

        Args:
            seed: the episode's seed.
            options: optional ``{"errors": {...}}``: signed calibration and depth errors
                for this episode instead of the random draws, with the names and
                conventions of the constructor's ranges: ``focal`` (f_hat = f (1 + e)),
                ``pp`` (px, u0 and v0 shifted by e), ``xi`` (xi_hat = xi + e, fisheye)
                and ``depth``, a scalar or (N,) per-point relative errors (Z_hat_i =
                Z_i (1 + e_i)). Errors not named are drawn as usual; the start pose of a
                seed does not depend on them.

        Raises:
            ValueError: ``options`` is not a dict or has an unknown key; bad errors.
        """
        fixed = self._checked_options(options)
        super().reset(seed=seed)
        rng, task, sensor = self.np_random, self.task, self.sensor
        if task.draw_episode(rng, self.world):  # a new target size or distance
            self._uv_goal = None
        task.reset(self.world)
        true_system = self.plant.draw(rng, self)  # None: the nominal system, no draw
        sensor.reset()
        self.robot.reset_joints(self.q_goal)
        if self._uv_goal is None or true_system is not None:
            self._uv_goal = self._reference_image()
        self.uv_star = self._uv_goal
        self.nominal_model = self.plant.nominal_model(task, rng, self, fixed)
        q = task.sample_start(rng, sensor, self.robot, self.q_goal)
        self.robot.reset_joints(q)
        self._T_wc = self.robot.camera_pose()
        self._steps = 0
        task.start(rng)
        sensor.start()
        self.observation.reset(self)
        self.actuator.reset(self)
        m = self._measure()
        self.actuator.observe(m, self)
        state = self._state(m, joint_limit=False)
        errors = task.pose_errors(self._T_wc)
        fe = feature_error(m.uv, m.visible, self.uv_star, sensor.camera)
        self._feature_error = fe
        outcome = Outcome({}, None, False, False, errors, fe, task.start_info(state))
        info = self._info(m, outcome)
        if true_system is not None:
            info["true_system"] = true_system.to_dict()
        return self.observation(m, self), info

    def step(self, action):
        """Apply the action for one control period: the only step loop of the servo envs."""
        if self._steps is None:
            raise ValueError("call reset() before step(): this env has no episode yet")
        a = self._checked_action(action)
        twist, rate = self.actuator.command(a, self)
        self.sensor.open_shutter(self._T_wc, self.robot.dt)  # the motion blur's start
        self.robot.apply_twist(twist, self._T_wc)
        if rate is not None:
            self.sensor.zoom(rate, self.robot.dt)
        self.task.advance(self.robot.dt, self.world)
        self._steps += 1
        self._T_wc = self.robot.camera_pose()
        m = self._measure()
        self.actuator.observe(m, self)
        outcome = self.task.evaluate(self._state(m, self.robot.at_joint_limit()))
        self._feature_error = outcome.feature_error
        reward = float(sum(outcome.terms.values()))
        obs = self.observation(m, self)
        return obs, reward, outcome.terminated, outcome.truncated, self._info(m, outcome)

    def render(self):
        """The ``render_view`` image (``rgb_array``); the GUI draws itself in ``human`` mode."""
        if self.render_mode != "rgb_array":
            return None
        from vsgym.envs.video import grab_frame, outside_view

        if self.render_view == "camera":
            frame = self.camera_image()
        elif self.render_view == "outside":
            frame = outside_view(self)
        else:
            frame = grab_frame(self)
        width, height = self.render_size
        if width is None and height is None:
            return frame
        h, w = frame.shape[:2]
        size = (width or round(w * height / h), height or round(h * width / w))
        if size == (w, h):
            return frame
        from PIL import Image

        return np.asarray(Image.fromarray(frame).resize(size, Image.Resampling.BILINEAR))

    def close(self) -> None:
        """Release the PyBullet client; safe to call twice."""
        self.world.close()

    # --- images for users (video, figures) ------------------------------------------------------
    def camera_image(self) -> np.ndarray:
        """The eye-in-hand camera's RGB image now (the last measured one if it exists)."""
        if self._last is not None and self._last.image is not None:
            return self._last.image
        return self.sensor.render(self._T_wc)

    def view(self, camera: PinholeCamera, T_wc: Pose) -> np.ndarray:
        """An RGB image of the scene, arm included, from any pinhole camera at ``T_wc``."""
        from vsgym.envs.render import PinholeRenderer

        if self._view_renderer is None:
            self._view_renderer = PinholeRenderer(self.world.client_id)
        self.world.sync_target()
        return self._view_renderer.render(T_wc, camera=camera).rgb

    # --- helpers ----------------------------------------------------------------------------
    def _measure(self) -> Measurement:
        self._last = self.sensor.measure(
            self._T_wc, self.np_random, image=self.observation.needs_image
        )
        return self._last

    def _state(self, m: Measurement, joint_limit: bool) -> StepState:
        return StepState(
            self._T_wc, m, self.uv_star, self.sensor, self._steps, joint_limit, self._feature_error
        )

    def _reference_image(self) -> np.ndarray:
        """Pixels of the target at the goal, measured as the episode's features will be.

        With detected (or raster) features and a "measured" reference, the reference comes
        from the same detector at the goal, so that its small biases cancel there.
        """
        goal = self.task.goal_pose()
        if self.feature_source == "true" or self.task.reference == "exact":
            return self.sensor.camera.project(self.sensor.points_in_camera(goal))[0]
        m = self.sensor.measure(goal, noise=False)
        if not m.visible.all():
            raise RuntimeError(f"points {np.flatnonzero(~m.visible)} not detected at the goal")
        return m.uv

    def _checked_options(self, options: Any) -> dict | None:
        if options is None:
            return None
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        unknown = [k for k in options if k not in RESET_OPTIONS]
        if unknown:
            raise ValueError(
                f"unknown reset option {unknown[0]!r}; allowed: {', '.join(RESET_OPTIONS)}"
            )
        if "errors" not in options:
            return None
        return self.task.errors.check_fixed(options["errors"], self.n_points, self.camera0)

    def _checked_action(self, action) -> np.ndarray:
        """The action as floats clipped to [-1, 1]; a wrong shape or NaN raise ValueError."""
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not all_true(np.isfinite(a)):
            raise ValueError(f"action contains NaN or infinite values: {a}")
        return np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip without its Python wrappers

    def _info(self, m: Measurement, outcome: Outcome) -> dict:
        t_err, r_err = outcome.pose_errors
        return {
            "pose_error_m": float(t_err),
            "rotation_error_deg": math.degrees(r_err),  # np.rad2deg's value, as a float
            "feature_error": outcome.feature_error,
            "visible_count": int(np.count_nonzero(m.visible)),
            "lost_points": np.flatnonzero(~m.visible).tolist(),
            "end_reason": outcome.reason,
            "is_success": outcome.reason == "success",
            "reward_terms": outcome.terms,
            "uv": m.uv,
            "focal": float(self.sensor.camera.f),
            **outcome.info,
            **self.actuator.info(),
        }
