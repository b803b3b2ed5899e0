"""Convergence-rate study of Tahri et al. 2010, section IV-C (Tables I and II), batched.

Protocol: random (initial, desired) pose pairs; every feature set servos the same
pairs with the current interaction matrix and lambda = 0.1; a run converges when the
camera is within 1 mm and 0.1 degree of the desired pose before the iteration limit.
With ``noisy``, the controller's camera has a 10 % focal error and a 20 px
principal-point error and the image points carry Gaussian noise.

All runs of a feature set advance together in one vectorised loop (``run_servo``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vsgym._checks import finite_scalar, positive_int
from vsgym._types import Pose
from vsgym.cameras import Camera
from vsgym.controllers import FEATURE_SETS, IBVS, make_features
from vsgym.errors import ModelError
from vsgym.freecam import STATUSES, run_servo
from vsgym.geometry import invert, make_pose, transform_points
from vsgym.parallel import chunks, run_tasks, spawn_seeds
from vsgym.targets import Target

__all__ = [
    "random_views",
    "tahri_pose_pairs",
    "ConvergenceResult",
    "convergence_study",
    "PAPER_RATES",
    "FAILURE_CAUSES",
    "RUNS_PER_TASK",
]

RUNS_PER_TASK = 100
"""Runs servoed as one batch in one task: large enough for the batch to pay, small
enough that 600 runs x 3 feature sets make 18 tasks to share among workers."""

PAPER_RATES: dict[tuple[str, bool], dict[str, float]] = {
    ("square", False): {"sdelta": 1.0, "it": 0.744, "points": 0.621},
    ("square", True): {"sdelta": 0.9983, "it": 0.7383, "points": 0.6233},
    ("tahri6", False): {"sdelta": 0.998, "sdelta-all": 0.856, "it-all": 0.86, "points": 0.788},
}
"""Convergence rates of Tahri 2010, Tables I and II (pinhole camera), by (target, noisy)."""

FAILURE_CAUSES: dict[str, str] = {
    "local_minimum": "local minimum",
    "diverged": "divergence or singularity",
    "max_iter": "iteration limit",
}


def random_views(
    rng: np.random.Generator,
    target: Target,
    camera: Camera,
    n: int,
    *,
    max_tilt: float = np.deg2rad(19.9),
    max_draws: int = 1000,
) -> Pose:
    """Camera poses drawn as in Tahri 2010 IV-C 4): n poses T_tc in the target frame.

    The target's points are translated by t = (1.5 s1, 1.5 s2, 1.7 s3) (s1, s2 standard
    normal, s3 uniform on [0, 1]); the camera is rotated about its optical axis by an
    angle uniform on [0, 2 pi], and its optical axis is drawn uniformly on the cap of
    half-angle ``max_tilt`` about the direction of the points' centroid. Draws with a
    point outside the image [1, width] x [1, height] are rejected. The paper only says
    that the rotation keeps the points in the image; ``max_tilt`` is this suite's
    choice, and the README gives the rates' sensitivity to it.

    Args:
        rng: the random generator.
        target: the point set.
        camera: the true camera (its image bounds decide acceptance).
        n: number of poses.
        max_tilt: half-angle of the cap of optical-axis directions, radians.
        max_draws: draws allowed per accepted pose before giving up.
    """
    n = positive_int("n", n)
    centroid = target.points.mean(axis=0)
    accepted: list[np.ndarray] = []
    draws = 0
    while sum(len(a) for a in accepted) < n:
        m = 2 * n
        draws += m
        if draws > max_draws * n:
            raise ValueError(f"fewer than {n} views of the target fit the image in {draws} draws")
        t = np.column_stack(
            [1.5 * rng.standard_normal(m), 1.5 * rng.standard_normal(m), 1.7 * rng.uniform(0, 1, m)]
        )
        roll = rng.uniform(0.0, 2 * np.pi, m)
        d = centroid + t  # direction of the centroid from the camera at -t
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        axis = np.cross([0.0, 0.0, 1.0], d)
        angle = np.arccos(np.clip(d[:, 2], -1.0, 1.0))
        sin = np.linalg.norm(axis, axis=1, keepdims=True)
        rotvec = np.where(sin > 1e-12, axis / np.where(sin > 0, sin, 1.0), 0.0) * angle[:, None]
        R = Rotation.from_rotvec(rotvec) * Rotation.from_rotvec(np.outer(roll, [0, 0, 1.0]))
        # optical axis uniform on the spherical cap of half-angle max_tilt about the centroid
        cos = rng.uniform(np.cos(max_tilt), 1.0, m)
        phi = rng.uniform(0, 2 * np.pi, m)
        tv = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(m)]) * np.arccos(cos)[:, None]
        R = R * Rotation.from_rotvec(tv)
        poses = make_pose(R.as_matrix(), -t)
        uv, valid = camera.project(transform_points(invert(poses), target.points))
        with np.errstate(invalid="ignore"):
            inside = (
                valid
                & (uv[..., 0] >= 1)
                & (uv[..., 0] <= camera.width)
                & (uv[..., 1] >= 1)
                & (uv[..., 1] <= camera.height)
            )
        accepted.append(poses[inside.all(axis=1)])
    return np.concatenate(accepted)[:n]


def tahri_pose_pairs(
    rng: np.random.Generator, target: Target, camera: Camera, n: int, **kwargs
) -> tuple[Pose, Pose]:
    """``n`` (initial, desired) pose pairs, both drawn by ``random_views(..., **kwargs)``."""
    return random_views(rng, target, camera, n, **kwargs), random_views(
        rng, target, camera, n, **kwargs
    )


@dataclass
class ConvergenceResult:
    """Rates and failure causes of a convergence study, per feature set."""

    target: str
    camera: str
    runs: int
    seed: int
    noisy: bool
    max_iter: int
    rates: dict[str, float] = field(default_factory=dict)
    failures: dict[str, dict[str, int]] = field(default_factory=dict)
    median_iterations: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The JSON document of the study."""
        return dataclasses.asdict(self)

    def table(self, paper: dict[str, float] | None = None) -> str:
        """A text table like the paper's Tables I and II, with the paper's row if given."""
        names = list(self.rates)
        width = max(12, *(len(n) + 2 for n in names))
        head = "features".ljust(28) + "".join(n.rjust(width) for n in names)
        row = ("noisy" if self.noisy else "perfect data").ljust(28) + "".join(
            f"{100 * self.rates[n]:.2f} %".rjust(width) for n in names
        )
        lines = [head, row]
        if paper:
            lines.append(
                "  paper".ljust(28)
                + "".join(
                    (f"{100 * paper[n]:.2f} %" if n in paper else "-").rjust(width) for n in names
                )
            )
        for cause, label in FAILURE_CAUSES.items():
            lines.append(
                f"  {label}".ljust(28)
                + "".join(str(self.failures[n][cause]).rjust(width) for n in names)
            )
        return "\n".join(lines)


@dataclass(frozen=True)
class _ServoChunk:
    """A chunk of runs of one feature set with its noise seed: one task (picklable)."""

    features: str
    model: Camera
    camera: Camera
    target: Target
    uv_star: np.ndarray
    depth_star: np.ndarray
    initial: Pose
    desired: Pose
    gain: float
    max_iter: int
    pixel_noise: float
    seed: int
    one_by_one: bool = False
    label: str = ""


def _servo_chunks(chunks: list[_ServoChunk]) -> list[tuple[np.ndarray, np.ndarray]]:
    """``[_servo_chunk(c) for c in chunks]`` of chunks of one feature set, as one batch.

    Every chunk's pixel noise comes from its own generator (``run_servo``'s per-run
    ``rng``), and a run's twist does not depend on the runs beside it, so a chunk's
    runs end as they would servoed alone: batching the chunks only saves iterations.
    """
    first = chunks[0]

    def joined(name: str) -> np.ndarray:
        return np.concatenate([getattr(c, name) for c in chunks])

    ctrl = IBVS(
        make_features(first.features, first.model, first.target),
        joined("uv_star"),
        joined("depth_star"),
        gain=first.gain,
    )
    rng = [g for c in chunks for g in [np.random.default_rng(c.seed)] * len(c.initial)]
    res = run_servo(
        ctrl,
        first.camera,
        first.target,
        joined("initial"),
        desired_pose=joined("desired"),
        max_iter=first.max_iter,
        pixel_noise=first.pixel_noise,
        rng=rng,
        record=False,
    )
    cuts = np.cumsum([len(c.initial) for c in chunks])[:-1]
    return list(zip(np.split(res.status, cuts), np.split(res.iterations, cuts)))


def _servo_chunk(task: _ServoChunk) -> tuple[np.ndarray, np.ndarray]:
    """(status, iterations) of the chunk's runs."""
    if not task.one_by_one:
        return _servo_chunks([task])[0]
    ctrl = IBVS(
        make_features(task.features, task.model, task.target),
        task.uv_star,
        task.depth_star,
        gain=task.gain,
    )
    servo = dict(
        max_iter=task.max_iter,
        pixel_noise=task.pixel_noise,
        rng=np.random.default_rng(task.seed),
        record=False,
    )
    parts = [
        run_servo(
            ctrl.for_runs([b]),
            task.camera,
            task.target,
            task.initial[b],
            desired_pose=task.desired[b],
            **servo,
        )  # fmt: skip
        for b in range(len(task.initial))
    ]
    return np.concatenate([p.status for p in parts]), np.concatenate([p.iterations for p in parts])


def convergence_study(
    target: Target,
    camera: Camera,
    features: Sequence[str] = ("sdelta", "it", "points"),
    *,
    runs: int = 600,
    seed: int = 0,
    noisy: bool = False,
    focal_error: float = 0.10,
    pp_error: float = 20.0,
    pixel_noise: float = 0.1,
    gain: float = 0.1,
    max_iter: int = 2000,
    max_tilt_deg: float | None = None,
    camera_name: str = "",
    progress: bool = False,
    one_by_one: bool = False,
    runs_per_task: int = RUNS_PER_TASK,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
) -> ConvergenceResult:
    """Convergence rates of IBVS with each feature set over the same random pose pairs.

    Args:
        target: the point set (the paper: ``square`` for Table I, ``tahri6`` for II).
        camera: the true camera (the paper: F = 800 px, u0 = v0 = 400 px, 800x800).
        features: names of ``FEATURE_SETS``.
        runs: number of (initial, desired) pose pairs.
        seed: seeds the pose pairs and the noise.
        noisy: the paper's second row: calibration errors and pixel noise.
        focal_error: relative focal error of the controller's camera when noisy.
        pp_error: principal-point error (px, on u0 and v0) when noisy.
        pixel_noise: std of the image-point noise when noisy (px).
        gain: lambda.
        max_iter: iteration limit of a run.
        max_tilt_deg: half-angle of the random optical-axis cap of the pose draws;
            default 3/4 of the camera's horizontal half field of view (19.9 deg for the
            paper's camera), so that the protocol adapts to a wider (fisheye) image.
        camera_name: label of the camera in the result.
        progress: show the tasks' progress, then one line per feature set.
        one_by_one: servo the runs one at a time instead of in batches (same
            results; the reference of the speed benchmark).
        runs_per_task: runs of one chunk, one task (``vsgym.parallel``); in one process
            the chunks of a feature set are servoed as one batch. The results depend on
            it only through the pixel noise, drawn per chunk.
        backend: ``"local"`` or ``"ray"`` (``vsgym.parallel.run_tasks``); the result
            does not depend on it, nor on ``workers``.
        workers: local processes, or CPUs of a local Ray.
        address: a running Ray cluster (``"auto"``), with backend ``"ray"``.

    Randomness: the pose pairs come from ``SeedSequence(seed)``'s first child; the pixel
    noise of feature set i, chunk c from ``spawn_seeds(seed, ., key=(1 + i,))[c]``.
    """
    runs = positive_int("runs", runs)
    max_iter = positive_int("max_iter", max_iter)
    for name in features:
        if name not in FEATURE_SETS:
            raise ValueError(f"unknown feature set {name!r}; allowed: {', '.join(FEATURE_SETS)}")
    focal_error = finite_scalar("focal_error", focal_error)
    if focal_error <= -1:
        raise ValueError(f"focal_error must be > -1, got {focal_error}")
    runs_per_task = positive_int("runs_per_task", runs_per_task)
    seeds = np.random.SeedSequence(seed).spawn(1)
    t0 = time.perf_counter()
    if max_tilt_deg is None:
        max_tilt_deg = 0.75 * np.rad2deg(camera.fov[0]) / 2
    max_tilt_deg = finite_scalar("max_tilt_deg", max_tilt_deg, nonneg=True)
    if max_tilt_deg > 180:  # a cap of optical-axis directions: at most the whole sphere
        raise ValueError(f"max_tilt_deg must be at most 180 (deg), got {max_tilt_deg:g}")
    initial, desired = tahri_pose_pairs(
        np.random.default_rng(seeds[0]), target, camera, runs, max_tilt=np.deg2rad(max_tilt_deg)
    )
    model = camera
    if noisy:
        model = ModelError(focal=focal_error, pp=pp_error).nominal_camera(camera)
    X_star = transform_points(invert(desired), target.points)
    uv_star, _ = camera.project(X_star)  # the reference images, taken by the true camera
    result = ConvergenceResult(
        target=target.name,
        camera=camera_name or type(camera).__name__,
        runs=runs,
        seed=seed,
        noisy=noisy,
        max_iter=max_iter,
        settings={
            "gain": gain,
            "interaction": "current",
            "depth": "true",
            "tolerance_mm": 1.0,
            "tolerance_deg": 0.1,
            "max_tilt_deg": max_tilt_deg,
            "focal_error": focal_error if noisy else 0.0,
            "pp_error_px": pp_error if noisy else 0.0,
            "pixel_noise_px": pixel_noise if noisy else 0.0,
            "runs_per_task": runs_per_task,
            "camera": {k: v for k, v in dataclasses.asdict(camera).items() if k != "zoom"},
        },
    )
    # one chunk per (feature set, runs_per_task runs); the chunks and the noise seeds
    # depend on the study only, so every backend and worker count draws the same noise
    parts = chunks(runs, runs_per_task)
    tasks = []
    for i, name in enumerate(features):
        noise_seeds = spawn_seeds(seed, len(parts), key=(1 + i,))
        for c, part in enumerate(parts):
            sel = slice(part.start, part.stop)
            tasks.append(
                _ServoChunk(
                    features=name,
                    model=model,
                    camera=camera,
                    target=target,
                    uv_star=uv_star[sel],
                    depth_star=model.depth(X_star[sel]),
                    initial=initial[sel],
                    desired=desired[sel],
                    gain=gain,
                    max_iter=max_iter,
                    pixel_noise=pixel_noise if noisy else 0.0,
                    seed=noise_seeds[c],
                    one_by_one=one_by_one,
                    label=f"{name}, runs {part.start}-{part.stop - 1}",
                )
            )
    outcomes = run_tasks(
        _servo_chunk,
        tasks,
        backend=backend,
        workers=workers,
        address=address,
        desc="convergence",
        progress=progress,
        # in one process, the chunks of a feature set in one batch: the same results, in a
        # fraction of the iterations (across workers, one chunk per task)
        batch=None if one_by_one else _servo_chunks,
        batch_key=lambda task: task.features,
    )
    for i, name in enumerate(features):
        mine = outcomes[i * len(parts) : (i + 1) * len(parts)]
        status = np.concatenate([o[0] for o in mine])
        iterations = np.concatenate([o[1] for o in mine])
        counts = {s: int(np.sum(status == s)) for s in STATUSES}
        result.rates[name] = counts["converged"] / runs
        result.failures[name] = {c: counts[c] for c in FAILURE_CAUSES}
        conv = iterations[status == "converged"]
        result.median_iterations[name] = float(np.median(conv)) if len(conv) else float("nan")
        if progress:
            print(f"  {name}: {100 * result.rates[name]:.2f} % converged", flush=True)
    result.seconds = time.perf_counter() - t0
    return result
