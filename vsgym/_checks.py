"""Argument validation shared by the package: errors name the value and what is allowed."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from vsgym._types import FloatArray


def all_true(mask: np.ndarray) -> bool:
    """``mask.all()`` for the small arrays of the step loops, in a third of its time."""
    return np.count_nonzero(mask) == mask.size


def finite_scalar(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    """Return ``value`` as a float, or raise if it is not a finite real number in range."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value


def positive_int(name: str, value: Any) -> int:
    """Return ``value`` as an int, or raise if it is not a positive integer."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return int(value)


def float_array(
    name: str, value: Any, last_dims: Sequence[int], *, finite: bool = True
) -> FloatArray:
    """Convert to a float64 array whose trailing shape is ``last_dims`` (-1 = any size).

    Raises:
        ValueError: wrong trailing shape, or non-finite entries when ``finite``.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    want = tuple(last_dims)
    tail = arr.shape[arr.ndim - len(want) :] if arr.ndim >= len(want) else None
    ok = _TAIL_FITS.get((want, tail))
    if ok is None:  # a pair not seen before (the hot loops see a handful)
        ok = tail is not None and all(w in (-1, t) for w, t in zip(want, tail))
        if len(_TAIL_FITS) < 4096:
            _TAIL_FITS[want, tail] = ok
    if not ok:
        shape = "(..., " + ", ".join("N" if w == -1 else str(w) for w in want) + ")"
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if finite and not all_true(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


_TAIL_FITS: dict[tuple, bool] = {}
"""Whether a trailing shape fits ``last_dims``, by (last_dims, shape): ``float_array``'s cache."""


def choice(name: str, value: Any, allowed: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise naming the options."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value
