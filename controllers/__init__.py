"""Analytic visual-servoing controllers: features, interaction matrices and control laws.

Pure numpy: this package never imports pybullet, gymnasium or torch.
"""

from __future__ import annotations

from collections.abc import Callable

from vsgym._checks import choice
from vsgym.cameras import Camera
from vsgym.controllers.ibvs import (
    DEPTH_MODES,
    IBVS,
    INTERACTION_MODES,
    AdaptiveGain,
    FeatureSet,
    as_gain,
    gain_json,
)
from vsgym.controllers.invariant import (
    InvariantFeatures,
    invariant_interaction,
    invariant_points,
    model_reference,
)
from vsgym.controllers.points import (
    PointFeatures,
    point_interaction,
    unified_point_interaction,
)
from vsgym.controllers.sphere import SphereFeatures, make_sphere_features, select_triangles
from vsgym.targets import Target

__all__ = [
    "AdaptiveGain",
    "as_gain",
    "gain_json",
    "DEPTH_MODES",
    "FEATURE_SETS",
    "FeatureSet",
    "IBVS",
    "INTERACTION_MODES",
    "InvariantFeatures",
    "PointFeatures",
    "SphereFeatures",
    "make_sphere_features",
    "select_triangles",
    "invariant_interaction",
    "invariant_points",
    "make_features",
    "model_reference",
    "point_interaction",
    "unified_point_interaction",
]


def _sphere(translation: str, triangles: str):
    def factory(camera: Camera, target: Target | None) -> FeatureSet:
        if target is None:
            raise ValueError(f"features {translation!r} need the target to choose triangles")
        return make_sphere_features(camera, target, translation, triangles)

    return factory


FEATURE_SETS: dict[str, Callable[[Camera, Target | None], FeatureSet]] = {
    "points": lambda camera, target: PointFeatures(camera),
    "sdelta": _sphere("sdelta", "selected"),
    "sdelta-all": _sphere("sdelta", "all"),
    "it": _sphere("it", "selected"),
    "it-all": _sphere("it", "all"),
    "invariant": lambda camera, target: InvariantFeatures(camera),
}
"""Feature-set factories ``(camera, target) -> FeatureSet`` by the name the CLI and
studies use: image points; s_delta and I_t sphere features (Tahri 2010) on the paper's
4 selected triangles or on all triangles, plus centroid and orientation; Malis'
intrinsics-invariant points (2003)."""


def make_features(name: str, camera: Camera, target: Target | None = None) -> FeatureSet:
    """The feature set ``name`` (a key of ``FEATURE_SETS``) for the nominal ``camera``.

    ``target`` is needed by the sphere features, which choose triangles of its points.
    """
    choice("features", name, tuple(FEATURE_SETS))
    return FEATURE_SETS[name](camera, target)
