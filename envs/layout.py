"""Observation layouts: the one place that knows which entries of an observation mean what.

An ``ObservationLayout`` is an ordered list of named fields, each with a shape. ``pack``
lays values out into the flat float32 vector an env returns; ``unpack`` gives them back
by name with their shapes. Policies, wrappers, video and tests read observations through
``unpack``, never by index arithmetic, so that a new field does not shift anyone's slices.

The servo envs' feature vector (``servo_layout``)::

    uv        (N, 2)  current pixels scaled to [-1, 1] over the image (0 for a lost point)
    uv_star   (N, 2)  reference pixels, scaled alike
    visible   (N,)    1 for a visible point, 0 for a lost one
    focal     ()      the focal length scaled to [-1, 1] over the zoom range (0 without zoom)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from PIL import Image

from vsgym._checks import all_true, choice, positive_int

__all__ = [
    "ObservationLayout",
    "servo_layout",
    "scaled_pixels",
    "pixels_from_scaled",
    "FeatureObservation",
    "resized_image",
]


@dataclass(frozen=True)
class ObservationLayout:
    """Named fields of a flat observation vector, in order.

    Args:
        fields: ``((name, shape), ...)``; a shape ``()`` is one scalar.

    Raises:
        ValueError: a repeated name or a negative dimension.
    """

    fields: tuple[tuple[str, tuple[int, ...]], ...]

    def __post_init__(self) -> None:
        names = [name for name, _ in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"field names must be unique, got {names}")
        for name, shape in self.fields:
            if any(int(d) < 0 for d in shape):
                raise ValueError(f"field {name!r} has a negative dimension: {shape}")

    @property
    def names(self) -> tuple[str, ...]:
        """The field names, in order."""
        return tuple(name for name, _ in self.fields)

    @functools.cached_property
    def size(self) -> int:
        """Length of the flat vector."""
        return sum(math.prod(shape) for _, shape in self.fields)

    def slices(self) -> dict[str, slice]:
        """The index range of each field in the flat vector."""
        out, start = {}, 0
        for name, shape in self.fields:
            stop = start + math.prod(shape)
            out[name] = slice(start, stop)
            start = stop
        return out

    def extended(self, *fields: tuple[str, tuple[int, ...]]) -> ObservationLayout:
        """This layout followed by more fields."""
        return ObservationLayout(self.fields + tuple(fields))

    def space(self, low: float = -10.0, high: float = 10.0) -> spaces.Box:
        """A float32 ``Box`` of this layout's size."""
        return spaces.Box(low, high, (self.size,), dtype=np.float32)

    def pack(self, **values: Any) -> np.ndarray:
        """The float32 vector of every field's value, in layout order.

        Raises:
            ValueError: a field missing, unknown or of the wrong size.
        """
        names, spans = self._names_and_spans
        if values.keys() != names.keys():
            missing = [n for n in names if n not in values]
            unknown = [n for n in values if n not in names]
            raise ValueError(
                f"pack needs exactly the fields {', '.join(names)}; "
                f"missing {missing}, unknown {unknown}"
            )
        # each field cast into its slice: the float32 values of concatenate(...).astype(float32)
        out = np.empty(self.size, dtype=np.float32)
        for name, span in spans:
            v = np.asarray(values[name])
            if v.size != names[name]:
                raise ValueError(f"field {name!r} needs {names[name]} values, got {v.size}")
            out[span] = v.reshape(-1)
        return out

    @functools.cached_property
    def _names_and_spans(self) -> tuple[dict[str, int], list[tuple[str, slice]]]:
        """Each field's size by name, in order, and its slice of the vector (made once)."""
        names = {name: math.prod(shape) for name, shape in self.fields}
        return names, list(self.slices().items())

    def unpack(self, obs: Any) -> dict[str, np.ndarray]:
        """Every field of an observation by name, with its shape (views, not copies).

        ``obs`` is the flat vector, or a dict observation holding it under "features".

        Raises:
            ValueError: an observation of the wrong length.
        """
        if isinstance(obs, Mapping):
            obs = obs["features"]
        flat = np.asarray(obs)
        if flat.shape != (self.size,):
            raise ValueError(f"observation must have shape ({self.size},), got {flat.shape}")
        return {
            name: flat[sl].reshape(shape)
            for (name, shape), sl in zip(self.fields, self.slices().values())
        }


def servo_layout(n_points: int) -> ObservationLayout:
    """The feature vector of the servo envs for ``n_points`` points (5N + 1 floats)."""
    n = int(n_points)
    return ObservationLayout(
        (("uv", (n, 2)), ("uv_star", (n, 2)), ("visible", (n,)), ("focal", ()))
    )


def scaled_pixels(uv: np.ndarray, visible: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixels (N, 2) scaled to [-1, 1] over the image (u / W * 2 - 1), 0 where not visible."""
    return _scaled_pixels(uv, visible, np.array([width, height], dtype=float))


def _scaled_pixels(uv: np.ndarray, visible: np.ndarray, size: np.ndarray) -> np.ndarray:
    """``scaled_pixels`` with the image size as an array (2,)."""
    if all_true(visible):  # the common case: no mask, and no NaN pixel to silence
        out = uv / size * 2 - 1
    else:
        with np.errstate(invalid="ignore"):
            out = np.where(visible[:, None], uv / size * 2 - 1, 0.0)
    # np.clip(out, -10, 10), without its Python wrappers
    return np.minimum(np.maximum(out, -10.0), 10.0)


def pixels_from_scaled(scaled: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixels (N, 2) from scaled ones (the inverse of ``scaled_pixels`` for visible points)."""
    size = np.array([width, height], dtype=float)
    return (np.asarray(scaled, dtype=float) + 1) / 2 * size


class FeatureObservation:
    """The servo envs' observation: ``layout.servo_layout`` features, the image, or both.

    Args:
        n_points: number of target points.
        mode: "features", "image" or "dict".
        camera: the true camera at the start (image size, zoom lens).
        image_size: (width, height) of the image observation, px: the rendered image
            resized (``resized_image``); None keeps the camera's size.

    Raises:
        ValueError: ``image_size`` with ``mode="features"``, or not two positive ints.
    """

    def __init__(self, n_points: int, mode: str, camera, image_size=None) -> None:
        self.mode = choice("obs_mode", mode, ("features", "image", "dict"))
        self.layout = servo_layout(n_points)
        self.needs_image = mode != "features"
        w, h = camera.width, camera.height
        self.image_size = None
        if image_size is not None:
            if mode == "features":
                raise ValueError(
                    f"obs_image_size={image_size!r} needs obs_mode 'image' or 'dict', "
                    "got 'features'"
                )
            if len(image_size) != 2:
                raise ValueError(f"obs_image_size must be (width, height), got {image_size!r}")
            w, h = (positive_int("obs_image_size", x) for x in image_size)
            if (w, h) != (camera.width, camera.height):
                self.image_size = (w, h)
        feat_space = self.layout.space()
        img_space = spaces.Box(0, 255, (h, w, 3), dtype=np.uint8)
        self.space = {
            "features": feat_space,
            "image": img_space,
            "dict": spaces.Dict({"features": feat_space, "image": img_space}),
        }[mode]
        self._star = np.zeros(self.layout.size)
        self._spans = tuple(self.layout.slices()[k] for k in ("uv", "uv_star", "visible", "focal"))

    def reset(self, env) -> None:
        """Scale the reference image once per episode."""
        cam, n = env.sensor.camera, env.n_points
        self._star = scaled_pixels(env.uv_star, np.ones(n, bool), cam.width, cam.height).ravel()

    def __call__(self, m, env):
        """The observation of a measurement."""
        cam = env.sensor.camera
        # the fields written into their slices: ``layout.pack``'s vector, without its checks
        feats = np.empty(self.layout.size, dtype=np.float32)
        uv, uv_star, visible, focal = self._spans
        feats[uv] = _scaled_pixels(m.uv, m.visible, cam._image_size).reshape(-1)
        feats[uv_star] = self._star
        feats[visible] = m.visible
        feats[focal] = 0.0
        if cam.zoom is not None:
            lens = cam.zoom
            feats[focal] = (cam.f - lens.f_min) / (lens.f_max - lens.f_min) * 2 - 1
        if self.mode == "features":
            return feats
        image = m.image if self.image_size is None else resized_image(m.image, self.image_size)
        if self.mode == "image":
            return image
        return {"features": feats, "image": image}


def resized_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An (H, W, 3) uint8 image resized to ``size`` (width, height) with a box filter.

    Each output pixel is the area-weighted mean of the input pixels it covers (Pillow's
    BOX filter), so a sub-pixel motion still shows as grey levels.
    """
    return np.array(Image.fromarray(image).resize(size, Image.Resampling.BOX))  # writable
