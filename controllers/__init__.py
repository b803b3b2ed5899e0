"""Analytic visual-servoing controllers: features, interaction matrices and control laws.

Pure numpy: this package never imports pybullet, gymnasium or torch.
"""

from __future__ import annotations

from vsgym._checks import choice
from vsgym.cameras import Camera
from vsgym.controllers.ibvs import DEPTH_MODES, IBVS, INTERACTION_MODES, AdaptiveGain, FeatureSet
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

__all__ = [
    "AdaptiveGain",
    "DEPTH_MODES",
    "FEATURE_SETS",
    "FeatureSet",
    "IBVS",
    "INTERACTION_MODES",
    "InvariantFeatures",
    "PointFeatures",
    "invariant_interaction",
    "invariant_points",
    "make_features",
    "model_reference",
    "point_interaction",
    "unified_point_interaction",
]

FEATURE_SETS: dict[str, type] = {"points": PointFeatures}
"""Feature sets by the name the CLI and the studies use."""
FEATURE_SETS["invariant"] = InvariantFeatures


def make_features(name: str, camera: Camera) -> FeatureSet:
    """The feature set ``name`` (a key of ``FEATURE_SETS``) for the nominal ``camera``."""
    choice("features", name, tuple(FEATURE_SETS))
    return FEATURE_SETS[name](camera)
