"""The analytic baseline family: IBVS variants named ``FEATURES/INTERACTION/DEPTH``.

A variant is the control law v = -lambda L_hat^+ (s - s*) with

- FEATURES: a feature set of ``FEATURE_SETS`` (the family uses ``FAMILY_FEATURES``:
  points, sdelta, it, and invariant where the target has >= 6 points);
- INTERACTION: L_hat at the "current" features, at the "desired" ones, or the "mean" of
  both (``INTERACTION_MODES``); outside the family, "broyden": the current one plus a
  correction learned on line from the feature change each twist produced
  (``vsgym.controllers.broyden``; a policy's law, run in the envs' episodes);
- DEPTH: the depths in L_hat, from the nominal model only (``VARIANT_DEPTHS``):
  "desired" (per point, the nominal depths at the goal), "constant" (their mean for
  every point: textbook IBVS with a single Z), "estimated" (the nominal depths at the
  goal scaled by the target's apparent size in the current image).

Syntax, parsed here only (``parse_variant``, ``select_variants``): ``points/current/
constant``, with an optional ``@LAMBDA``, the gain of the residual env's base in 1/s
(``points/current/constant@6``, or ViSP's adaptive gain ``@L0:LINF[:SLOPE]``; without it
the env's default, 1: a baseline is tuned on its gain as a learner on its steps,
``with_gains``); a bare feature-set name
(``points``) takes the caller's default modes (``current``/``estimated`` for policies,
the env's base controller); in a selection,
``*`` stands for every value of a part in the family (``points/*/constant``: not
"broyden", which is named in full) and ``all`` for the whole family of a target.

**What the local analysis can and cannot tell apart** (Malis 2003, eq. 14: Q =
L_hat^+ L at the goal; checked numerically against the actual control law by
``linearized_closed_loop`` in the tests). At the goal the feature error is zero, so the
linearised law is -lambda L_hat(s*)^+ L: only the value of L_hat at the goal counts,
not how it changes along the way. There "current", "desired" and "mean" give the same
L_hat, and "estimated" the same depths as "desired" (the apparent-size ratio is 1):
those variants share one Q for every error. Q tells the depth models apart only: the
per-point nominal depths ("desired", "estimated") against one constant depth. Each
variant's controller parameters are g_hat = (nominal camera, its depths at the goal),
``goal_depths``; Q = I where the true system equals them. The constant variant's
depths are all the mean nominal depth, so its Q is I at zero model error only where the
goal depths are equal (a fronto-parallel planar target, the square); on a non-planar
target (``tahri6``, ``malis7``) a single Z is itself a depth-distribution error.
The invariant features admit no constant depth: at equal depths a camera translation
moves the image by an upper-triangular map, which they cancel, so L_hat has rank 3
(measured on tahri6 and malis7); ``Variant`` refuses ``invariant/*/constant``.
Conversely the constant variant is blind to every depth-distribution error whose
relative weights sum to zero on equal goal depths: on the square with the map's depth
direction (+1, -1, -1, +1) its Q does not depend on the error at all, while the
per-point variants' Q does. What separates current, desired and mean (and estimated
from desired) is the non-linear loop away from the goal: the maps' empirical
convergence and the env's episodes, not eig(Q) nor Bauer-Fike. The "broyden" law
starts as "current" (no correction yet) and shares its Q at the start; what its
correction makes of the loop shows in episodes only.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vsgym._checks import choice, float_array
from vsgym._types import FloatArray, Pose
from vsgym.cameras import Camera
from vsgym.controllers import FEATURE_SETS, make_features
from vsgym.controllers.broyden import model_interaction
from vsgym.controllers.ibvs import IBVS, INTERACTION_MODES, AdaptiveGain, as_gain, gain_json
from vsgym.controllers.invariant import MIN_POINTS_6DOF
from vsgym.geometry import invert, pose_from_rotvec, transform_points
from vsgym.targets import Target

__all__ = [
    "FAMILY_FEATURES",
    "VARIANT_INTERACTIONS",
    "VARIANT_DEPTHS",
    "Variant",
    "goal_depths",
    "parse_variant",
    "full_variant",
    "variant_family",
    "select_variants",
    "with_gains",
    "linearized_closed_loop",
    "describe",
]

FAMILY_FEATURES: tuple[str, ...] = ("points", "sdelta", "it", "invariant")
"""Feature sets of the family (invariant only for targets of >= 6 points)."""

VARIANT_INTERACTIONS: tuple[str, ...] = (*INTERACTION_MODES, "broyden")
"""L_hat of a variant: the family's, and the on-line corrected "broyden" (see the module)."""

VARIANT_DEPTHS: tuple[str, ...] = ("desired", "constant", "estimated")
"""Depth models of a variant, all from the nominal model ("true" would be an oracle)."""


@dataclass(frozen=True)
class Variant:
    """One analytic baseline: a feature set, its L_hat and its depths (see the module).

    Args:
        features: a key of ``FEATURE_SETS``.
        interaction: one of ``VARIANT_INTERACTIONS``.
        depth: one of ``VARIANT_DEPTHS``.
        gain: lambda of the residual env's base controller, 1/s (``base_gain``), or an
            ``AdaptiveGain`` (ViSP's: high near the goal, low far from it); None: the
            env's default. eig(Q) does not depend on it (nor ``local_class``): it
            sets how fast the loop closes, hence time-outs and lost features in episodes.
    """

    features: str
    interaction: str = "current"
    depth: str = "estimated"
    gain: float | AdaptiveGain | None = None

    def __post_init__(self) -> None:
        choice("variant features", self.features, tuple(FEATURE_SETS))
        choice("variant interaction", self.interaction, VARIANT_INTERACTIONS)
        choice("variant depth", self.depth, VARIANT_DEPTHS)
        if self.gain is not None:
            if isinstance(self.gain, str):  # text is read where it arrives (parse_variant)
                raise TypeError(
                    f"variant gain must be a number or an AdaptiveGain, got {self.gain!r}"
                )
            object.__setattr__(self, "gain", as_gain(self.gain, "variant gain"))
        if self.features == "invariant" and self.depth == "constant":
            raise ValueError(
                f"variant {self.name!r}: the invariant features see no translation at one "
                "constant depth (L_hat of rank 3); use the desired or estimated depths"
            )

    @property
    def name(self) -> str:
        """``FEATURES/INTERACTION/DEPTH[@GAIN]``, the name ``parse_variant`` reads back."""
        law = f"{self.features}/{self.interaction}/{self.depth}"
        if self.gain is None:
            return law
        return f"{law}@{self.gain if isinstance(self.gain, AdaptiveGain) else f'{self.gain:g}'}"

    def __str__(self) -> str:
        return self.name

    @property
    def model_interaction(self) -> str:
        """The ``IBVS`` interaction of the model law: "broyden" starts as "current"."""
        return model_interaction(self.interaction)

    @property
    def local_class(self) -> tuple[str, str]:
        """What eig(Q) sees of the variant: its features and its depth model at the goal.

        Variants with the same class have the same Q for every error (see the module).
        """
        return self.features, "constant" if self.depth == "constant" else "per-point"

    def goal_depths(self, depth_hat: FloatArray) -> FloatArray:
        """The depths L_hat uses at the goal (..., N), from the nominal depths (..., N)."""
        return goal_depths(self.depth, depth_hat)

    def env_kwargs(self) -> dict[str, Any]:
        """The residual env's base controller: ``base``, ``base_interaction``, ``base_depth``.

        With a gain, ``base_gain`` too (an adaptive one as its text, for JSON records).
        """
        kwargs: dict[str, Any] = {
            "base": self.features,
            "base_interaction": self.interaction,
            "base_depth": self.depth,
        }
        if self.gain is not None:
            kwargs["base_gain"] = gain_json(self.gain)
        return kwargs

    def controller(
        self,
        camera_hat: Camera,
        uv_star: FloatArray,
        depth_hat: FloatArray,
        *,
        gain: float = 0.1,
        target: Target | None = None,
    ) -> IBVS:
        """The variant's IBVS for a nominal camera, reference image and nominal goal depths.

        For "broyden", the law it starts from (``model_interaction``).

        Args:
            camera_hat: the nominal camera of the feature set.
            uv_star: (N, 2) reference pixels (the true camera's image at the goal).
            depth_hat: (N,) nominal depths at the goal.
            gain: lambda of this discrete law (per iteration; the variant's own ``gain``
                is the env base's, in 1/s).
            target: the point set (the sphere features choose triangles of it).
        """
        feats = make_features(self.features, camera_hat, target)
        return IBVS(
            feats,
            uv_star,
            depth_hat,
            gain=gain,
            interaction=self.model_interaction,
            depth=self.depth,
        )


def goal_depths(depth: str, depth_hat: FloatArray) -> FloatArray:
    """The depths in L_hat at the goal of a depth model (``VARIANT_DEPTHS``), (..., N).

    "desired" and "estimated" keep the nominal depths (the apparent-size ratio of
    "estimated" is 1 at the goal image); "constant" puts their mean at every point.
    """
    choice("depth", depth, VARIANT_DEPTHS)
    depth_hat = float_array("depth_hat", depth_hat, (-1,))
    if depth == "constant":
        return np.broadcast_to(depth_hat.mean(axis=-1, keepdims=True), depth_hat.shape).copy()
    return depth_hat


def parse_variant(
    text: str | Variant, *, interaction: str = "current", depth: str = "estimated"
) -> Variant:
    """A ``Variant`` from ``FEATURES/INTERACTION/DEPTH`` or a bare ``FEATURES``.

    Either may end in ``@GAIN`` (``points/current/constant@6``).

    Args:
        text: the name (or a ``Variant``, returned as is).
        interaction: the interaction of a bare name.
        depth: the depths of a bare name.

    Raises:
        ValueError: not one or three parts, a part that is not allowed, or a gain that
            is not a number > 0.
    """
    if isinstance(text, Variant):
        return text
    if not isinstance(text, str):
        raise TypeError(f"a variant is a string FEATURES/INTERACTION/DEPTH, got {text!r}")
    law, gain = _split_gain(text)
    parts = law.split("/")
    if len(parts) == 1:
        return Variant(parts[0], interaction, depth, gain)
    if len(parts) != 3:
        raise ValueError(
            f"a variant is FEATURES/INTERACTION/DEPTH (e.g. points/current/constant) or a "
            f"bare FEATURES, with an optional @GAIN; got {text!r}"
        )
    return Variant(*parts, gain)


def _split_gain(text: str) -> tuple[str, float | AdaptiveGain | None]:
    """The law part of a name and its ``@GAIN`` (None without one)."""
    law, at, gain = text.strip().partition("@")
    if not at:
        return law, None
    try:
        return law.strip(), as_gain(gain.strip())
    except (TypeError, ValueError) as exc:
        raise ValueError(f"in {text!r}, the gain after @: {exc}") from None


def full_variant(text: str) -> Variant | None:
    """The variant a full ``FEATURES/INTERACTION/DEPTH`` name spells; None for a bare word.

    For commands whose controller may also be another policy's name (``vsgym evaluate``).

    Raises:
        ValueError: a name with slashes that is not a variant.
    """
    return parse_variant(text) if "/" in str(text) else None


def variant_family(n_points: int) -> tuple[Variant, ...]:
    """Every variant of ``FAMILY_FEATURES`` x interactions x depths for a target of n points.

    The invariant features need >= 6 points for a 6-DOF law (``MIN_POINTS_6DOF``) and
    per-point depths: 27 variants for the square, 33 for tahri6 and malis7.
    """
    feats = [f for f in FAMILY_FEATURES if f != "invariant" or n_points >= MIN_POINTS_6DOF]
    return tuple(
        Variant(f, i, d)
        for f, i, d in itertools.product(feats, INTERACTION_MODES, VARIANT_DEPTHS)
        if not (f == "invariant" and d == "constant")  # rank 3 (see the module)
    )


def select_variants(text: str, n_points: int) -> tuple[Variant, ...]:
    """The variants of a comma list of names, ``*`` patterns or ``all`` (the family).

    Each may end in ``@GAIN`` (``all@4``: the family at gain 4). ``points/*/constant`` is
    every interaction with constant depths; a ``*`` in the features runs over the
    family's features for ``n_points``. Duplicates are dropped, the order is kept.

    Raises:
        ValueError: an empty selection, a bad name, or the invariant features on a
            target of fewer than 6 points.
    """
    family = variant_family(n_points)
    out: list[Variant] = []
    for item in (s.strip() for s in str(text).split(",")):
        if not item:
            continue
        law, gain = _split_gain(item)
        if law == "all":
            out += [replace(v, gain=gain) for v in family]
            continue
        parts = law.split("/")
        if "*" not in parts:
            variant = parse_variant(item)
            if variant.features == "invariant" and n_points < MIN_POINTS_6DOF:
                raise ValueError(
                    f"variant {item!r}: the invariant features need >= {MIN_POINTS_6DOF} "
                    f"points for a 6-DOF law, the target has {n_points}"
                )
            out.append(variant)
            continue
        if len(parts) != 3:
            raise ValueError(f"a pattern is FEATURES/INTERACTION/DEPTH with * parts; got {item!r}")
        allowed = (tuple(FEATURE_SETS), INTERACTION_MODES, VARIANT_DEPTHS)
        for part, values in zip(parts, allowed):
            if part != "*":
                choice("variant part", part, values)
        keys = ("features", "interaction", "depth")
        out += [
            replace(v, gain=gain)
            for v in family
            if all(p in ("*", getattr(v, k)) for p, k in zip(parts, keys))
        ]
    if not out:
        raise ValueError(f"no variant selected by {text!r}")
    return tuple(dict.fromkeys(out))


def with_gains(
    variants: Sequence[Variant], gains: Sequence[float | AdaptiveGain]
) -> tuple[Variant, ...]:
    """Every variant at every gain (the variants' own gains are replaced), variants first.

    A fair baseline is tuned as a learner is trained: on training conditions with a
    budget of its own (``select_best_variant`` over the result, e.g. gains 1 .. 12).

    Raises:
        ValueError: no gain, or a gain that is not finite and > 0.
        TypeError: a gain that is neither a number nor an ``AdaptiveGain``.
    """
    if not len(gains):
        raise ValueError("with_gains needs at least one gain")
    return tuple(dict.fromkeys(replace(v, gain=g) for v in variants for g in gains))


def linearized_closed_loop(
    variant: Variant,
    camera: Camera,
    camera_hat: Camera,
    target: Target,
    depth_hat: FloatArray,
    *,
    desired_pose: Pose | None = None,
    h: float = 1e-6,
) -> FloatArray:
    """-(1/lambda) dv/dx at the goal of the variant's actual control law (6, 6).

    The controller (nominal camera ``camera_hat``, reference image of the true ``camera``
    at the goal, nominal goal depths ``depth_hat``) is run on the images of the true
    camera displaced by +-h along each of the 6 camera-frame motions x = (t, theta u)
    about the goal; the central differences of its twist give the linearised closed
    loop, which equals Q = L_hat^+ L (``robustness.closed_loop_matrix``) when the
    analysis is right. A check independent of the analysis' code.

    Args:
        variant: the controller.
        camera: the true camera.
        camera_hat: the nominal camera.
        target: the point set; its goal is ``desired_pose`` (default the target's).
        depth_hat: (N,) nominal goal depths.
        desired_pose: the goal T_tc (target frame).
        h: displacement step (m, rad).
    """
    goal = (
        target.desired_pose if desired_pose is None else float_array("pose", desired_pose, (4, 4))
    )

    def image(T_tc: Pose) -> FloatArray:
        uv, valid = camera.project(transform_points(invert(T_tc), target.points))
        if not np.all(valid):
            raise ValueError("a target point leaves the true camera's domain about the goal")
        return uv

    ibvs = variant.controller(camera_hat, image(goal), depth_hat, gain=1.0, target=target)
    columns = []
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        moved = [goal @ pose_from_rotvec(s * d[3:], s * d[:3]) for s in (1.0, -1.0)]
        v = [ibvs.twist(image(T))[0] for T in moved]
        columns.append(-(v[0] - v[1]) / (2 * h))
    return np.stack(columns, axis=-1)


def describe(variant: Variant) -> dict[str, Any]:
    """A JSON-ready record of a variant: its name, parts (a gain if it has one), local class."""
    record: dict[str, Any] = {
        "name": variant.name,
        "features": variant.features,
        "interaction": variant.interaction,
        "depth": variant.depth,
        "local_class": "/".join(variant.local_class),
    }
    if variant.gain is not None:
        record["gain"] = gain_json(variant.gain)
    return record
