"""The true system of an episode: per-episode draws of the true camera, target and mount.

``TrueSystemVariation`` owns what a ``ServoEnv`` needs to vary its plant (the ranges of
``vsgym.errors.TrueSystemRanges``, the documented nominal camera, target and mount) and
applies one draw (``vsgym.errors.TrueSystem``) at reset:

- the sensor's true camera (``camera0``): focal and principal point;
- the world's target: scale about the centroid and per-point 3-D perturbation (the
  task's ``target``, what the controller's model knows, stays the nominal one);
- the arm's camera mount: the camera at T_link_cam_nom @ D, the twists still mapped
  through the nominal mount (``Robot.set_mount``).

The goal pose is the true camera's (the reference image is the true camera's image
there), so success still means "back where the reference image was taken". With no
range set nothing is drawn and nothing changes: the env's episodes are the ones it had
before this module existed, bit for bit.

Rebuilding the target's PyBullet bodies costs about 6 ms and 120 kB that PyBullet
never frees (measured): an env that renders nothing (true or raster features, feature
observations, no ``render_mode``) moves only the points its features project, and its
bodies only when an image is asked for (its world's ``lazy_target``: a video,
``ServoEnv.view``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from vsgym.cameras import UnifiedCamera
from vsgym.envs.task import EpisodeModel
from vsgym.errors import ModelError, TrueSystem, TrueSystemRanges
from vsgym.geometry import invert, transform_points
from vsgym.targets import Target

__all__ = ["TrueSystemVariation"]


MAX_DRAWS = 100
"""Draws of the true system per reset before giving up (``TrueSystemVariation.draw``)."""
GOAL_MARGIN = 2.0
"""Pixels kept between a disc's edge and the image border at the goal."""


def _in_view(camera: Any, X: np.ndarray, disc_radius: float) -> bool:
    """Whether every disc at camera-frame points X lies in the image, ``GOAL_MARGIN`` inside."""
    uv, valid = camera.project_visible(X)
    margin = GOAL_MARGIN + camera.f * disc_radius / np.linalg.norm(X, axis=-1)
    lo = (uv >= margin[:, None]).all(axis=-1)
    hi = (uv <= np.array([camera.width, camera.height]) - margin[:, None]).all(axis=-1)
    return bool((valid & lo & hi).all())


class TrueSystemVariation:
    """The per-episode true system of one env (see the module docstring).

    Args:
        ranges: the half-ranges (all zero: the nominal system every episode, no draw).
        env: the ``ServoEnv`` being assembled (its sensor, world, robot and task).
        renders: whether the env renders images (a fisheye renderer fixes its camera).

    Raises:
        ValueError: a varying focal or principal point on a fisheye that renders (its
            renderer's lookup table is fixed).
    """

    def __init__(self, ranges: TrueSystemRanges, env: Any, *, renders: bool) -> None:
        self.ranges = ranges
        self.renders = renders
        self.camera = env.sensor.camera0  # the documented nominal camera
        self.target: Target = env.task.target
        self.mount = env.robot.hand_eye.copy()
        self.board = env.task.target.coplanar
        self.current: TrueSystem | None = None
        if (
            renders
            and isinstance(self.camera, UnifiedCamera)
            and (ranges.focal > 0 or ranges.pp > 0)
        ):
            raise ValueError(
                "a varying true focal or principal point needs a fisheye env that renders "
                "nothing (feature_source 'true' or 'raster', obs_mode 'features', no "
                f"render_mode); got true_system focal={ranges.focal}, pp={ranges.pp}"
            )

    @property
    def varies(self) -> bool:
        """Whether the true system is drawn per episode."""
        return self.ranges.varies

    def draw(self, rng: np.random.Generator, env: Any) -> TrueSystem | None:
        """Draw this episode's true system from ``rng`` and put it in place (None: none).

        Call after ``task.reset(world)`` (which places the target) and before the
        sensor's reset and the reference image. Draws are repeated (from ``rng``, so
        a seed still gives one episode) until every disc is in the true camera's image
        at the goal, ``GOAL_MARGIN`` px inside: a reference image with a point out of
        view would make the episode unsolvable.

        Raises:
            RuntimeError: no such draw in ``MAX_DRAWS``.
        """
        if not self.ranges.varies:
            return None
        t, world = self.target, env.world
        T_ct = invert(env.task.goal_pose()) @ world.target_pose  # the target at the goal
        for _ in range(MAX_DRAWS):
            plant = self.ranges.sample(rng, t.n_points)
            camera, points = plant.camera(self.camera), plant.points(t.points)
            if _in_view(camera, transform_points(T_ct, points), world.disc_radius):
                break
        else:
            raise RuntimeError(
                f"no true system with every disc in view at the goal in {MAX_DRAWS} draws: "
                f"true_system={self.ranges.to_dict()} is too wide for this camera and target"
            )
        env.sensor.camera0 = camera
        true_target = Target(t.name, points, t.desired_pose, t.source)
        world.set_target(
            true_target,
            world.target_pose,
            disc_radius=world.disc_radius,
            board=self.board,
        )
        env.robot.set_mount(self.mount @ plant.mount, nominal=self.mount)
        self.current = plant
        return plant

    def nominal_model(
        self, task: Any, rng: np.random.Generator, env: Any, fixed: ModelError | None
    ) -> EpisodeModel:
        """The episode's nominal model: the errors drawn on the *nominal* camera.

        Its ``focal0`` stays the true start focal (a zoom encoder reads the true lens).
        """
        model = task.draw_model(rng, self.camera, env.uv_star, env.max_twist, env.robot.dt, fixed)
        if env.sensor.camera0.f != model.focal0:
            model = dataclasses.replace(model, focal0=env.sensor.camera0.f)
        return model
