"""Figures of servoing runs in the style of the papers (Tahri 2010 Figs. 6-8, Malis 2003 Fig. 4).

Matplotlib is imported lazily with the non-interactive Agg backend, so the core
stays importable and plotting works on machines without a display.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vsgym.cameras import Camera, UnifiedCamera
from vsgym.freecam import ServoResult

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["plot_servo_run"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_servo_run(
    result: ServoResult, camera: Camera, uv_star: np.ndarray, *, run: int = 0, title: str = ""
) -> Figure:
    """Six panels for one run, like the papers' figures.

    Feature errors, translational and rotational velocities, the image trajectories
    of the points, and the translation and rotation errors.

    Args:
        result: a ``run_servo`` result recorded with ``record=True``.
        camera: the true camera (for the image frame).
        uv_star: (N, 2) desired pixels.
        run: which run of the batch to draw.
        title: figure title.
    """
    if result.uv is None:
        raise ValueError("the result has no trajectories: run run_servo(..., record=True)")
    plt = _pyplot()
    n_it = int(result.iterations[run])
    k = np.arange(n_it + 1) * result.dt
    err = result.errors[:n_it, run]
    tw = result.twists[:n_it, run]
    uv = result.uv[: n_it + 1, run]
    pe = result.pose_errors[: n_it + 1, run]

    fig, axes = plt.subplots(2, 3, figsize=(14, 8), constrained_layout=True)
    ax = axes[0, 0]
    ax.plot(k[:n_it], err, lw=1)
    ax.set(title="(a) feature errors s - s*", xlabel="iteration", ylabel="error")
    ax = axes[0, 1]
    for i, name in enumerate(("v_x", "v_y", "v_z")):
        ax.plot(k[:n_it], tw[:, i], label=name)
    ax.set(title="(b) translational velocity", xlabel="iteration", ylabel="m / step")
    ax.legend()
    ax = axes[0, 2]
    for i, name in enumerate(("w_x", "w_y", "w_z")):
        ax.plot(k[:n_it], tw[:, 3 + i], label=name)
    ax.set(title="(c) rotational velocity", xlabel="iteration", ylabel="rad / step")
    ax.legend()

    ax = axes[1, 0]
    ax.add_patch(plt.Rectangle((0, 0), camera.width, camera.height, fill=False, ec="0.5", ls="--"))
    for j in range(uv.shape[1]):
        line = ax.plot(uv[:, j, 0], uv[:, j, 1], lw=1)[0]
        ax.plot(uv[0, j, 0], uv[0, j, 1], "o", color=line.get_color(), mfc="none")
        ax.plot(uv_star[j, 0], uv_star[j, 1], "*", color=line.get_color(), ms=10)
    if isinstance(camera, UnifiedCamera) and camera.xi > 1:  # border of the pixels that are rays
        centres_u = np.arange(camera.width) + 0.5
        centres_v = np.arange(camera.height) + 0.5
        ax.contour(centres_u, centres_v, camera.valid_mask(), levels=[0.5], colors="0.5")
    ax.set(title="(d) image trajectories (o start, * goal)", xlabel="u (px)", ylabel="v (px)")
    ax.set_aspect("equal")
    ax.invert_yaxis()

    ax = axes[1, 1]
    ax.semilogy(k, np.maximum(pe[:, 0], 1e-12) * 1e3)
    ax.set(title="(e) translation error", xlabel="iteration", ylabel="mm")
    ax = axes[1, 2]
    ax.semilogy(k, np.maximum(np.rad2deg(pe[:, 1]), 1e-12))
    ax.set(title="(f) rotation error", xlabel="iteration", ylabel="deg")
    for a in (axes[1, 1], axes[1, 2], *axes[0]):
        a.grid(True, alpha=0.3)
    status = result.status[run]
    fig.suptitle(f"{title}  [{status}, {n_it} iterations]".strip())
    return fig


_CAUSE_COLOURS = {
    "local_minimum": "tab:orange",
    "diverged": "tab:red",
    "max_iter": "tab:gray",
}


def plot_convergence_rates(
    rates: dict[str, float],
    failures: dict[str, dict[str, int]],
    runs: int,
    *,
    paper: dict[str, float] | None = None,
    title: str = "",
) -> Figure:
    """Stacked bars per feature set: converged runs and the causes of the failures.

    Args:
        rates: fraction of converged runs per feature set.
        failures: counts per feature set and cause (local_minimum, diverged, max_iter).
        runs: number of runs per feature set.
        paper: the paper's rates, drawn as black markers where given.
        title: figure title.
    """
    plt = _pyplot()
    names = list(rates)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(1.6 * len(names) + 4.5, 4.5), constrained_layout=True)
    conv = np.array([100 * rates[n] for n in names])
    ax.bar(x, conv, color="tab:green", label="converged")
    bottom = conv.copy()
    labels = {
        "local_minimum": "local minimum",
        "diverged": "divergence / singularity",
        "max_iter": "iteration limit",
    }
    for cause, colour in _CAUSE_COLOURS.items():
        h = np.array([100 * failures[n][cause] / runs for n in names])
        ax.bar(x, h, bottom=bottom, color=colour, label=labels[cause])
        bottom += h
    for xi, c in zip(x, conv):
        ax.text(xi, c / 2, f"{c:.1f} %", ha="center", va="center", color="white", fontsize=9)
    if paper:
        px = [i for i, n in enumerate(names) if n in paper]
        ax.plot(px, [100 * paper[names[i]] for i in px], "k_", ms=30, mew=2.5, label="paper")
    ax.set_xticks(x, names)
    ax.set(ylabel="% of runs", ylim=(0, 100), title=title)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    return fig


def plot_episodes(
    uv: list[np.ndarray],
    uv_star: np.ndarray,
    pose_errors: list[np.ndarray],
    success: list[bool],
    image_size: tuple[int, int],
    *,
    dt: float = 1.0,
    title: str = "",
    max_trajectories: int = 5,
) -> Figure:
    """Image trajectories of a few episodes and the pose errors of all of them.

    Args:
        uv: per episode, (T+1, N, 2) pixels.
        uv_star: (N, 2) reference pixels.
        pose_errors: per episode, (T+1, 2) translation (m) and rotation (deg) errors.
        success: per episode, whether it succeeded (green) or not (red).
        image_size: (width, height).
        dt: seconds per step.
        title: figure title.
        max_trajectories: episodes drawn in the image panel.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), constrained_layout=True)
    ax = axes[0]
    w, h = image_size
    ax.add_patch(plt.Rectangle((0, 0), w, h, fill=False, ec="0.5", ls="--"))
    for tr in uv[:max_trajectories]:
        for j in range(tr.shape[1]):
            ax.plot(tr[:, j, 0], tr[:, j, 1], lw=0.8, color=f"C{j}")
            ax.plot(tr[0, j, 0], tr[0, j, 1], "o", mfc="none", color=f"C{j}", ms=4)
    ax.plot(uv_star[:, 0], uv_star[:, 1], "k*", ms=9)
    ax.set(
        title=f"image trajectories ({min(len(uv), max_trajectories)} episodes)",
        xlabel="u (px)",
        ylabel="v (px)",
        xlim=(-0.05 * w, 1.05 * w),
        ylim=(1.05 * h, -0.05 * h),
    )
    ax.set_aspect("equal")
    for ax, col, label, scale in (
        (axes[1], 0, "translation error (mm)", 1e3),
        (axes[2], 1, "rotation error (deg)", 1.0),
    ):
        for pe, ok in zip(pose_errors, success):
            t = np.arange(len(pe)) * dt
            ax.semilogy(
                t,
                np.maximum(pe[:, col] * scale, 1e-6),
                color="tab:green" if ok else "tab:red",
                lw=0.7,
                alpha=0.6,
            )
        ax.set(xlabel="time (s)", ylabel=label, title=label.split(" (")[0] + " (green: success)")
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    return fig
