"""Zoom control: the invariant controller positions the camera, the agent drives the zoom.

Section 6 of Malis 2003 leaves zoom control open: zooming out keeps the target in view,
zooming in makes the detected features more precise, and both cannot hold at once.
Because the invariant features do not depend on the intrinsics, the positioning is left
to the invariant controller (nominal intrinsics, never the true focal) and the only
action is the focal rate.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from vsgym._checks import choice, finite_scalar
from vsgym.controllers import IBVS, InvariantFeatures
from vsgym.envs.layout import ObservationLayout
from vsgym.envs.sensor import Measurement, SensorConfig
from vsgym.envs.servo_env import ServoEnv
from vsgym.envs.task import (
    ErrorModel,
    MovingTargetTask,
    Outcome,
    ServoTask,
    StepState,
    feature_error,
    target_motion,
)

__all__ = [
    "decode_blob_diameter",
    "decode_focal",
    "encode_focal",
    "ZoomControlEnv",
    "OBSERVATION_NAMES",
    "ZoomTask",
    "ZoomTrackTask",
    "InvariantZoomAction",
    "ZoomObservation",
]

OBSERVATION_NAMES: tuple[str, ...] = (
    "margin_left",
    "margin_right",
    "margin_top",
    "margin_bottom",
    "spread_u",
    "spread_v",
    "visible_fraction",
    "focal",
    "servo_error",
    "blob_diameter",
    "time",
    "last_zoom_rate",
)
"""The entries of the observation vector, in order (see ``ZoomControlEnv``)."""

# the unit of the precision term: 0.1 px at f = 1000 px
_PRECISION_UNIT = 1e-4
_MAX_PRECISION_COST = 1.0  # per step: 3 px at f_min, far beyond any sound detection
_MAX_STEP_COST = _MAX_PRECISION_COST + 0.1 + 0.01
"""The largest step cost before it is spread over the horizon (precision, lost, time)."""
ZOOM_SUCCESS_REWARD = 10.0
"""Reward of a success at the horizon: above what the step costs of an episode (at most
1.11 in all) and the final term of a failure (at most 0) can give a failure."""
_FINAL_RANGE = 4.0  # the final term lies in [-2, 2]


class ZoomTask(ServoTask):
    """Position with the invariant controller while the agent zooms: the zoom env's task.

    Reward terms and success as in ``ZoomControlEnv``'s docstring; the reference image is
    the exact projection at the goal.

    Args:
        horizon: steps per episode.
        **kwargs: as for ``ServoTask``.
    """

    def __init__(self, *, horizon: int = 200, **kwargs: Any) -> None:
        super().__init__(reference="exact", horizon=horizon, **kwargs)

    def failure_cost(self, steps_left: int) -> float:
        """A joint limit's cost: more than carrying on to the horizon could ever cost.

        ``failure_penalty`` + the largest step cost of the steps left (each at most 1.11 /
        horizon) + the range of the final term (4).
        """
        return self.failure_penalty + _MAX_STEP_COST * steps_left / self.horizon + _FINAL_RANGE

    @staticmethod
    def detection_error_px(state: StepState) -> float:
        """Mean distance (px) of the visible detected points to their exact projection."""
        m = state.measurement
        if not m.visible.any():
            return float("nan")
        true_uv = state.sensor.project(state.T_wc)[0]
        return float(np.mean(np.linalg.norm(m.uv[m.visible] - true_uv[m.visible], axis=1)))

    def start_info(self, state: StepState) -> dict[str, Any]:
        """The detection error at the start."""
        return {"detection_error_px": self.detection_error_px(state)}

    def evaluate(self, state: StepState) -> Outcome:
        """Precision, lost points, time, the final accuracy at the horizon, joint limits."""
        m, camera = state.measurement, state.sensor.camera
        visible = m.visible
        t_err, r_err = self.pose_errors(state.T_wc)
        within = t_err < self.success_translation and r_err < self.success_rotation
        at_horizon = state.steps >= self.horizon
        limit = state.joint_limit
        det_err = self.detection_error_px(state)
        precision = det_err / camera.f / _PRECISION_UNIT if visible.any() else 0.0
        per_step = 1.0 / self.horizon  # the step costs are an average over the episode
        success = bool(at_horizon and visible.all() and within and not limit)
        terms = {
            "precision": -min(0.01 * precision, _MAX_PRECISION_COST) * per_step,
            "lost": -0.1 * float(np.mean(~visible)) * per_step,
            "time": 0.0 if within else -0.01 * per_step,
            "final": 0.0,
            "success": ZOOM_SUCCESS_REWARD if success else 0.0,
            "failure": -self.failure_cost(self.horizon - state.steps) if limit else 0.0,
        }
        if at_horizon:
            ratio = max(t_err / self.success_translation, r_err / self.success_rotation)
            terms["final"] = (
                float(np.clip(-np.log10(max(ratio, 1e-12)), -2, 2)) if visible.all() else -2.0
            )
        reason = "success" if success else "joint_limit" if limit else None
        fe = feature_error(m.uv, visible, state.uv_star, camera)
        # the horizon ends the task (final term, verdict): terminated, not a time limit
        return Outcome(
            terms, reason, limit or at_horizon, False, (t_err, r_err), fe,
            {"detection_error_px": det_err},
        )  # fmt: skip


class ZoomTrackTask(ZoomTask, MovingTargetTask):
    """``ZoomTask`` with the target moving as in ``MovingTargetTask``: zoom while tracking.

    The reward, success and episode end are ``ZoomTask``'s, judged against the moving
    goal (success at the horizon: every point detected, the camera within the tolerances
    of the goal as it is then); the trajectory is ``MovingTargetTask``'s. ``info`` adds
    ``target_offset_m`` and ``target_speed``.

    Args:
        **kwargs: as for ``ZoomTask`` and ``MovingTargetTask`` (``speed``,
            ``acceleration``, ``turn_time``, ``radius``).
    """

    def _motion_info(self) -> dict[str, Any]:
        return {
            "target_offset_m": self.offset.copy(),
            "target_speed": float(np.linalg.norm(self.velocity)),
        }

    def start_info(self, state: StepState) -> dict[str, Any]:
        """The detection error, the target's offset and speed at the start."""
        return {**super().start_info(state), **self._motion_info()}

    def evaluate(self, state: StepState) -> Outcome:
        """``ZoomTask.evaluate`` against the moving goal, with the target's motion."""
        outcome = super().evaluate(state)
        outcome.info.update(self._motion_info())
        return outcome


class InvariantZoomAction:
    """The zoom env's action: a focal rate; the invariant controller gives the twist.

    Args:
        max_twist: (6,) largest twist (m/s, rad/s): the controller's twist is clipped to it.
        gain: lambda of the invariant controller, 1/s.
        nominal_focal: the controller's focal, px (times the episode's focal error).
    """

    def __init__(self, max_twist: np.ndarray, gain: float, nominal_focal: float) -> None:
        self.max_twist = max_twist
        self.gain = gain
        self.nominal_focal = nominal_focal
        self.space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.twist = np.zeros(6)
        self.servo_error = float("nan")
        self.last_rate = 0.0
        self._controller: IBVS | None = None

    def reset(self, env: ServoEnv) -> None:
        """The controller of the episode: a fixed nominal focal, with the episode's error."""
        m = env.nominal_model
        nominal = m.camera.with_focal(self.nominal_focal * m.camera.f / env.camera0.f)
        self._controller = IBVS(
            InvariantFeatures(nominal), m.uv_star, m.depth_star, gain=self.gain, depth="desired"
        )
        self.last_rate = 0.0

    def observe(self, m: Measurement, env: ServoEnv) -> None:
        """The invariant controller's next twist and error norm; zero while a point is lost."""
        self.twist, self.servo_error = np.zeros(6), float("nan")
        if not m.visible.all():
            return
        v, e = self._controller.twist(m.uv)
        if np.all(np.isfinite(v)):
            self.twist, self.servo_error = v, float(np.linalg.norm(e))

    def command(self, a: np.ndarray, env: ServoEnv) -> tuple[np.ndarray, float]:
        """The controller's twist (clipped) and the focal rate (px/s) of action ``a``."""
        rate = float(a[0])
        self.last_rate = rate
        twist = np.clip(self.twist, -self.max_twist, self.max_twist)
        return twist, rate * env.sensor.camera.zoom.max_rate

    def info(self) -> dict[str, Any]:
        """The controller's error norm and twist for the next step."""
        return {"servo_error": self.servo_error, "twist": self.twist.copy()}


def encode_focal(f: float, lens) -> float:
    """The observation's focal entry: log scale, -1 at ``lens.f_min``, 1 at ``lens.f_max``."""
    return 2 * math.log(f / lens.f_min) / math.log(lens.f_max / lens.f_min) - 1


def decode_focal(x: float, lens) -> float:
    """The focal length (px) of an observation's focal entry (``encode_focal``'s inverse)."""
    return lens.f_min * (lens.f_max / lens.f_min) ** ((x + 1) / 2)


def decode_blob_diameter(x: float) -> float:
    """The mean apparent disc diameter (px) of the observation's ``log2(d / 8) / 3``."""
    return 8.0 * 2 ** (3 * x)


class ZoomObservation:
    """What a zoom operator sees (``OBSERVATION_NAMES``), no ground truth."""

    layout = ObservationLayout(tuple((name, ()) for name in OBSERVATION_NAMES))
    mode = "features"
    needs_image = False

    def __init__(self, actuator: InvariantZoomAction, horizon: int) -> None:
        self.actuator = actuator
        self.horizon = horizon
        self.space = self.layout.space()

    def reset(self, env: ServoEnv) -> None:
        """Nothing to prepare per episode."""

    def __call__(self, m: Measurement, env: ServoEnv) -> np.ndarray:
        """The observation of a measurement."""
        cam = env.sensor.camera
        lens, visible, uv = cam.zoom, m.visible, m.uv
        size = np.array([cam.width, cam.height], dtype=float)
        obs = np.zeros(len(OBSERVATION_NAMES))
        if visible.any():
            lo, hi = uv[visible].min(axis=0) / size, uv[visible].max(axis=0) / size
            obs[0:4] = lo[0], 1 - hi[0], lo[1], 1 - hi[1]
            obs[4:6] = hi - lo
            d = 2 * np.sqrt(m.pixels[: env.n_points][visible] / np.pi)
            obs[9] = np.log2(np.mean(d) / 8.0) / 3
        obs[6] = visible.mean()
        obs[7] = encode_focal(cam.f, lens)
        err = self.actuator.servo_error
        obs[8] = np.log10(err) / 3 if np.isfinite(err) and err > 0 else 1.0
        obs[10] = 2 * env.steps / self.horizon - 1
        obs[11] = self.actuator.last_rate
        return self.layout.pack(**dict(zip(OBSERVATION_NAMES, np.clip(obs, -10, 10))))


def _zoom_parts(a: dict[str, Any]) -> tuple[SensorConfig, ZoomTask]:
    """The sensor configuration and the task of ``ZoomControlEnv(**a)``."""
    f_min = finite_scalar("f_min", a["f_min"], positive=True)
    f_max = finite_scalar("f_max", a["f_max"], positive=True)
    choice("detection", a["detection"], ("rendered", "fast"))
    initial = a["initial_focal"]
    sensor = SensorConfig(
        "pinhole",
        image_size=a["image_size"],
        focal=f_min,
        zoom=True,
        lens=(f_min, f_max, finite_scalar("max_zoom_rate", a["max_zoom_rate"], positive=True)),
        features="detected" if a["detection"] == "rendered" else "raster",
        exposure=a["exposure"],
        initial_focal=finite_scalar(
            "initial_focal", f_min if initial is None else initial, positive=True
        ),
    )
    sensor.camera()  # checks the focal range
    task_kwargs = dict(
        target="malis7",
        horizon=a["horizon"],
        disc_radius=a["disc_radius"],
        difficulty=a["difficulty"],
        errors=ErrorModel(focal=a["focal_error"], depth=a["depth_error"]),
        success_translation=a["success_translation"],
        success_rotation=a["success_rotation"],
        target_scale_range=a["target_scale_range"],
        goal_distance_range=a["goal_distance_range"],
    )
    motion = target_motion(a)
    task = ZoomTask(**task_kwargs) if motion is None else ZoomTrackTask(**motion, **task_kwargs)
    return sensor, task


class ZoomControlEnv(ServoEnv):
    """The zoom of an eye-in-hand camera servoed by Malis' invariant controller.

    The arm carries a zooming pinhole camera (lens ``f_min`` to ``f_max`` px, the 8x
    range of the paper's 5.9-47.2 mm lens) that sees the malis7 target of seven small
    discs; features are colour blobs **detected** on the rendered image, so a small
    target gives imprecise centroids and a target that overflows the image loses points.

    **Positioning**: at every step the invariant controller (``vsgym.controllers``,
    ``InvariantFeatures`` with IBVS, gain ``gain``, the desired depths) computes the 6-DOF
    twist from the detected pixels with a *nominal* camera whose focal length is fixed
    (``nominal_focal``, times the episode's focal error): it never knows the true focal.
    While a point is lost the controller holds still, so zooming out can bring it back.

    **Action**: ``Box(-1, 1, (1,))``, the focal rate as a fraction of the lens' fastest
    (``max_zoom_rate`` px/s). NaN or infinite actions raise ``ValueError``.

    **Observation** (``Box``, 12 floats, ``OBSERVATION_NAMES``): what a zoom operator
    sees, no ground truth: the margins of the detected points to the left, right, top
    and bottom image borders (fractions of the image size), the spread of the points
    (extent over image size), the visible fraction of the points, the focal length
    (log scale, -1 at ``f_min``, 1 at ``f_max``), the servo error (log10 of the norm of
    the invariant error, / 3), the mean apparent disc diameter (log2(d / 8 px) / 3), the
    elapsed time (-1 at the start, 1 at the horizon) and the last zoom action.

    **Reward** (each term in ``info["reward_terms"]``). Step costs, each divided by the
    horizon (over an episode they average, and sum to at most 1.11):
        - ``precision``: -0.01 x the mean detection error of the visible points in
          normalized image units (pixels / f, i.e. radians), per 1e-4 rad (0.1 px at
          f = 1000 px), capped at 1. It rewards zooming in: a centroid error of a fraction
          of a pixel is smaller, in the scene, at a long focal.
        - ``lost``: -0.1 x the fraction of points not detected.
        - ``time``: -0.01 while the camera is outside the success tolerance.
    At the horizon:
        - ``final``: the final positioning accuracy, -log10(max(translation error /
          ``success_translation``, rotation error / ``success_rotation``)) clipped to
          [-2, 2]; -2 if a point is lost then (at most 0 unless the episode succeeds).
        - ``success``: +10 on success.
    And ``failure`` when a joint reaches its limit (the episode ends): ``failure_penalty``
    (10) + 1.11 x the steps left / horizon + 4, more than carrying on to the horizon can
    cost.
    **The reward contract**: from the same start, every success returns more than every
    failure (by at least 10 - 1.11), and quitting never pays. No term names a target size:
    the agent finds the trade-off itself.

    **Episode**: ``horizon`` steps of 1/30 s (terminated there, with the final term and
    the verdict; the elapsed time is in the observation), from a start drawn as in
    ``ServoEnv`` (``difficulty``) such that every point is in view at the widest focal;
    the lens starts at ``initial_focal`` (default ``f_min``). **Success**: at the horizon,
    every point detected and the camera within ``success_translation`` m and
    ``success_rotation`` deg of the goal. The reference image is the exact projection
    of the target at the goal (taken once, carefully, not by the detector).

    Defaults: 320x240 image, f from 300 to 2400 px at up to 1500 px/s, discs of 3 mm
    radius 30 cm away at the goal (3 px at ``f_min``, 24 px at ``f_max``; the target
    overflows the image beyond about 1900 px), gain 2 /s, 200 steps (6.7 s), start
    difficulty 0.7 (3.5 cm translation std, up to 7 deg tilt and 21 deg roll), success
    within 2 mm and 0.5 deg.

    ``info`` adds to ``ServoEnv``'s: ``detection_error_px`` (mean over visible points),
    ``servo_error`` and ``twist``; ``detection`` holds the last detected pixels,
    visibility and blob sizes (what the heuristic zoom law reads). ``reset`` takes the
    options of ``ServoEnv.reset`` (``{"errors": {"focal": e, "depth": ...}}``).

    **Tracking** (``vsgym/ZoomTrack-v0``, where the trade-off is open): the same env with
    a moving target, motion blur and a new target every episode, so that no focal and no
    fixed rule fits every episode:

    - the target moves on ``MovingTargetTask``'s smooth random trajectory (speed at most
      ``target_speed`` = 3 cm/s, acceleration at most ``target_acceleration`` = 15
      cm/s^2, a new heading on average every ``target_turn_time`` = 1.5 s, within 8 cm
      of its start) and the goal moves with it (``ZoomTrackTask``); the invariant
      controller tracks it with a lag of about v / gain (up to 1.5 cm), which swings
      with every turn of the target and which a narrow field of view turns into lost
      points;
    - each image integrates the motion over ``exposure`` = 1/30 s (a whole control
      period; ``SensorConfig.exposure``): the raster discs are drawn at sub-frames about
      a pixel of image motion apart and averaged, then detected, so a disc moving fast
      in the image (a fast zoom, a fast transient, a long focal) is smeared, its centroid
      lags, and a disc smeared over about 1.5 times its diameter is not detected;
    - per episode, drawn from the env's generator at reset: the target's scale uniform
      among 9 values of ``target_scale_range`` (0.2-0.4: discs of 2-4 mm radius on a
      target 2.4-4.8 cm wide) and its mean depth at the goal uniform in
      ``goal_distance_range`` (0.2-0.5 m): the focal at which the target fills the
      image varies 5-fold between episodes;
    - success within 1.5 cm and 1 deg of the moving goal at the horizon (the lag
      included), every point detected then.

    Features on the fast detection path (the raster discs, blurred); ``detection=
    "rendered"`` renders and averages the sub-frames in PyBullet instead (about K times
    the cost of a rendered step). Spaces, reward terms, start and end are those above;
    ``info`` adds ``target_offset_m`` and ``target_speed``.

    **Parts**: a configuration of ``ServoEnv``'s parts: a zoom ``SensorConfig`` (detected
    or raster features), ``ZoomTask`` (reward, success at the horizon, exact reference),
    ``InvariantZoomAction`` (the controller in the loop) and ``ZoomObservation``; the step
    loop is ``ServoEnv.step``.

    Args:
        image_size: (width, height) px.
        f_min, f_max: focal range of the lens, px.
        max_zoom_rate: fastest focal change, px/s.
        initial_focal: focal at the start of each episode (fixed-zoom baselines set it
            and never zoom).
        nominal_focal: the controller's focal (default sqrt(f_min f_max)).
        gain: lambda of the invariant controller, 1/s.
        horizon: steps per episode.
        disc_radius: radius of the target's discs, m.
        detection: "rendered" (colour blobs on the rendered image) or "fast" (the discs
            rasterized through the camera model, ``vsgym.envs.raster``: the same pixels
            without rendering, for training; evaluate on "rendered").
        difficulty, focal_error, depth_error, control, ik: as for ``ServoEnv``.
        success_translation, success_rotation: as for ``ServoEnv``.
        target_speed, target_acceleration, target_turn_time: a moving target, as for
            ``ServoEnv`` (0: static).
        exposure: exposure time of each image, s, at most one step (0: no motion blur).
        target_scale_range: (lo, hi) of the target's per-episode scale (None: 0.3).
        goal_distance_range: (lo, hi) of the target's per-episode mean depth at the goal,
            m (None: 0.295 m).
        render_mode, render_view, render_width, render_height: as for ``ServoEnv``.

    Version history: v0, first release (the moving target, motion blur and per-episode
    target arguments added later, defaults unchanged; ``vsgym/ZoomTrack-v0`` sets them).
    """

    def __init__(
        self,
        *,
        image_size: tuple[int, int] = (320, 240),
        f_min: float = 300.0,
        f_max: float = 2400.0,
        max_zoom_rate: float = 1500.0,
        initial_focal: float | None = None,
        nominal_focal: float | None = None,
        gain: float = 2.0,
        horizon: int = 200,
        disc_radius: float = 0.003,
        detection: str = "rendered",
        difficulty: float = 0.7,
        focal_error: float = 0.0,
        depth_error: float = 0.0,
        control: str = "kinematic",
        ik: str = "pybullet",
        success_translation: float = 0.002,
        success_rotation: float = 0.5,
        target_speed: float = 0.0,
        target_acceleration: float = 0.05,
        target_turn_time: float = 2.0,
        exposure: float = 0.0,
        target_scale_range: tuple[float, float] | None = None,
        goal_distance_range: tuple[float, float] | None = None,
        render_mode: str | None = None,
        render_view: str = "camera",
        render_width: int | None = None,
        render_height: int | None = None,
    ) -> None:
        pickled = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        EzPickle.__init__(self, **pickled)
        self.detection_path = choice("detection", detection, ("rendered", "fast"))
        sensor, task = _zoom_parts(pickled)
        self.initial_focal = sensor.initial_focal
        f_min, f_max = sensor.lens[:2]
        self.horizon = task.horizon
        self.nominal_focal = finite_scalar(
            "nominal_focal",
            math.sqrt(f_min * f_max) if nominal_focal is None else nominal_focal,
            positive=True,
        )
        self.gain = finite_scalar("gain", gain, positive=True)
        max_twist = np.array([0.1] * 3 + [0.5] * 3)  # ServoEnv's defaults
        actuator = InvariantZoomAction(max_twist, self.gain, self.nominal_focal)
        self._assemble(
            sensor,
            task,
            actuator,
            lambda camera: ZoomObservation(actuator, task.horizon),
            control=control,
            ik=ik,
            render_mode=render_mode,
            render_view=render_view,
            render_size=(render_width, render_height),
        )

    @staticmethod
    def _parts(args: dict[str, Any]) -> tuple[SensorConfig, ServoTask]:
        return _zoom_parts(args)

    @property
    def detection(self) -> dict[str, np.ndarray]:
        """The last detection: pixels ``uv``, ``visible`` and blob ``pixels`` (areas)."""
        m = self.last_measurement
        if m is None:
            return {}
        return {"uv": m.uv, "visible": m.visible, "pixels": m.pixels}
