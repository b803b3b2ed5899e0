"""The one model of the controller's errors: calibration and depth errors of the nominal model.

Conventions (Malis 2003 sec. 5; the robustness maps, the envs, the studies and the CLI
all use them):

- ``focal``: relative focal error, f_hat = f (1 + e), e > -1;
- ``pp``: principal-point shift in pixels, u0_hat = u0 + e_u, v0_hat = v0 + e_v (one
  value shifts both);
- ``xi``: absolute error of the unified model's parameter, xi_hat = xi + e;
- ``depth``: relative depth errors, Z_hat_i = Z_i (1 + e_i), one uniform scale or one
  value per point, each > -1 (depth in the camera's convention, ``camera.depth``).

An error left at ``None`` is not specified: it counts as zero in ``nominal_camera`` /
``nominal_depths``, and an env drawing its errors at random draws it as usual
(``with_fixed``); ``to_dict`` leaves it out, so ``to_dict`` is exactly the
``env.reset(options={"errors": ...})`` dictionary.

**The true system** (``TrueSystemRanges``, ``TrueSystem``): the envs can also draw the
*true* camera, target and camera mount per episode about the documented nominal ones, so
that no fixed correction can memorise the plant. The controller's model stays the
documented nominal one with its ``ModelError``: the errors a controller faces are then
true-vs-nominal. Conventions of a draw (all zero: the nominal system itself):

- ``focal``: f = f_nom (1 + p); ``pp``: u0 = u0_nom + p_u, v0 = v0_nom + p_v (px);
- ``target_scale``: X_i = c + (1 + s) (X_nom_i - c) about the points' centroid c;
- ``target_points``: then X_i += r_i rho, each coordinate of r_i uniform in
  +-``target_points`` and rho the target's radius (RMS distance of its nominal points
  from c): a per-point perturbation of the 3-D points (a planar target leaves its plane);
- ``mount_translation`` (m) and ``mount_rotation`` (deg): the true camera is at
  T_link_cam = T_link_cam_nom @ D, D = (Rotation.from_rotvec(r), t) with each coordinate
  of t and r uniform in +-range, in the nominal camera frame; the arm still maps twists
  through the nominal mount (a hand-eye calibration error: the true camera moves by
  Ad(D^-1) of the commanded twist).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from vsgym._checks import finite_scalar, float_array, positive_int
from vsgym._types import FloatArray, Pose

__all__ = [
    "ERROR_NAMES",
    "ModelError",
    "ErrorRanges",
    "TRUE_SYSTEM_NAMES",
    "TrueSystemRanges",
    "TrueSystem",
]

ERROR_NAMES: tuple[str, ...] = ("focal", "pp", "xi", "depth")
"""The error names, in the order a random draw takes them."""


def _has_xi(camera: Any) -> bool:
    """Whether the camera model has the unified model's parameter xi."""
    return any(f.name == "xi" for f in dataclasses.fields(camera))


def _relative(name: str, value: Any) -> float:
    value = finite_scalar(name, value)
    if value <= -1:
        raise ValueError(f"{name} must be > -1 (a relative error), got {value!r}")
    return value


@dataclass(frozen=True)
class ModelError:
    """Errors of the controller's model with respect to the true system.

    Args:
        focal: relative focal error (f_hat = f (1 + e)), > -1; None: not specified.
        pp: principal-point shift in pixels, one value for u0 and v0 or a pair
            (e_u, e_v); None: not specified.
        xi: absolute error of xi (unified cameras only); None: not specified.
        depth: relative depth error, a uniform scale or one value per point (a
            sequence), each > -1; None: not specified.

    Raises:
        TypeError, ValueError: a value that is not a finite number (or sequence of
            them) in its range; the message names it.
    """

    focal: float | None = None
    pp: float | tuple[float, float] | None = None
    xi: float | None = None
    depth: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.focal is not None:
            set_(self, "focal", _relative("focal error", self.focal))
        if self.pp is not None:
            if np.ndim(self.pp) == 0:
                set_(self, "pp", finite_scalar("pp error", self.pp))
            else:
                pair = tuple(self.pp)
                if len(pair) != 2:
                    raise ValueError(
                        f"pp error must be a number or a pair (e_u, e_v), got {self.pp!r}"
                    )
                set_(self, "pp", tuple(finite_scalar("pp error", e) for e in pair))
        if self.xi is not None:
            set_(self, "xi", finite_scalar("xi error", self.xi))
        if self.depth is not None:
            if np.ndim(self.depth) == 0:
                set_(self, "depth", _relative("depth error", self.depth))
            elif np.ndim(self.depth) == 1 and len(self.depth) > 0:
                set_(self, "depth", tuple(_relative("depth error", e) for e in self.depth))
            else:
                raise ValueError(
                    f"depth error must be a number or a non-empty sequence, got {self.depth!r}"
                )

    # --- the nominal model ----------------------------------------------------------------
    @property
    def pp_uv(self) -> tuple[float, float]:
        """The principal-point shifts (e_u, e_v) in pixels (0 where not specified)."""
        if self.pp is None:
            return 0.0, 0.0
        if isinstance(self.pp, tuple):
            return self.pp
        return self.pp, self.pp

    def nominal_camera(self, camera: Any, *, clip_xi: bool = False) -> Any:
        """The controller's camera: ``camera`` (the true one) with these errors, no zoom lens.

        Args:
            camera: the true camera (any model of ``vsgym.cameras``).
            clip_xi: clip xi_hat at 0 (an env's random draws near xi = 0) instead of
                refusing a negative xi_hat.

        Raises:
            ValueError: an xi error for a camera without xi, or a negative xi_hat.
        """
        e_u, e_v = self.pp_uv
        changes: dict[str, Any] = {"zoom": None}
        if self.focal is not None:
            changes["f"] = camera.f * (1.0 + self.focal)
        if self.pp is not None:
            changes["u0"] = camera.u0 + e_u
            changes["v0"] = camera.v0 + e_v
        if self.xi is not None:
            if not _has_xi(camera):
                raise ValueError(
                    f"the xi axis needs a unified camera, got a {type(camera).__name__}"
                )
            xi = camera.xi + self.xi
            if xi < 0 and not clip_xi:
                raise ValueError(f"xi_hat = xi + e must be >= 0, got {camera.xi} + {self.xi}")
            changes["xi"] = max(0.0, xi)
        return dataclasses.replace(camera, **changes)

    def nominal_depths(self, depth: Any) -> FloatArray:
        """The controller's depth estimates Z_hat_i = Z_i (1 + e_i) of the true depths (..., N).

        Raises:
            ValueError: per-point errors whose count is not N.
        """
        z = np.array(depth, dtype=float)
        if self.depth is None:
            return z
        if isinstance(self.depth, tuple):
            if z.ndim == 0 or z.shape[-1] != len(self.depth):
                raise ValueError(
                    f"{len(self.depth)} per-point depth errors for depths of shape {z.shape}"
                )
            return z * (1.0 + np.asarray(self.depth))
        return z * (1.0 + self.depth)

    # --- combining and serializing ---------------------------------------------------------
    def with_fixed(self, fixed: ModelError) -> ModelError:
        """These errors with every error that ``fixed`` specifies replaced by its value."""
        given = {f.name: getattr(fixed, f.name) for f in dataclasses.fields(fixed)}
        return dataclasses.replace(self, **{k: v for k, v in given.items() if v is not None})

    def to_dict(self) -> dict[str, Any]:
        """The specified errors as the env's ``reset(options={"errors": ...})`` dictionary.

        ``{"focal": e, "pp": e or [e_u, e_v], "xi": e, "depth": e or [e_1, ...]}``, the
        errors not specified left out; JSON-ready (floats and lists).
        """
        out: dict[str, Any] = {}
        for name in ERROR_NAMES:
            value = getattr(self, name)
            if value is not None:
                out[name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, errors: Mapping[str, Any]) -> ModelError:
        """Errors from a ``to_dict`` / ``reset(options={"errors": ...})`` dictionary.

        Raises:
            TypeError: ``errors`` is not a mapping.
            ValueError: an unknown name (the message lists the allowed ones) or value.
        """
        if not isinstance(errors, Mapping):
            raise TypeError(f"errors must be a dict, got {type(errors).__name__}")
        unknown = [k for k in errors if k not in ERROR_NAMES]
        if unknown:
            raise ValueError(
                f"error name must be one of {', '.join(map(repr, ERROR_NAMES))}; got {unknown[0]!r}"
            )
        return cls(**dict(errors))


@dataclass(frozen=True)
class ErrorRanges:
    """Half-ranges of errors drawn uniformly per episode (or per run): e ~ U(-r, r).

    Args:
        focal: relative focal error half-range, in [0, 1).
        pp: principal-point half-range in pixels, >= 0 (u0 and v0 drawn apart).
        xi: xi half-range, >= 0 (drawn for unified cameras only).
        depth: relative depth half-range, in [0, 1) (drawn per point).
    """

    focal: float = 0.0
    pp: float = 0.0
    xi: float = 0.0
    depth: float = 0.0

    def __post_init__(self) -> None:
        for name in ERROR_NAMES:
            value = finite_scalar(f"{name}_error", getattr(self, name), nonneg=True)
            if name in ("focal", "depth") and value >= 1:
                raise ValueError(f"{name}_error must be < 1 (a relative error), got {value!r}")
            object.__setattr__(self, name, value)

    def sample(self, rng: np.random.Generator, n_points: int, *, xi: bool) -> ModelError:
        """One draw, in a fixed order: focal, pp of u0, pp of v0, xi (if ``xi``), N depths.

        Every error is drawn even where its range is 0, so the stream of ``rng`` after a
        draw does not depend on the ranges.

        Args:
            rng: the generator (the env's ``np_random``).
            n_points: number of points N (one depth error each).
            xi: whether the camera has xi (a unified camera).
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        n_points = positive_int("n_points", n_points)
        focal = float(rng.uniform(-self.focal, self.focal))
        pp = (float(rng.uniform(-self.pp, self.pp)), float(rng.uniform(-self.pp, self.pp)))
        e_xi = float(rng.uniform(-self.xi, self.xi)) if xi else None
        depth = tuple(float(e) for e in rng.uniform(-self.depth, self.depth, n_points))
        return ModelError(focal=focal, pp=pp, xi=e_xi, depth=depth)

    def scaled(self, factor: float) -> ErrorRanges:
        """These ranges times ``factor`` (an error box larger than training's, ``factor`` > 1).

        Raises:
            ValueError: a factor <= 0, or a scaled relative range >= 1 (the message names it).
        """
        factor = finite_scalar("error_scale", factor, positive=True)
        return ErrorRanges(**{name: getattr(self, name) * factor for name in ERROR_NAMES})

    def half_range(self, axis: str) -> float:
        """The half-range of a robustness axis (``vsgym.controllers.robustness.AXIS_NAMES``).

        "depth" (a uniform scale) and "depthdist" (per-point errors of size e along a
        direction with max |d_i| = 1) both lie within the per-point depth range.

        Raises:
            ValueError: an axis these ranges do not draw (the message lists them).
        """
        names = {"focal": "focal", "pp": "pp", "xi": "xi", "depth": "depth", "depthdist": "depth"}
        if axis not in names:
            raise ValueError(
                f"axis must be one of {', '.join(map(repr, names))} for a training box; "
                f"got {axis!r}"
            )
        return float(getattr(self, names[axis]))

    def contains(self, error: ModelError) -> bool:
        """Whether every specified error of ``error`` lies within these ranges."""
        checks = [
            (self.focal, [error.focal]),
            (self.pp, list(error.pp_uv) if error.pp is not None else []),
            (self.xi, [error.xi]),
            (self.depth, np.atleast_1d(error.depth) if error.depth is not None else []),
        ]
        return all(
            e is None or abs(e) <= r or math.isclose(abs(e), r) for r, es in checks for e in es
        )


TRUE_SYSTEM_NAMES: tuple[str, ...] = (
    "focal",
    "pp",
    "target_points",
    "target_scale",
    "mount_translation",
    "mount_rotation",
)
"""The true-system variations, in the order a random draw takes them."""

# largest half-ranges: beyond them the nominal model is no longer a model of the plant
_TRUE_SYSTEM_LIMITS = {
    "focal": (1.0, "a relative error"),
    "target_scale": (1.0, "a relative scale"),
    "target_points": (0.5, "in target radii"),
    "mount_rotation": (90.0, "degrees"),
}


@dataclass(frozen=True)
class TrueSystemRanges:
    """Half-ranges of the true system's per-episode variation (see the module docstring).

    Each value is drawn uniformly in +-range per episode (``sample``); all zero (the
    default) is the documented nominal system, never drawn (``varies`` is False).

    Args:
        focal: relative true-focal half-range, in [0, 1): f = f_nom (1 + p).
        pp: true principal-point half-range, px, >= 0 (u0 and v0 drawn apart).
        target_points: per-point 3-D perturbation half-range, in target radii, in
            [0, 0.5) (each coordinate of each point).
        target_scale: relative target-scale half-range about its centroid, in [0, 1).
        mount_translation: half-range of each coordinate of the camera's mounting
            offset, m, >= 0 (nominal camera frame).
        mount_rotation: half-range of each rotation-vector coordinate of the mounting
            offset, deg, in [0, 90).

    Raises:
        TypeError, ValueError: a value that is not a finite number in its range; the
            message names it and the range.
    """

    focal: float = 0.0
    pp: float = 0.0
    target_points: float = 0.0
    target_scale: float = 0.0
    mount_translation: float = 0.0
    mount_rotation: float = 0.0

    def __post_init__(self) -> None:
        for name in TRUE_SYSTEM_NAMES:
            value = finite_scalar(f"true_system {name}", getattr(self, name), nonneg=True)
            if name in _TRUE_SYSTEM_LIMITS and value >= _TRUE_SYSTEM_LIMITS[name][0]:
                limit, unit = _TRUE_SYSTEM_LIMITS[name]
                raise ValueError(
                    f"true_system {name} must be in [0, {limit:g}) ({unit}), got {value!r}"
                )
            object.__setattr__(self, name, value)

    @classmethod
    def coerce(cls, value: Any) -> TrueSystemRanges:
        """Ranges from None (no variation), a ``TrueSystemRanges`` or a dict of its fields.

        Raises:
            TypeError: another type.
            ValueError: an unknown name (the message lists the allowed ones) or value.
        """
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, Mapping):
            raise TypeError(
                f"true_system must be None, a dict or TrueSystemRanges, got {type(value).__name__}"
            )
        unknown = [k for k in value if k not in TRUE_SYSTEM_NAMES]
        if unknown:
            raise ValueError(
                f"true_system name must be one of {', '.join(map(repr, TRUE_SYSTEM_NAMES))}; "
                f"got {unknown[0]!r}"
            )
        return cls(**dict(value))

    @property
    def varies(self) -> bool:
        """Whether any range is nonzero (an env draws the true system only then)."""
        return any(getattr(self, name) > 0 for name in TRUE_SYSTEM_NAMES)

    def to_dict(self) -> dict[str, float]:
        """The ranges as the env's ``true_system`` dictionary (JSON-ready)."""
        return {name: getattr(self, name) for name in TRUE_SYSTEM_NAMES}

    def scaled(self, factor: float) -> TrueSystemRanges:
        """These ranges times ``factor`` (a larger box than training's, ``factor`` > 1).

        Raises:
            ValueError: a factor <= 0, or a scaled range out of its domain.
        """
        factor = finite_scalar("error_scale", factor, positive=True)
        return TrueSystemRanges(**{k: v * factor for k, v in self.to_dict().items()})

    def sample(self, rng: np.random.Generator, n_points: int) -> TrueSystem:
        """One draw of the true system for a target of ``n_points`` points.

        In a fixed order: focal, pp of u0, pp of v0, 3N point offsets (point by point,
        x y z), scale, 3 mount translations, 3 mount rotations.

        Every value is drawn even where its range is 0, so the stream of ``rng`` after a
        draw does not depend on the ranges (only on N).
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        n_points = positive_int("n_points", n_points)
        u = rng.uniform(-1.0, 1.0, 3 + 3 * n_points + 7)
        k = 3 + 3 * n_points
        return TrueSystem(
            focal=float(u[0] * self.focal),
            pp=(float(u[1] * self.pp), float(u[2] * self.pp)),
            point_offsets=u[3:k].reshape(n_points, 3) * self.target_points,
            scale=float(u[k] * self.target_scale),
            mount_translation=u[k + 1 : k + 4] * self.mount_translation,
            mount_rotvec=np.deg2rad(u[k + 4 : k + 7] * self.mount_rotation),
        )


@dataclass(frozen=True, eq=False)
class TrueSystem:
    """One draw of the true system about the nominal one (see the module docstring).

    Attributes:
        focal: relative focal deviation p (f = f_nom (1 + p)), > -1.
        pp: principal-point shift (p_u, p_v), px.
        point_offsets: (N, 3) per-point displacements, in target radii.
        scale: relative target-scale deviation s about the centroid, > -1.
        mount_translation: (3,) camera offset t in the nominal camera frame, m.
        mount_rotvec: (3,) rotation vector of the offset, rad (nominal camera frame).
    """

    focal: float = 0.0
    pp: tuple[float, float] = (0.0, 0.0)
    point_offsets: FloatArray | None = None
    scale: float = 0.0
    mount_translation: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(3))
    mount_rotvec: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        _relative("true_system focal", self.focal)
        _relative("true_system scale", self.scale)
        set_ = object.__setattr__
        set_(self, "pp", tuple(finite_scalar("true_system pp", e) for e in self.pp))
        if self.point_offsets is not None:
            set_(self, "point_offsets", float_array("point_offsets", self.point_offsets, (-1, 3)))
        for name in ("mount_translation", "mount_rotvec"):
            set_(self, name, float_array(name, getattr(self, name), (3,)))

    def camera(self, nominal: Any) -> Any:
        """The true camera: the nominal one (any model, its zoom lens kept) with this draw."""
        return dataclasses.replace(
            nominal,
            f=nominal.f * (1.0 + self.focal),
            u0=nominal.u0 + self.pp[0],
            v0=nominal.v0 + self.pp[1],
        )

    def points(self, nominal: Any) -> FloatArray:
        """The true target points (N, 3), in the target frame, from the nominal ones."""
        X = float_array("points", nominal, (-1, 3))
        c = X.mean(axis=0)
        rho = math.sqrt(float(((X - c) ** 2).sum(axis=1).mean()))
        out = c + (1.0 + self.scale) * (X - c)
        if self.point_offsets is not None:
            if self.point_offsets.shape != X.shape:
                raise ValueError(
                    f"{len(self.point_offsets)} point offsets for a target of {len(X)} points"
                )
            out = out + rho * self.point_offsets
        return out

    @property
    def mount(self) -> Pose:
        """D = T_cam_nom_cam_true (4, 4): the true camera in the nominal camera's frame."""
        D = np.eye(4)
        D[:3, :3] = Rotation.from_rotvec(self.mount_rotvec).as_matrix()
        D[:3, 3] = self.mount_translation
        return D

    def to_dict(self) -> dict[str, Any]:
        """The draw, JSON-ready (an env's ``info["true_system"]``)."""
        return {
            "focal": self.focal,
            "pp": list(self.pp),
            "point_offsets": None if self.point_offsets is None else self.point_offsets.tolist(),
            "scale": self.scale,
            "mount_translation": self.mount_translation.tolist(),
            "mount_rotation_deg": np.rad2deg(self.mount_rotvec).tolist(),
        }
