"""Pieces shared by the command-line sub-commands: default cameras, argument types."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vsgym import cameras
from vsgym.cameras import CAMERA_TYPES, Camera
from vsgym.errors import ModelError

__all__ = ["make_camera", "nominal_camera", "positive_float", "nonneg_float", "output_path"]


def make_camera(
    kind: str, *, focal: float | None = None, xi: float = 1.71, size: int | None = None
) -> Camera:
    """The default cameras of the suite (``vsgym.cameras.CAMERA_TYPES``).

    ``pinhole``: the protocol camera of Tahri 2010 section IV-C (F = 800 px, u0 = v0 =
    400 px, 800x800). ``unified``: the omnidirectional camera of Tahri's noise study
    (F = 500 px, u0 = v0 = 300 px, 600x600) with parameter ``xi`` (used by the models
    that have it).
    """
    for name, value in (("focal", focal), ("size", size)):
        if value is not None and not value > 0:  # never silently the default
            raise ValueError(f"{name} must be > 0 (or None for the default), got {value!r}")
    params = {"xi": xi} if "xi" in CAMERA_TYPES.get(kind, CAMERA_TYPES["pinhole"]).params else {}
    return cameras.make_camera(kind, focal=focal, size=size, **params)


def nominal_camera(camera: Camera, focal_error: float, pp_error: float) -> Camera:
    """The controller's model: focal scaled by (1 + focal_error), principal point shifted."""
    return ModelError(focal=focal_error, pp=pp_error).nominal_camera(camera)


def positive_float(text: str) -> float:
    """Argparse type: a finite float > 0."""
    value = float(text)
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def nonneg_float(text: str) -> float:
    """Argparse type: a finite float >= 0."""
    value = float(text)
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def output_path(text: str) -> Path:
    """Argparse type of an output path (``--json``, ``--out``, ``--video``): not empty."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path: give a file or folder name")
    return Path(text)
