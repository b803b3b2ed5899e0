"""The image-based control law v = -lambda L_hat^+ (s - s*), batched over runs.

L_hat is the interaction matrix the controller can compute: at the current features,
at the desired ones, or the mean of both (ViSP's CURRENT, DESIRED and MEAN), with
depths that are true (an oracle), desired (the reference's depths), one constant depth
for every point (the mean of the reference's: textbook IBVS with a single Z), or
estimated from the apparent size of the target.
"""

from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from vsgym._checks import choice, finite_scalar, float_array
from vsgym._types import FloatArray, Pixels, Twist
from vsgym.cameras import Camera, PinholeCamera

__all__ = [
    "FeatureSet",
    "AdaptiveGain",
    "as_gain",
    "gain_json",
    "IBVS",
    "INTERACTION_MODES",
    "DEPTH_MODES",
    "PINV_THRESHOLD",
    "MIN_POINT_DISTANCE",
    "pseudo_inverse",
    "pseudo_inverse_apply",
]

PINV_THRESHOLD = 1e-6
"""Singular values of L_hat below this fraction of the largest are treated as zero in
L_hat^+ (as ViSP's ``vpServo::setPseudoInverseThreshold``, whose default it is). NumPy's
default (1e-15 * size) inverts a nearly singular matrix: four points 1e-9 px apart gave
a twist of 7e10."""

NORMAL_EQUATIONS_MAX_COND = 1e6
"""Largest bound on cond(L^T L) = cond(L)^2 for which ``pseudo_inverse`` takes L^+ from the
normal equations, (L^T L)^-1 L^T: their relative error grows as cond(L)^2 eps, about 1e-10
here (against about 1e-13 for Table I's typical cond(L) of 10-100)."""

MIN_POINT_DISTANCE = 1e-6
"""Pixels: two reference points closer than this are one point (a degenerate target)."""

InteractionMode = Literal["current", "desired", "mean"]
DepthMode = Literal["true", "desired", "constant", "estimated"]
INTERACTION_MODES: tuple[str, ...] = ("current", "desired", "mean")
DEPTH_MODES: tuple[str, ...] = ("true", "desired", "constant", "estimated")


class FeatureSet(Protocol):
    """What a control law needs of a feature set: values, interaction, error."""

    camera: Camera
    name: str

    def value(self, uv: Pixels) -> FloatArray:
        """(..., N, 2) pixels -> (..., k) features."""
        ...

    def interaction(self, uv: Pixels, depth: FloatArray) -> FloatArray:
        """(..., k, 6) interaction matrix at the pixels, with per-point depths (..., N)."""
        ...

    def error(self, s: FloatArray, s_star: FloatArray) -> FloatArray:
        """Feature error (wraps angles where a feature is one)."""
        ...


@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP's adaptive gain lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf.

    ``x`` is the infinity norm of the feature error, as in ViSP's vpAdaptiveGain:
    the gain is ``gain_zero`` near the goal (fast final convergence) and ``gain_inf``
    for large errors (moderate velocities), with slope ``slope_zero`` at x = 0.
    """

    gain_zero: float = 4.0
    gain_inf: float = 0.4
    slope_zero: float = 30.0

    def __post_init__(self) -> None:
        l0 = finite_scalar("gain_zero", self.gain_zero, positive=True)
        linf = finite_scalar("gain_inf", self.gain_inf, positive=True)
        finite_scalar("slope_zero", self.slope_zero, nonneg=True)
        if l0 < linf:
            raise ValueError(f"gain_zero must be >= gain_inf, got {l0} < {linf}")

    def __str__(self) -> str:
        """``L0:LINF:SLOPE``, the text ``as_gain`` reads back."""
        return f"{self.gain_zero:g}:{self.gain_inf:g}:{self.slope_zero:g}"

    def __call__(self, error: FloatArray) -> FloatArray:
        """Gain per run for errors (..., k)."""
        x = np.max(np.abs(error), axis=-1)
        a = self.gain_zero - self.gain_inf
        if a == 0:
            return np.full(x.shape, self.gain_inf)
        return a * np.exp(-self.slope_zero * x / a) + self.gain_inf


def as_gain(value: Any, name: str = "gain") -> float | AdaptiveGain:
    """A lambda > 0 or an ``AdaptiveGain``; text is a number or ``L0:LINF[:SLOPE]``.

    The text form is for names and command lines (``points/current/constant@24:3``):
    ViSP's argument order, the slope at 0 defaulting to ``AdaptiveGain``'s.
    """
    if isinstance(value, AdaptiveGain):
        return value
    if isinstance(value, str):
        try:
            numbers = [float(x) for x in value.split(":")]
        except ValueError:
            numbers = []
        if not 1 <= len(numbers) <= 3:
            raise ValueError(
                f"{name} must be a number > 0 or L0:LINF[:SLOPE] (ViSP's adaptive gain: at "
                f"0, at infinity, the slope at 0), got {value!r}"
            )
        if len(numbers) > 1:
            return AdaptiveGain(*numbers)
        value = numbers[0]
    return finite_scalar(name, value, positive=True)


def gain_json(gain: float | AdaptiveGain) -> float | str:
    """A gain for JSON records and env kwargs: the number, or an adaptive gain's text."""
    return str(gain) if isinstance(gain, AdaptiveGain) else gain


def _apparent_size(camera: Camera, uv: Pixels) -> FloatArray:
    """RMS distance of the points to their centroid (..,), inversely proportional to depth.

    On the normalized plane for a pinhole (exact for a fronto-parallel target), on the
    unit sphere otherwise (exact for a target on a sphere about the camera).
    """
    pts = camera.normalize(uv) if isinstance(camera, PinholeCamera) else camera.lift(uv)[0]
    return np.sqrt(np.mean(np.sum((pts - pts.mean(axis=-2, keepdims=True)) ** 2, -1), -1))


@dataclass
class IBVS:
    """Image-based visual servoing v = -lambda L_hat^+ (s - s*) (Chaumette & Hutchinson 2006).

    Args:
        features: the feature set, holding the controller's (nominal) camera model.
        uv_star: (N, 2) pixels of the target in the reference image, or (B, N, 2): one
            reference per run of a batch.
        depth_star: (N,) or (B, N) depths of the points at the reference pose, in the
            nominal model's convention (``features.camera.depth``).
        gain: lambda > 0, or an ``AdaptiveGain``.
        interaction: L_hat at the "current" features, at the "desired" ones, or the
            "mean" of both matrices.
        depth: depths in L_hat: "true" (given at every step), "desired" (depth_star),
            "constant" (the mean of depth_star for every point, at every step, L_star
            included: a single Z, as textbook IBVS uses), or "estimated" (depth_star
            scaled by the ratio of the target's apparent size in the reference and
            current images; exact for a fronto-parallel target seen by a pinhole camera).
        pinv_threshold: relative singular-value cutoff of L_hat^+ (``PINV_THRESHOLD``).

    A degenerate reference (coincident points, non-finite features or interaction
    matrix) is refused at construction with ``ValueError``.

    ``twist`` returns the camera velocity (v, omega) in the current camera frame, in
    units of the feature error per unit time of the simulator's step.
    """

    features: FeatureSet
    uv_star: Pixels
    depth_star: FloatArray
    gain: float | AdaptiveGain = 0.1
    interaction: InteractionMode = "current"
    depth: DepthMode = "true"
    pinv_threshold: float = PINV_THRESHOLD
    s_star: FloatArray = field(init=False, repr=False)
    L_star: FloatArray = field(init=False, repr=False)
    _spread_star: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        choice("interaction", self.interaction, INTERACTION_MODES)
        choice("depth", self.depth, DEPTH_MODES)
        if not isinstance(self.gain, AdaptiveGain):
            self.gain = finite_scalar("gain", self.gain, positive=True)
        self.uv_star = float_array("uv_star", self.uv_star, (-1, 2))
        self.depth_star = float_array("depth_star", self.depth_star, (-1,))
        if self.uv_star.ndim not in (2, 3) or self.uv_star.shape[:-1] != self.depth_star.shape:
            raise ValueError(
                f"uv_star {self.uv_star.shape} and depth_star {self.depth_star.shape} disagree"
            )
        self.pinv_threshold = finite_scalar("pinv_threshold", self.pinv_threshold, positive=True)
        if self.pinv_threshold >= 1:
            raise ValueError(f"pinv_threshold must be in (0, 1), got {self.pinv_threshold}")
        _check_distinct(self.uv_star)
        self.s_star = self.features.value(self.uv_star)
        if self.depth == "constant":
            depth_ref = np.broadcast_to(
                self.depth_star.mean(axis=-1, keepdims=True), self.depth_star.shape
            )
        else:
            depth_ref = self.depth_star
        self.L_star = self.features.interaction(self.uv_star, depth_ref)
        for name, value in (("features", self.s_star), ("interaction matrix", self.L_star)):
            if not np.all(np.isfinite(value)):
                raise ValueError(
                    f"degenerate reference: the {self.features.name} {name} at uv_star is not "
                    "finite (points outside the model's domain, or a degenerate configuration)"
                )
        self._spread_star = _apparent_size(self.features.camera, self.uv_star)

    def for_runs(self, runs) -> IBVS:
        """The same controller restricted to some runs of its per-run references."""
        if self.uv_star.ndim != 3:
            return self
        return dataclasses.replace(
            self, uv_star=self.uv_star[runs], depth_star=self.depth_star[runs]
        )

    def _reference(self, name: str, runs: np.ndarray | None) -> FloatArray:
        """A reference quantity, restricted to the batch rows ``runs`` if it is per run."""
        value = getattr(self, name)
        per_run = self.uv_star.ndim == 3
        return value[runs] if per_run and runs is not None else value

    def depth_estimate(
        self, uv: Pixels, true_depth: FloatArray | None = None, runs: np.ndarray | None = None
    ) -> FloatArray:
        """The depths the controller uses at the current image (..., N)."""
        if self.depth == "true":
            if true_depth is None:
                raise ValueError("depth='true' needs the true depths at every step")
            return float_array("true_depth", true_depth, (-1,))
        depth_star = self._reference("depth_star", runs)
        if self.depth == "desired":
            return np.broadcast_to(depth_star, uv.shape[:-1])
        if self.depth == "constant":
            return np.broadcast_to(depth_star.mean(axis=-1, keepdims=True), uv.shape[:-1])
        scale = self._reference("_spread_star", runs) / _apparent_size(self.features.camera, uv)
        return depth_star * scale[..., None]

    def twist(
        self,
        uv: Pixels,
        true_depth: FloatArray | None = None,
        runs: np.ndarray | None = None,
        *,
        strict: bool = False,
    ) -> tuple[Twist, FloatArray]:
        """Camera velocity for the current image points.

        A run whose features or interaction matrix are not finite (coincident points,
        a point outside the model's domain) gets a NaN twist, so that a batch goes on
        with its other runs (the simulator marks that run diverged); with ``strict``
        it raises ``ValueError`` with the reason instead.

        Args:
            uv: (..., N, 2) current pixels, in the order of ``uv_star``; must be finite
                (a point that left the model's domain cannot be servoed on).
            true_depth: (..., N) true depths, required when ``depth == "true"``.
            runs: with per-run references, the indices of the runs that ``uv`` holds.
            strict: raise instead of returning a NaN twist.

        Returns:
            twist: (..., 6) camera velocity (v, omega), camera frame.
            error: (..., k) feature error s - s*.
        """
        e, L = self.error_and_interaction(uv, true_depth, runs)
        return self.law(e, L, uv, strict=strict), e

    def error_and_interaction(
        self, uv: Pixels, true_depth: FloatArray | None = None, runs: np.ndarray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """The feature error s - s* (..., k) and L_hat (..., k, 6) at the current pixels.

        The first half of ``twist``, for a law that corrects L_hat before using it (an
        on-line ``vsgym.controllers.broyden.BroydenCorrection``).
        """
        uv = float_array("uv", uv, self.uv_star.shape[-2:])
        if self.interaction == "desired":
            s = self.features.value(uv)
        else:
            s, L = _value_and_interaction(
                self.features, uv, self.depth_estimate(uv, true_depth, runs)
            )  # fmt: skip
            if self.interaction == "mean":
                L = 0.5 * (L + self._reference("L_star", runs))
        e = self.features.error(s, self._reference("s_star", runs))
        if self.interaction == "desired":
            L = np.broadcast_to(self._reference("L_star", runs), e.shape + (6,))
        return e, L

    def law(self, e: FloatArray, L: FloatArray, uv: Pixels, *, strict: bool = False) -> Twist:
        """The twist -lambda L^+ e (..., 6) at the pixels ``uv``: the second half of ``twist``.

        A run with a non-finite e or L gets a NaN twist; with ``strict``, ``ValueError``.
        """
        # a scalar gain multiplies as the array of it would, without making the array
        adaptive = isinstance(self.gain, AdaptiveGain)
        lam = self.gain(e).reshape(-1, 1) if adaptive else self.gain
        Lf, ef = L.reshape(-1, *L.shape[-2:]), e.reshape(-1, e.shape[-1])
        if np.isfinite(Lf).all() and np.isfinite(ef).all():  # the common case, no masks
            vf = -lam * pseudo_inverse_apply(Lf, ef, self.pinv_threshold)
        else:
            # a degenerate view (NaN features) gives a NaN twist for its run only
            ok = np.isfinite(Lf).all(axis=(-2, -1)) & np.isfinite(ef).all(axis=-1)
            if strict:
                raise ValueError(_nan_reason(self.features.name, uv, ok.reshape(e.shape[:-1])))
            vf = np.full((len(ok), 6), np.nan)
            lam_ok = lam[ok] if adaptive else lam
            vf[ok] = -lam_ok * pseudo_inverse_apply(Lf[ok], ef[ok], self.pinv_threshold)
        return vf.reshape(e.shape[:-1] + (6,))


def _value_and_interaction(
    features: FeatureSet, uv: Pixels, depth: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Features and interaction matrix, in one pass where the feature set offers one."""
    both = getattr(features, "value_and_interaction", None)
    if both is not None:
        return both(uv, depth)
    return features.value(uv), features.interaction(uv, depth)


def _normal_inverse(L: FloatArray, rcond: float) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """L^T, (L^T L)^-1 of a stack (B, k, n), and the members for which they give L^+.

    A member qualifies when a bound on cond(L^T L), n ||A||_1 ||A^-1||_1 (the 2-norm
    condition is at most n times the 1-norm one), is within ``NORMAL_EQUATIONS_MAX_COND``
    and within 1 / rcond^2 (so that SVD's cutoff would keep every singular value). Near a
    local minimum the twist is a small difference of large terms and its rounding decides
    when the run stalls: the cheaper bound tr(A) ||A^-1||_F let one more member through
    and moved one stall of Table II (fisheye) by 449 iterations; this one moves none.
    """
    Lt = L.swapaxes(-1, -2)
    A = Lt @ L
    n = A.shape[-1]
    # one LAPACK inverse per member, whatever the stack's size: a run's twist does not
    # depend on the runs servoed beside it
    try:
        Ai = np.linalg.inv(A)
    except np.linalg.LinAlgError:  # an exactly singular member: each inverted alone
        Ai = np.full(A.shape, np.nan)
        for i, a in enumerate(A):
            with contextlib.suppress(np.linalg.LinAlgError):
                Ai[i] = np.linalg.inv(a)
    c1 = np.abs(A).sum(axis=-2).max(axis=-1) * np.abs(Ai).sum(axis=-2).max(axis=-1)
    good = n * c1 <= min(NORMAL_EQUATIONS_MAX_COND, rcond**-2)  # False for NaN
    return Lt, Ai, good


def _stack(L: FloatArray) -> FloatArray:
    L = np.asarray(L, dtype=float)
    if L.ndim < 2:
        raise ValueError(f"L must be (..., k, n), got shape {L.shape}")
    return L.reshape(-1, *L.shape[-2:])


def pseudo_inverse(L: FloatArray, rcond: float = PINV_THRESHOLD) -> FloatArray:
    """``np.linalg.pinv(L, rcond)`` of a stack (..., k, n), at a fraction of its cost.

    Members of full column rank and moderate condition (``NORMAL_EQUATIONS_MAX_COND``)
    use (L^T L)^-1 L^T, one batched n x n inverse instead of an SVD each; the others
    (rank-deficient, ill-conditioned, non-finite, or k < n) take ``np.linalg.pinv``.

    Returns:
        (..., n, k): L^+, equal to ``np.linalg.pinv``'s to about cond(L)^2 1e-16.
    """
    flat = _stack(L)
    k, n = flat.shape[-2:]
    if k < n or len(flat) == 0:
        return np.linalg.pinv(np.asarray(L, dtype=float), rcond=rcond)
    Lt, Ai, good = _normal_inverse(flat, rcond)
    with np.errstate(all="ignore"):  # the members that are not good take the SVD below
        out = Ai @ Lt  # on the whole stack: a member's bits do not depend on the others
    if not good.all():
        out[~good] = np.linalg.pinv(flat[~good], rcond=rcond)
    return out.reshape(np.shape(L)[:-2] + (n, k))


def pseudo_inverse_apply(L: FloatArray, e: FloatArray, rcond: float = PINV_THRESHOLD) -> FloatArray:
    """L^+ e for stacks L (..., k, n) and e (..., k): ``pseudo_inverse(L, rcond) @ e``.

    The fast members solve the normal equations, (L^T L)^-1 (L^T e), without forming L^+.

    Returns:
        (..., n).
    """
    flat = _stack(L)
    k, n = flat.shape[-2:]
    ef = np.asarray(e, dtype=float).reshape(-1, k, 1)
    if k < n or len(flat) == 0:
        return (pseudo_inverse(flat, rcond) @ ef).reshape(np.shape(L)[:-2] + (n,))
    Lt, Ai, good = _normal_inverse(flat, rcond)
    with np.errstate(all="ignore"):  # the members that are not good take the SVD below
        out = Ai @ (Lt @ ef)  # on the whole stack: a member's bits do not depend on the others
    if not good.all():
        out[~good] = np.linalg.pinv(flat[~good], rcond=rcond) @ ef[~good]
    return out.reshape(np.shape(L)[:-2] + (n,))


def _check_distinct(uv_star: Pixels) -> None:
    """Refuse a reference with two points closer than ``MIN_POINT_DISTANCE``."""
    d = np.linalg.norm(uv_star[..., :, None, :] - uv_star[..., None, :, :], axis=-1)
    n = uv_star.shape[-2]
    d = d + np.where(np.eye(n, dtype=bool), np.inf, 0.0)
    if np.any(d < MIN_POINT_DISTANCE):
        i, j = sorted(np.argwhere(d.reshape(-1, n, n).min(axis=0) < MIN_POINT_DISTANCE)[0])
        raise ValueError(
            f"degenerate reference: points {i} and {j} of uv_star coincide (closer than "
            f"{MIN_POINT_DISTANCE:g} px)"
        )


def _nan_reason(name: str, uv: Pixels, ok: np.ndarray) -> str:
    """Why a twist is not finite, for ``IBVS.twist(strict=True)``."""
    bad = np.argwhere(~np.atleast_1d(ok)).reshape(-1)
    where = "" if np.ndim(ok) == 0 else f" (runs {bad[:5].tolist()})"
    flat = uv.reshape(-1, *uv.shape[-2:])[bad[0] if np.ndim(ok) else 0]
    d = np.linalg.norm(flat[:, None] - flat[None], axis=-1) + np.diag(np.full(len(flat), np.inf))
    if not np.all(np.isfinite(flat)):
        cause = "some image points are not finite"
    elif d.min() < MIN_POINT_DISTANCE:
        cause = "two image points coincide"
    else:
        cause = "the points are outside the model's domain or degenerate"
    return f"the {name} twist is not finite{where}: {cause}"
