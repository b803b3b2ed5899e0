"""2-D robustness maps: eig(Q), Bauer-Fike, Kharitonov and the non-linear loop per cell.

Each analytic variant (``vsgym.controllers.variants.Variant``: features, L_hat, depths)
has its own map: Q and Bauer-Fike with the variant's depths at the goal, the non-linear
loop with its interaction and depth modes.

A cell outside the models' domain (a point the true camera cannot image at the goal, a
model the camera class refuses, a feature set that cannot use the measured pixels, a
singular or non-finite Q) is marked in ``RobustnessMap.domain`` with NaN grids; it never
stops the map.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vsgym._checks import float_array, positive_int
from vsgym._types import FloatArray, Pose
from vsgym.cameras import Camera
from vsgym.controllers.ibvs import IBVS
from vsgym.controllers.robustness.axes import (
    Cell,
    ErrorAxis,
    FeatureFactory,
    base_camera,
    factory_name,
    feature_factory,
    make_cell,
)
from vsgym.controllers.robustness.closed_loop import (
    _camera_vector,
    bauer_fike_sum,
    closed_loop_matrix,
    goal_image,
    parameter_errors,
    sensitivities,
    stability_margin,
)
from vsgym.controllers.robustness.depth import critical_depth_error
from vsgym.controllers.robustness.kharitonov import characteristic_coefficients, kharitonov_stable
from vsgym.controllers.variants import Variant, goal_depths
from vsgym.geometry import pose_from_rotvec
from vsgym.targets import Target

__all__ = ["RobustnessMap", "robustness_map", "ROWS_PER_TASK"]

# errors that put a cell outside the models' domain (raised by cameras, feature sets, numpy)
_DOMAIN_ERRORS = (ValueError, np.linalg.LinAlgError)


@dataclass
class RobustnessMap:
    """Cell-by-cell robustness of one controller over two error axes; grids are (ny, nx).

    Attributes:
        x, y: the axes; x_values, y_values: their grid values.
        margin: smallest real part of eig(Q); eig_stable: margin > 0.
        bauer_fike: sum_i mu_i |g~_i|; bf_linear: that sum < 1 (the paper's first-order test);
        q_distance: ||Q - I||_2; certified: bf_linear and q_distance < 1 (a theorem).
        kharitonov: the interval polynomial over the box from the nominal cell to the
            cell (coefficient hull of the cells in it) passes Kharitonov's test.
        converged, iterations: the non-linear loop from a small displacement (None if skipped).
        direction: the per-point depth direction d of a depthdist axis: the worst one at
            the critical error (``critical_depth_error``) with the true intrinsics.
        domain: (ny, nx) whether the cell is inside the models' domain; outside, the
            grids are NaN (margin, sums), False (verdicts, convergence) and 0 (iterations).
            None (older maps) means every cell.
    """

    features: str
    target: str
    x: ErrorAxis
    y: ErrorAxis
    x_values: FloatArray
    y_values: FloatArray
    margin: FloatArray
    bauer_fike: FloatArray
    q_distance: FloatArray
    kharitonov: np.ndarray
    converged: np.ndarray | None = None
    iterations: np.ndarray | None = None
    direction: FloatArray | None = None
    domain: np.ndarray | None = None

    @property
    def eig_stable(self) -> np.ndarray:
        """(ny, nx) exact local stability."""
        return self.margin > 0

    @property
    def bf_linear(self) -> np.ndarray:
        """(ny, nx) the paper's first-order Bauer-Fike condition."""
        return self.bauer_fike < 1

    @property
    def certified(self) -> np.ndarray:
        """(ny, nx) Bauer-Fike certified: first-order sum and exact ||Q - I||_2 below 1."""
        return self.bf_linear & (self.q_distance < 1)

    @property
    def in_domain(self) -> np.ndarray:
        """(ny, nx) cells inside the models' domain (``domain``, all when None)."""
        return np.ones(self.margin.shape, bool) if self.domain is None else self.domain

    def nominal_index(self) -> tuple[int, int]:
        """(iy, ix) of the cell nearest to zero error."""
        return int(np.argmin(np.abs(self.y_values))), int(np.argmin(np.abs(self.x_values)))

    def box(self, iy: int, ix: int) -> tuple[slice, slice]:
        """The cells of the box from the nominal cell to cell (iy, ix)."""
        y0, x0 = self.nominal_index()
        return slice(min(y0, iy), max(y0, iy) + 1), slice(min(x0, ix), max(x0, ix) + 1)


def _box_hull(C: FloatArray, y0: int, x0: int, op: np.ufunc) -> FloatArray:
    """Cumulative op (np.minimum/np.maximum) of (ny, nx, k) over the boxes anchored at (y0, x0)."""
    out = np.empty_like(C)
    for ys in (slice(y0, None), slice(y0, None, -1)):
        for xs in (slice(x0, None), slice(x0, None, -1)):
            out[ys, xs] = op.accumulate(op.accumulate(C[ys, xs], axis=0), axis=1)
    return out


@dataclass
class _PixelMapped:
    """A controller that sees every run's pixels through its own affine map H_b (B, 3, 3).

    With the feature set's camera K_ref and H_b = K_ref K_b^-1, the features normalize
    pixels as K_b^-1 p: one batched loop serves a different nominal K per run.
    """

    ibvs: IBVS
    H: FloatArray

    def twist(self, uv, true_depth=None, runs=None):  # noqa: D102
        H = self.H if runs is None else self.H[runs]
        return self.ibvs.twist(_affine(H, uv), true_depth, runs)


def _affine(H: FloatArray, uv: FloatArray) -> FloatArray:
    return np.einsum("...ij,...nj->...ni", H[..., :2, :2], uv) + H[..., None, :2, 2]


ROWS_PER_TASK = 4
"""Grid rows of a robustness map computed as one task (``vsgym.parallel``)."""


_K_PARAMETERS = ("f", "aspect", "skew", "u0", "v0")  # what H = K_ref K^-1 can carry


@dataclass(frozen=True)
class _MapRows:
    """One task of ``robustness_map``: some rows of cells (picklable, no randomness).

    ``cells`` holds one ``Cell`` per grid cell, or None where the cell could not be
    built (outside the models' domain).
    """

    features: FeatureFactory
    target: Target
    desired_pose: Pose | None
    cells: list
    empirical: bool
    gain: float
    max_iter: int
    start_displacement: tuple
    label: str = ""
    seed: None = None
    interaction: str = "current"
    depth: str = "desired"


def _nan_grids(shape: tuple[int, int]) -> dict[str, np.ndarray]:
    return {
        "margin": np.full(shape, np.nan),
        "bauer_fike": np.full(shape, np.nan),
        "q_distance": np.full(shape, np.nan),
        "coeffs": np.full(shape + (7,), np.nan),
        "domain": np.zeros(shape, dtype=bool),
    }


def _cell_values(
    features: FeatureFactory, cells: list[Cell], depth_model: str = "desired"
) -> dict[str, np.ndarray]:
    """Margin, Bauer-Fike sum, ||Q - I|| and coefficients of cells sharing both cameras.

    ``depth_model`` (``VARIANT_DEPTHS``) turns the nominal depths into the controller's.
    """
    true, cam_hat = cells[0].camera, cells[0].model.camera
    feats = features(cam_hat)
    uv, depth = cells[0].uv, cells[0].depth
    z_hat = goal_depths(depth_model, np.stack([c.model.depth_hat for c in cells]))
    Q = closed_loop_matrix(feats, true, uv, depth, z_hat)
    if not np.all(np.isfinite(Q)):
        raise ValueError("Q is not finite")
    mu = sensitivities(feats, uv, z_hat)
    g = parameter_errors(true, cam_hat, depth, z_hat)
    return {
        "margin": stability_margin(Q),
        "bauer_fike": bauer_fike_sum(mu, g),
        "q_distance": np.linalg.norm(Q - np.eye(6), ord=2, axis=(-2, -1)),
        "coeffs": characteristic_coefficients(Q),
    }


def _map_rows(task: _MapRows) -> dict[str, np.ndarray]:
    """The grids (margin, Bauer-Fike sum, ||Q - I||, coefficients, loop) of the task's rows."""
    shape = (len(task.cells), len(task.cells[0]))
    out = _nan_grids(shape)
    # cells sharing the true and the nominal camera are computed as one batch of depth
    # estimates; a batch that fails is redone cell by cell, to mark only the bad cells
    groups: dict[tuple, list[tuple[int, int]]] = {}
    for iy, row in enumerate(task.cells):
        for ix, cell in enumerate(row):
            if cell is not None:
                key = (tuple(_camera_vector(cell.camera)), tuple(_camera_vector(cell.model.camera)))
                groups.setdefault(key, []).append((iy, ix))
    for members in groups.values():
        try:
            batches = [
                (
                    members,
                    _cell_values(task.features, [task.cells[i][j] for i, j in members], task.depth),
                )
            ]
        except _DOMAIN_ERRORS:
            batches = []
            for member in members:
                try:
                    cell = task.cells[member[0]][member[1]]
                    batches.append(([member], _cell_values(task.features, [cell], task.depth)))
                except _DOMAIN_ERRORS:
                    continue  # outside the domain: stays NaN
        for cells, values in batches:
            idx = tuple(np.array(cells).T)
            for key, value in values.items():
                out[key][idx] = value
            out["domain"][idx] = True
    if task.empirical:
        out["converged"], out["iterations"] = _empirical(task, out["domain"])
    return out


def robustness_map(
    features: str | FeatureFactory | Variant,
    camera: Camera,
    target: Target,
    x: ErrorAxis,
    y: ErrorAxis,
    *,
    grid: int = 41,
    desired_pose: Pose | None = None,
    empirical: bool = True,
    gain: float = 0.1,
    max_iter: int = 1000,
    start_displacement: Sequence[float] = (0.01, -0.01, 0.01, 0.02, -0.02, 0.01),
    direction: FloatArray | None = None,
    min_imbalance: float = 0.0,
    progress: bool = False,
    rows_per_task: int = ROWS_PER_TASK,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
) -> RobustnessMap:
    """Map eig(Q), Bauer-Fike, Kharitonov and empirical convergence over two error axes.

    Args:
        features: a feature factory (nominal camera -> feature set, picklable for
            worker processes; see ``feature_factory``), a key of ``FEATURE_SETS``
            ("points", "invariant", ...), both with the nominal depths at the goal in
            L_hat and the loop's current L_hat, or an analytic ``Variant`` (its depths
            in Q and Bauer-Fike, its L_hat and depths in the loop).
        camera: the true camera; the nominal one of each cell is it with the cell's errors.
        target: the point set; its goal is ``desired_pose`` (default the target's).
        x: the error axis along the columns (``ErrorAxis``, see ``parse_axis``).
        y: the error axis along the rows, not the same as ``x``.
        grid: cells per axis.
        desired_pose: the goal T_tc (target frame); default ``target.desired_pose``.
        empirical: also run the non-linear loop in every cell (IBVS; for a feature
            set current L_hat and the nominal depths at the goal, for a variant its own).
        gain: lambda of that loop.
        max_iter: its iteration limit.
        start_displacement: its start, (t in m, rotation vector in rad) about the goal,
            in the goal camera frame.
        direction: the depth direction d of a depthdist axis (N,); default the worst
            one of the feature set with per-point depths at its critical error (pass
            one to put several controllers' maps on the same cells).
        min_imbalance: with the default direction, the worst sign vertex whose
            depth-weighted sum is at least this fraction (``critical_depth_error``): 0.25
            is the rule of the residual env's "unbalanced" draws, which a constant depth
            cannot average away.
        progress: show a progress bar of the tasks.
        rows_per_task: grid rows computed as one task; the cells are independent, the
            result does not depend on it (nor on the backend).
        backend: ``"local"`` or ``"ray"`` (``vsgym.parallel.run_tasks``); the result
            does not depend on it, nor on ``workers``.
        workers: local processes, or CPUs of a local Ray.
        address: a running Ray cluster (``"auto"``), with backend ``"ray"``.

    Cells outside the models' domain are marked in ``domain`` (NaN grids), not fatal.
    """
    from vsgym.parallel import chunks, run_tasks

    variant = features if isinstance(features, Variant) else None
    # a feature set alone keeps the maps' historical controller: nominal depths at the
    # goal, current L_hat in the loop
    interaction, depth_model = (
        ("current", "desired") if variant is None else (variant.model_interaction, variant.depth)
    )
    if empirical and variant is not None and variant.interaction == "broyden":
        raise ValueError(
            f"variant {variant.name!r}: the on-line correction runs in the envs' episodes "
            "(vsgym study robustness-learned), not in this map's free-camera loop; use "
            "empirical=False (--no-empirical) for its eig(Q), the current law's where it starts"
        )
    make = feature_factory(features if variant is None else variant.features, target)
    if not isinstance(x, ErrorAxis) or not isinstance(y, ErrorAxis):
        raise TypeError("x and y must be ErrorAxis (see parse_axis)")
    if x.name == y.name:
        raise ValueError(f"the two axes must differ, got {x.name!r} twice")
    grid = positive_int("grid", grid)
    rows_per_task = positive_int("rows_per_task", rows_per_task)
    camera = base_camera(camera, (x.name, y.name))
    uv, depth, _ = goal_image(camera, target, desired_pose)
    xv, yv = x.values(grid), y.values(grid)
    if "depthdist" not in (x.name, y.name):
        direction = None
    elif direction is None:
        _, direction = critical_depth_error(
            make(camera), camera, uv, depth, min_imbalance=min_imbalance
        )
    else:
        direction = float_array("direction", direction, (len(depth),))

    # the zero-error cell raises what is a configuration error (an axis the camera lacks)
    make_cell(camera, target, {x.name: 0.0, y.name: 0.0}, direction, desired_pose, goal=(uv, depth))

    def cell(a: float, b: float) -> Cell | None:
        try:
            errors = {x.name: float(a), y.name: float(b)}
            return make_cell(camera, target, errors, direction, desired_pose, goal=(uv, depth))
        except _DOMAIN_ERRORS:
            return None

    cells = [[cell(a, b) for a in xv] for b in yv]
    start = tuple(float(v) for v in float_array("start_displacement", start_displacement, (6,)))
    tasks = [
        _MapRows(
            make,
            target,
            desired_pose,
            cells[rows.start : rows.stop],
            empirical,
            gain,
            max_iter,
            start,
            label=f"rows {rows.start}-{rows.stop - 1}",
            interaction=interaction,
            depth=depth_model,
        )  # fmt: skip
        for rows in chunks(grid, rows_per_task)
    ]
    parts = run_tasks(
        _map_rows,
        tasks,
        backend=backend,
        workers=workers,
        address=address,
        desc="robustness map",
        progress=progress,
    )
    grids = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    result = RobustnessMap(
        features=factory_name(make) if variant is None else variant.name,
        target=target.name,
        x=x,
        y=y,
        x_values=xv,
        y_values=yv,
        margin=grids["margin"],
        bauer_fike=grids["bauer_fike"],
        q_distance=grids["q_distance"],
        kharitonov=np.zeros((grid, grid), dtype=bool),
        direction=direction,
        domain=grids["domain"],
    )
    # the Kharitonov boxes span many rows: their hulls are taken here, over the whole grid;
    # a box with a cell outside the domain has NaN bounds and is not certified
    y0, x0 = result.nominal_index()
    lo = _box_hull(grids["coeffs"], y0, x0, np.minimum)
    hi = _box_hull(grids["coeffs"], y0, x0, np.maximum)
    with np.errstate(invalid="ignore"):
        result.kharitonov = (
            kharitonov_stable(lo, hi) & ~np.isnan(lo).any(-1) & ~np.isnan(hi).any(-1)
        )
    if empirical:
        result.converged, result.iterations = grids["converged"], grids["iterations"]
    return result


def _empirical(task: _MapRows, domain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(converged, iterations) grids of the non-linear loop.

    One batch per true camera and per nominal model beyond K (xi, a lens): within a
    batch each cell's nominal K enters through its pixel map H.
    """
    from vsgym.freecam import run_servo

    target, desired_pose = task.target, task.desired_pose
    goal = target.desired_pose if desired_pose is None else np.asarray(desired_pose, float)
    start = float_array("start_displacement", task.start_displacement, (6,))
    start_pose = goal @ pose_from_rotvec(start[3:], start[:3])
    shape = domain.shape
    converged = np.zeros(shape, dtype=bool)
    iterations = np.zeros(shape, dtype=int)
    groups: dict[tuple, list] = {}
    for iy, row in enumerate(task.cells):
        for ix, c in enumerate(row):
            if c is None or not domain[iy, ix]:
                continue
            cam = c.model.camera
            beyond_k = tuple(getattr(cam, n) for n in cam.parameter_names if n not in _K_PARAMETERS)
            groups.setdefault((tuple(_camera_vector(c.camera)), beyond_k), []).append((iy, ix, c))

    def run(cells: list) -> None:
        ref = cells[0][2].model.camera  # K of this batch's features; each cell's enters by H
        feats = task.features(ref)
        H = np.stack([ref.K @ np.linalg.inv(c.model.camera.K) for _, _, c in cells])
        z_hat = np.stack([c.model.depth_hat for _, _, c in cells])
        uv = cells[0][2].uv
        ibvs = IBVS(
            feats,
            _affine(H, uv),
            z_hat,
            gain=task.gain,
            interaction=task.interaction,
            depth=task.depth,
        )
        starts = np.broadcast_to(start_pose, (len(cells), 4, 4))
        res = run_servo(
            _PixelMapped(ibvs, H), cells[0][2].camera, target, starts,
            desired_pose=goal, max_iter=task.max_iter, record=False,
        )  # fmt: skip
        idx = tuple(np.array([(iy, ix) for iy, ix, _ in cells]).T)
        converged[idx] = res.converged
        iterations[idx] = res.iterations

    for cells in groups.values():
        try:
            run(cells)
        except _DOMAIN_ERRORS:
            for one in cells:  # mark only the cells whose loop cannot run
                try:
                    run([one])
                except _DOMAIN_ERRORS:
                    continue
    return converged, iterations
