"""An interaction matrix corrected on line from the motion it produced (Broyden's update).

Uncalibrated visual servoing (Hosoda & Asada 1994; Jagersand, Fuentes & Nelson 1997)
estimates the image Jacobian from the camera motions commanded and the feature changes
seen. Here the estimate is the model's L_hat plus a correction D learned that way, so
that the law keeps the model's dependence on the current features and learns what the
model gets wrong (a principal point, a focal length, depths, a hand-eye rotation):

    J_k = L_hat(s_k) + D_k,
    D_k = D_{k-1} + rate (ds - J_{k-1} dx) dx^T / (dx^T dx),

with dx = v_{k-1} dt the camera displacement of the last step (its twist times the
step's duration, (v, omega) stacked as they come) and ds = e_k - e_{k-1} the feature
change it produced. With ``rate`` 1 it is Broyden's (1965) rank-one secant update: the
new J maps the last displacement exactly onto the change seen, and is unchanged on the
directions orthogonal to it; a smaller rate averages over steps. D starts at zero, so
the law's first step is the model's, and so is the linearisation at the goal that eig(Q)
describes (Q = L_hat^+ L with D = 0); the correction changes the loop as it goes.
"""

from __future__ import annotations

import numpy as np

from vsgym._checks import finite_scalar, float_array
from vsgym._types import FloatArray

__all__ = ["BROYDEN_RATE", "BroydenCorrection", "model_interaction"]

BROYDEN_RATE = 0.5
"""The rate of the correction by default. On malis7's +-120 px principal-point box (the
point law, gains 8 and 24, training seeds 0-49) rates 0.3, 0.5 and 1 all succeeded in the
50 episodes, 0.1 in 50 and 49."""

MIN_DISPLACEMENT = 1e-9
"""A step whose displacement (m and rad) is shorter than this carries no information
(a lost point's zero action): no update."""


def model_interaction(interaction: str) -> str:
    """The ``IBVS`` interaction a law's L_hat is computed with: "broyden" corrects "current"."""
    return "current" if interaction == "broyden" else interaction


class BroydenCorrection:
    """The on-line correction D of an interaction matrix (see the module).

    Per episode: ``reset()``; then at every step ``jacobian(e, L)`` (the corrected matrix
    for the current error and model matrix, the last step's motion learned first) and,
    once the step's twist is known, ``moved(dx)`` with the displacement the camera was
    given.

    Args:
        rate: the update's step, in (0, 1] (1: Broyden's secant update).
    """

    def __init__(self, rate: float = BROYDEN_RATE) -> None:
        self.rate = finite_scalar("rate", rate, positive=True)
        if self.rate > 1:
            raise ValueError(f"rate must be in (0, 1], got {rate}")
        self.reset()

    def reset(self) -> None:
        """Forget the correction (a new episode)."""
        self.D: FloatArray | None = None
        self._last: tuple[FloatArray, FloatArray] | None = None  # (e, J) of the last step
        self._dx: FloatArray | None = None

    def jacobian(self, e: FloatArray, L: FloatArray) -> FloatArray:
        """J = L + D (k, 6) for the error e (k,) and model matrix L (k, 6) of this step.

        Learns the last step's motion first: the change from the last error to ``e``
        against the displacement given to ``moved``.
        """
        e = float_array("e", e, (-1,))  # finite: a lost point stops the law before
        L = float_array("L", L, (len(e), 6))
        if self.D is None:
            self.D = np.zeros_like(L)
        if self._last is not None and self._dx is not None:
            e0, J0 = self._last
            dx = self._dx
            dd = float(dx @ dx)
            if dd >= MIN_DISPLACEMENT**2:
                self.D = self.D + self.rate * np.outer((e - e0) - J0 @ dx, dx) / dd
        J = L + self.D
        self._last, self._dx = (e, J), None
        return J

    def moved(self, dx: FloatArray) -> None:
        """The camera displacement (6,) of the step that follows the last ``jacobian``."""
        self._dx = float_array("dx", dx, (6,)).copy()
