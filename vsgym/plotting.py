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

__all__ = [
    "plot_servo_run",
    "plot_zoom_servo_run",
    "plot_robustness_map",
    "plot_learned_robustness",
    "plot_zoom_comparison",
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_zoom_servo_run(
    result: ServoResult, camera: Camera, uv_star: np.ndarray, *, run: int = 0, title: str = ""
) -> Figure:
    """Eight panels like Malis 2003 Fig. 4 for a run with a zoom (``run_servo(zoom=...)``).

    The true focal length, feature errors, translational and rotational velocities,
    the image trajectories (at the focal of each frame), the start, final and
    reference images, and the translation and rotation errors.
    """
    if result.uv is None:
        raise ValueError("the result has no trajectories: run run_servo(..., record=True)")
    plt = _pyplot()
    n = int(result.iterations[run])
    k = np.arange(n + 1) * result.dt
    focal = result.focal[: n + 1, run] if result.focal is not None else np.full(n + 1, camera.f)
    uv = result.uv[: n + 1, run]
    pe = result.pose_errors[: n + 1, run]
    fig, axes = plt.subplots(2, 4, figsize=(18, 8), constrained_layout=True)
    a = axes.ravel()
    a[0].plot(k, focal)
    a[0].set(title="(a) true focal length", xlabel="iteration", ylabel="f (px)")
    a[1].plot(k[:n], result.errors[:n, run], lw=1)
    a[1].set(title="(b) feature errors s - s*", xlabel="iteration")
    for ax, cols, unit, names, panel in (
        (a[2], slice(0, 3), "m / step", ("v_x", "v_y", "v_z"), "(c) translational velocity"),
        (a[3], slice(3, 6), "rad / step", ("w_x", "w_y", "w_z"), "(d) rotational velocity"),
    ):
        for name, series in zip(names, result.twists[:n, run, cols].T):
            ax.plot(k[:n], series, label=name)
        ax.set(title=panel, xlabel="iteration", ylabel=unit)
        ax.legend()
    for ax, panel in (
        (a[4], "(e) image trajectories"),
        (a[5], "(f) start o, final +, reference *"),
    ):
        ax.add_patch(
            plt.Rectangle((0, 0), camera.width, camera.height, fill=False, ec="0.5", ls="--")
        )
        ax.set(title=panel, xlabel="u (px)", ylabel="v (px)")
        ax.set(xlim=(0, camera.width), ylim=(camera.height, 0))
        ax.set_aspect("equal")
    a[4].plot(uv[:, :, 0], uv[:, :, 1], lw=1)
    a[5].plot(uv[0, :, 0], uv[0, :, 1], "o", mfc="none", label=f"start, f={focal[0]:.0f}")
    a[5].plot(uv[-1, :, 0], uv[-1, :, 1], "+", ms=10, label=f"final, f={focal[-1]:.0f}")
    a[5].plot(uv_star[:, 0], uv_star[:, 1], "*", label="reference")
    a[5].legend(fontsize=8)
    a[6].semilogy(k, np.maximum(pe[:, 0], 1e-12) * 1e3)
    a[6].set(title="(g) translation error", xlabel="iteration", ylabel="mm")
    a[7].semilogy(k, np.maximum(np.rad2deg(pe[:, 1]), 1e-12))
    a[7].set(title="(h) rotation error", xlabel="iteration", ylabel="deg")
    for ax in a[[0, 1, 2, 3, 6, 7]]:
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{title}  [{result.status[run]}, {n} iterations]".strip())
    return fig


def plot_robustness_map(rmap, *, title: str = "") -> Figure:
    """Regions of a ``RobustnessMap`` over its two error axes, overlaid.

    Filled: eig(Q) stable (grey) / unstable (white); hatched: Bauer-Fike certified;
    solid contour: Kharitonov-certified boxes; dots: the non-linear loop did not converge;
    dark grey: cells outside the models' domain (``RobustnessMap.domain``).
    """
    plt = _pyplot()
    x, y = rmap.x_values, rmap.y_values
    fig, ax = plt.subplots(figsize=(7.5, 6), constrained_layout=True)
    ax.contourf(x, y, rmap.eig_stable.astype(float), levels=[-0.5, 0.5, 1.5],
                colors=["white", "0.8"])  # fmt: skip
    ax.contour(x, y, rmap.margin, levels=[0.0], colors="k", linewidths=1.5)
    ax.contourf(x, y, rmap.certified.astype(float), levels=[0.5, 1.5], colors="none",
                hatches=["//"])  # fmt: skip
    if rmap.kharitonov.any():
        ax.contour(x, y, rmap.kharitonov.astype(float), levels=[0.5], colors="tab:blue")
    outside = ~rmap.in_domain
    if outside.any():  # cells outside the models' domain: dark grey
        dx, dy = (x[1] - x[0]) / 2, (y[1] - y[0]) / 2
        ax.imshow(np.where(outside, 1.0, np.nan), origin="lower", cmap="Greys", vmin=0, vmax=2,
                  extent=(x[0] - dx, x[-1] + dx, y[0] - dy, y[-1] + dy), aspect="auto",
                  interpolation="nearest")  # fmt: skip
    if rmap.converged is not None:
        yy, xx = np.meshgrid(y, x, indexing="ij")
        bad = ~rmap.converged & rmap.in_domain
        ax.plot(xx[bad], yy[bad], ".", color="tab:red", ms=3)
    handles = [
        plt.Rectangle((0, 0), 1, 1, fc="0.8", label="eig(Q) stable"),
        plt.Rectangle((0, 0), 1, 1, fc="white", ec="k", hatch="//", label="Bauer-Fike certified"),
        plt.Line2D([], [], color="tab:blue", label="Kharitonov-stable box (from nominal)"),
        plt.Line2D([], [], color="tab:red", marker=".", ls="", label="loop did not converge"),
    ]
    if outside.any():
        handles.append(plt.Rectangle((0, 0), 1, 1, fc="0.5", label="outside the model's domain"))
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    ax.set(xlabel=rmap.x.label, ylabel=rmap.y.label)
    ax.set_title(title or f"{rmap.features} on {rmap.target}: local stability")
    return fig


MAX_PANELS_PER_ROW = 4
"""Panels per row of ``plot_learned_robustness`` (more policies wrap into rows)."""


def plot_learned_robustness(summary: dict, *, title: str = "") -> Figure:
    """Success maps of ``vsgym study robustness-learned``, one panel per policy.

    One panel per model too (several training seeds: "residual-1", "residual-2", ...);
    more than ``MAX_PANELS_PER_ROW`` panels wrap into rows of about equal length.

    Colour: success rate of the cell; white contour: success >= 90 %; black contour:
    eig(Q) stability boundary of the analytic controller; hatched: Bauer-Fike
    certified; red dotted rectangle: the training box (``summary["training_box"]``,
    where present): cells outside it are out of distribution. Below the panels, the
    table of the success >= 90 % regions. The "best-analytic" panel shows the best
    variant's own regions; the "envelope" panel (each cell its own variant) none.
    """
    plt = _pyplot()
    x = np.asarray(summary["x"]["values"], dtype=float)
    y = np.asarray(summary["y"]["values"], dtype=float)
    regions = summary["analytic_regions"]
    stable = np.asarray(regions["eig_stable"], dtype=float)
    study = (
        np.asarray(regions["margin"], dtype=float),
        np.asarray(regions["bauer_fike_certified"], dtype=float),
    )
    variants = summary.get("variants")
    own = {}  # panels with regions other than the study controller's
    if variants is not None:
        best = variants["regions"][variants["best_local_class"]]
        own["best-analytic"] = (
            np.asarray(best["margin"], dtype=float),
            np.asarray(best["bauer_fike_certified"], dtype=float),
        )
        own["envelope"] = (np.full(stable.shape, np.nan), np.zeros(stable.shape))
    kinds = list(summary["success"])
    nrows = -(-len(kinds) // MAX_PANELS_PER_ROW)  # ceil: wrap into rows of at most 4
    ncols = -(-len(kinds) // nrows)  # the rows as even as they go
    fig, grid = plt.subplots(
        nrows, ncols, figsize=(4.6 * ncols + 1, 4.7 * nrows + 0.5), squeeze=False,
        constrained_layout=True,
    )  # fmt: skip
    axes = grid.ravel()
    for ax in axes[len(kinds) :]:
        ax.set_visible(False)
    dx, dy = (x[1] - x[0]) / 2, (y[1] - y[0]) / 2
    extent = (x[0] - dx, x[-1] + dx, y[0] - dy, y[-1] + dy)
    image = None
    box = summary.get("training_box")  # older documents have none
    for ax, kind in zip(axes, kinds):
        margin, certified = own.get(kind, study)
        rate = np.asarray(summary["success"][kind], dtype=float)
        image = ax.imshow(rate, origin="lower", extent=extent, vmin=0, vmax=1, cmap="viridis",
                          aspect="auto", interpolation="nearest")  # fmt: skip
        if (margin > 0).any() and (margin <= 0).any():
            ax.contour(x, y, margin, levels=[0.0], colors="k", linewidths=2)
        if certified.any():
            ax.contourf(x, y, certified, levels=[0.5, 1.5], colors="none", hatches=["//"])
        good = rate >= 0.9
        if good.any() and not good.all():
            ax.contour(x, y, good.astype(float), levels=[0.5], colors="w", linewidths=1.2,
                       linestyles="--")  # fmt: skip
        if box is not None:
            (x0, x1), (y0, y1) = box["x"], box["y"]
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="r",
                                       ls=":", lw=1.8))  # fmt: skip
        row = summary["table"]["policies"][kind]
        ax.set_title(f"{kind}: {row['cells']} cells >= 90 % ({row['cells_outside_eig_stable']} "
                     "outside eig(Q) stable)", fontsize=9)  # fmt: skip
        ax.set(xlabel=_axis_label(summary["x"]["name"]), ylabel=_axis_label(summary["y"]["name"]))
    fig.colorbar(image, ax=axes[: len(kinds)].tolist(), label="success rate", shrink=0.8)
    handles = [
        plt.Line2D([], [], color="k", lw=2, label="eig(Q) stability boundary"),
        plt.Rectangle((0, 0), 1, 1, fc="white", ec="k", hatch="//", label="Bauer-Fike certified"),
        plt.Line2D([], [], color="w", ls="--", label="success >= 90 %"),
    ]
    if box is not None:
        handles.append(plt.Line2D([], [], color="r", ls=":", lw=1.8, label="training box"))
    axes[0].legend(handles=handles, loc="lower left", fontsize=7, framealpha=0.8)
    n = summary["episodes_per_cell"]
    fig.suptitle(
        title
        or f"{summary['env']}, base '{summary['controller']}': success over {n} episodes per "
        f"cell (seed {summary['seed']}) and the analytic regions ({int(stable.sum())} of "
        f"{stable.size} cells eig(Q) stable)",
        fontsize=10,
    )
    return fig


def _axis_label(name: str) -> str:
    return {
        "focal": "focal error (f_hat / f - 1)",
        "pp": "principal-point error (px, u0 and v0)",
        "depth": "depth scale error (Z_hat / Z - 1)",
        "depthdist": "depth-distribution error e (Z_hat_i = Z_i (1 + e d_i))",
        "xi": "xi error (xi_hat - xi)",
    }[name]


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


def plot_zoom_comparison(
    rows: list[dict],
    focal_traces: dict[str, np.ndarray],
    *,
    dt: float,
    tolerance: tuple[float, float],
    margin_traces: dict[str, np.ndarray] | None = None,
) -> Figure:
    """Zoom policies side by side: success, final error, detection error, focal over time.

    Args:
        rows: the rows of ``vsgym study zoom`` (``label``, success rate and interval,
            median final errors and intervals, detection error).
        focal_traces: per label, the median focal length (px) at each step.
        dt: seconds per step.
        tolerance: success tolerance (m, deg), drawn on the error panel.
        margin_traces: per label, the median over episodes of the smallest border margin
            (fraction of the image side) at each step: a fifth panel (None: none).
    """
    plt = _pyplot()
    panels = 4 if margin_traces is None else 5
    fig, axes = plt.subplots(1, panels, figsize=(4.5 * panels, 4.4), constrained_layout=True)
    labels = [r["label"] for r in rows]
    x = np.arange(len(rows))
    # fixed zoom in grey, the agent in green, every rule a colour of its own
    palette = iter(["tab:orange", "tab:blue", "tab:purple", "tab:red", "tab:brown", "tab:pink",
                    "tab:olive", "tab:cyan"] * 4)  # fmt: skip
    colors = [
        "tab:green"
        if r["label"].startswith("zoom-agent")
        else "tab:gray"
        if r["label"].startswith("fixed")
        else next(palette)
        for r in rows
    ]

    def bars(ax, values, lows, highs, ylabel, title):
        values, lows, highs = (np.asarray(v, dtype=float) for v in (values, lows, highs))
        err = np.stack([values - lows, highs - values])
        ax.bar(x, values, color=colors, yerr=err, capsize=3)
        ax.set_xticks(x, labels, rotation=35, ha="right")
        ax.set(ylabel=ylabel, title=title)
        ax.grid(True, axis="y", alpha=0.3)

    sr = [100 * r["success_rate"] for r in rows]
    bars(
        axes[0],
        sr,
        [100 * r["success_rate_ci95"][0] for r in rows],
        [100 * r["success_rate_ci95"][1] for r in rows],
        "success rate (%)",
        "success (95 % Wilson interval)",
    )
    t = [r["final_translation_error_mm"] for r in rows]
    bars(
        axes[1],
        [v["median"] for v in t],
        [v["ci95"][0] for v in t],
        [v["ci95"][1] for v in t],
        "final translation error (mm)",
        "median final error (95 % bootstrap)",
    )
    axes[1].axhline(1e3 * tolerance[0], color="k", ls="--", lw=0.8, label="tolerance")
    axes[1].set_yscale("log")
    axes[1].legend()
    det = [r["detection_error_px"] or np.nan for r in rows]
    axes[2].bar(x, det, color=colors)
    axes[2].set_xticks(x, labels, rotation=35, ha="right")
    axes[2].set(ylabel="mean detection error (px)", title="centroid error of the detected discs")
    axes[2].grid(True, axis="y", alpha=0.3)
    traces = [(axes[3], focal_traces, "focal length (px)", "median focal length")]
    if margin_traces is not None:
        title = "median smallest border margin"
        traces.append((axes[4], margin_traces, "margin (fraction of the image side)", title))
    for ax, per_label, ylabel, title in traces:
        for (label, trace), color in zip(per_label.items(), colors):
            ax.plot(
                np.arange(len(trace)) * dt,
                trace,
                color=color,
                lw=1.2 if "fixed" in label else 2,
                label=label,
            )
        ax.set(xlabel="time (s)", ylabel=ylabel, title=title)
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    return fig
