"""Analytic controllers as policies of the servo environments.

A policy reads the env's observation (current pixels, visibility) and the episode's
*nominal* model (``env.unwrapped.nominal_model``: the wrong camera, depth estimates and
reference image), never the true one, and returns an action: the controller's twist
divided by the env's unit twist and clipped to [-1, 1].
"""

from __future__ import annotations

import numpy as np

from vsgym._checks import finite_scalar
from vsgym.controllers import FEATURE_SETS, IBVS, make_features
from vsgym.envs.servo_env import NominalModel

__all__ = ["AnalyticPolicy", "CONTROLLERS"]

CONTROLLERS: tuple[str, ...] = tuple(FEATURE_SETS)
"""Names of the analytic controllers: one per feature set of ``vsgym.controllers``."""


class AnalyticPolicy:
    """IBVS with a named feature set, as a policy.

    Args:
        controller: a name of ``CONTROLLERS`` ("points", "sdelta", "it", ...).
        gain: lambda, 1/s (the twist is -lambda L^+ e in m/s and rad/s).
        interaction: "current", "desired" or "mean" (see ``vsgym.controllers.IBVS``).

    In a zoom env, the focal rate comes from the heuristic zoom law
    (``vsgym.controllers.zoom.BorderSizeZoom``: zoom out near the border, keep the size
    in a band), and controllers whose features depend on the intrinsics see the pixels
    rescaled to the reference focal (the zoom encoder gives f / f0; pixels scale about
    the principal point with f); the invariant controller needs no such correction.

    Call ``reset(env)`` after each ``env.reset`` (it reads the new nominal model), then
    ``policy(obs)`` at every step.
    """

    def __init__(self, controller: str, *, gain: float = 1.0, interaction: str = "current") -> None:
        if controller not in FEATURE_SETS:
            raise ValueError(
                f"controller must be one of {', '.join(FEATURE_SETS)}; got {controller!r}"
            )
        self.name = controller
        self.gain = finite_scalar("gain", gain, positive=True)
        self.interaction = interaction
        self._ibvs: IBVS | None = None
        self._model: NominalModel | None = None

    def reset(self, env) -> None:
        """Build the controller from the env's nominal model of this episode."""
        model = env.unwrapped.nominal_model
        if model is None:
            raise ValueError("reset the env before the policy: it has no nominal model yet")
        self._model = model
        feats = make_features(self.name, model.camera, model.target)
        self._zoom_law = None
        if model.zoom is not None:
            from vsgym.controllers.zoom import BorderSizeZoom

            cam = model.camera
            self._zoom_law = BorderSizeZoom(cam.width, cam.height, model.zoom)
        self._invariant = getattr(feats, "intrinsics_invariant", False)
        # depths: the nominal ones at the goal, scaled by the apparent size (no oracle)
        self._ibvs = IBVS(
            feats,
            model.uv_star,
            model.depth_star,
            gain=self.gain,
            interaction=self.interaction,
            depth="estimated",
        )

    def twist(self, uv: np.ndarray) -> np.ndarray:
        """The controller's camera twist (6,) for current pixels (N, 2)."""
        if self._ibvs is None:
            raise ValueError("call policy.reset(env) after env.reset()")
        v, _ = self._ibvs.twist(uv)
        return v

    def __call__(self, obs) -> np.ndarray:
        """Action for an observation of the env (features or dict mode)."""
        feats = obs["features"] if isinstance(obs, dict) else obs
        m = self._model
        n = len(m.uv_star)
        size = np.array([m.camera.width, m.camera.height], dtype=float)
        uv = (np.asarray(feats[: 2 * n], dtype=float).reshape(n, 2) + 1) / 2 * size
        visible = np.asarray(feats[4 * n : 5 * n]) > 0.5
        if not visible.all():  # a lost point: stop (the env ends the episode)
            return np.zeros(6 + (m.zoom is not None), dtype=np.float32)
        if m.zoom is None:
            v = self.twist(uv)
        else:
            lens = m.zoom
            focal = lens.f_min + (float(feats[5 * n]) + 1) / 2 * (lens.f_max - lens.f_min)
            p0 = np.array([m.camera.u0, m.camera.v0])
            v = self.twist(uv if self._invariant else p0 + (m.focal0 / focal) * (uv - p0))
        if not np.all(np.isfinite(v)):
            v = np.zeros(6)
        action = np.clip(v / m.max_twist, -1.0, 1.0)
        if m.zoom is not None:
            new_focal = self._zoom_law(uv[None], np.array([focal]), m.dt)[0]
            rate = (new_focal - focal) / (m.dt * lens.max_rate)
            action = np.append(action, np.clip(rate, -1.0, 1.0))
        return action.astype(np.float32)
