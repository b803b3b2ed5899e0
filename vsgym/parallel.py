"""Run independent tasks in-process, on a local process pool or on a Ray cluster.

    results = run_tasks(fn, tasks, backend="local", workers=2, desc="episodes")

The long commands (studies, evaluations, sweeps) split their work into tasks of a
fixed size (a chunk of runs, of grid cells, of episodes; one training run), each a
picklable object that carries its own seed, and map a top-level function over them.
Results come back in task order whatever the backend, and the split never depends on
the number of workers, so a result is the same on one worker, on a pool and on Ray.

Backends:

- ``local`` with ``workers=1``: in this process, one task after the other (no pool).
- ``local`` with ``workers=N``: this process and N - 1 processes started with
  ``spawn`` (a PyBullet client does not survive ``fork``), each with one BLAS/OpenMP
  thread, taking tasks from one queue.
- ``ray``: tasks of one CPU each on the cluster at ``address`` (``"auto"``: the one
  ``ray start --head`` started on this machine), or on a local Ray of ``workers`` CPUs
  when no address is given. Ray is imported only then (the ``[ray]`` extra).

A task that raises is reported on stderr with its index and seed and run once more
(with fresh per-worker resources, see ``worker_cache``); if it fails again the whole
call raises ``TaskError`` and returns nothing, so no partial result can be written as
if it were complete. This module imports nothing heavy (no numpy at import time).
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from typing import Any, TypeVar

__all__ = [
    "BACKENDS",
    "TaskError",
    "run_tasks",
    "add_backend_args",
    "backend_options",
    "chunks",
    "spawn_seeds",
    "task_seed",
    "worker_cache",
]

BACKENDS: tuple[str, ...] = ("local", "ray")
RAY_MISSING = "the ray backend needs Ray: pip install 'vsgym[ray]'"
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

T = TypeVar("T")
R = TypeVar("R")


class TaskError(RuntimeError):
    """A task failed twice (first try and its one retry); nothing was returned.

    Attributes:
        index: the task's position in the list.
        seed: its seed (None if it has none).
    """

    def __init__(self, message: str, index: int, seed: Any) -> None:
        super().__init__(message)
        self.index = index
        self.seed = seed


def task_seed(task: Any) -> Any:
    """The seed a task carries: its ``.seed`` attribute or its ``"seed"`` key, else None."""
    if isinstance(task, Mapping):
        return task.get("seed")
    return getattr(task, "seed", None)


def _describe(index: int, task: Any) -> str:
    """``task 3 (seed 12, runs 300-399)``: what a failure report names."""
    label = task.get("label") if isinstance(task, Mapping) else getattr(task, "label", None)
    seed = task_seed(task)
    parts = ([] if seed is None else [f"seed {seed}"]) + ([str(label)] if label else [])
    return f"task {index}" + (f" ({', '.join(parts)})" if parts else "")


def chunks(n: int, size: int) -> list[range]:
    """``range(n)`` cut into consecutive ranges of ``size`` (the last one may be shorter).

    The cut depends on ``n`` and ``size`` only, never on the number of workers, so that
    batched computations see the same batches on every backend.
    """
    for name, value in (("n", n), ("size", size)):
        if not isinstance(value, int) or isinstance(value, bool):
            raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if n < 0 or size <= 0:
        raise ValueError(f"chunks needs n >= 0 and size > 0, got n={n}, size={size}")
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


def spawn_seeds(seed: int, n: int, key: Sequence[int] = ()) -> list[int]:
    """``n`` independent integer seeds derived from ``seed`` (numpy ``SeedSequence``).

    Seed ``k`` is the first 32-bit word of ``SeedSequence(seed, spawn_key=(*key, k))``:
    a task's seed depends on (``seed``, ``key``, its index) only, so it is the same on
    every backend, and ``numpy.random.default_rng(task.seed)`` reproduces a failed task.
    """
    import numpy as np

    return [
        int(np.random.SeedSequence(seed, spawn_key=(*key, k)).generate_state(1)[0])
        for k in range(n)
    ]


# objects a worker process makes once and reuses across its tasks (e.g. one env)
_CACHE: dict[Hashable, Any] = {}


def worker_cache(key: Hashable, factory: Callable[[], T]) -> T:
    """The object stored under ``key`` in this worker process, made by ``factory`` once.

    Tasks use it for expensive resources they can share (a PyBullet env per worker):
    the tasks a worker runs reuse it. A task that raises drops the worker's cache (its
    retry starts from fresh objects); in-process runs close what they cached at the end
    of ``run_tasks``, pool and Ray workers when they exit.
    """
    try:
        return _CACHE[key]
    except KeyError:
        obj = _CACHE[key] = factory()
        return obj


def _drop_cache(keep: Iterable[Hashable] = ()) -> None:
    keep = set(keep)
    for key in [k for k in _CACHE if k not in keep]:
        obj = _CACHE.pop(key)
        close = getattr(obj, "close", None)
        if callable(close):
            try:
                close()
            except Exception:  # noqa: BLE001  (a broken resource must not hide the result)
                pass


def _call(fn: Callable[[Any], Any], task: Any) -> Any:
    """Run one task; on failure drop this worker's cached resources, then re-raise."""
    try:
        return fn(task)
    except BaseException:
        _drop_cache()
        raise


class _Progress:
    """A tqdm bar when tqdm is installed, else one stderr line per finished task."""

    def __init__(self, total: int, desc: str | None, enabled: bool) -> None:
        self.bar = None
        self.enabled = enabled
        self.total, self.done, self.desc = total, 0, desc or "tasks"
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                return
            self.bar = tqdm(total=total, desc=self.desc, unit="task", file=sys.stderr)

    def update(self) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
        elif self.enabled:
            print(f"  {self.desc}: {self.done}/{self.total} tasks", file=sys.stderr, flush=True)

    def write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _failed(bar: _Progress, index: int, task: Any, exc: BaseException, attempt: int) -> None:
    """Report a failure; after the retry, raise ``TaskError``."""
    what = _describe(index, task)
    detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    if attempt == 0:
        bar.write(f"{what} failed: {detail}; retrying it once")
        return
    raise TaskError(
        f"{what} failed twice, nothing was returned (rerun it alone with that seed): {detail}",
        index,
        task_seed(task),
    ) from exc


def _check_options(backend: str, workers: int, address: str | None) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if address is not None and backend != "ray":
        raise ValueError(f"address {address!r} needs backend 'ray', got backend {backend!r}")


def run_tasks(
    fn: Callable[[Any], R],
    tasks: Iterable[Any],
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    desc: str | None = None,
    progress: bool = True,
) -> list[R]:
    """``[fn(task) for task in tasks]``, in task order, on the chosen backend.

    Args:
        fn: a top-level (picklable, importable) function of one task.
        tasks: picklable task objects, each carrying its seed (``.seed`` or ``"seed"``)
            and optionally a ``label`` used in the failure reports.
        backend: ``"local"`` (in-process when ``workers`` is 1, else this process and
            ``workers - 1`` spawned ones) or ``"ray"``.
        workers: processes of the local pool (this one included), or CPUs of a local
            Ray (ignored with an ``address``: the cluster's CPUs decide).
        address: a running Ray cluster (``"auto"``, ``"HOST:PORT"``, ``"ray://..."``);
            default a local Ray of ``workers`` CPUs. An already initialised Ray is used
            as it is.
        desc: the progress bar's label.
        progress: show a progress bar (stderr) that advances as tasks finish.

    Returns:
        The results, ``results[i] = fn(tasks[i])``.

    Raises:
        ValueError: an unknown backend, a non-positive ``workers``, an address without Ray.
        ImportError: backend ``"ray"`` without Ray installed.
        TaskError: a task failed on its first try and on its retry.
    """
    _check_options(backend, workers, address)
    if not callable(fn):
        raise TypeError(f"fn must be callable, got {type(fn).__name__}")
    tasks = list(tasks)
    if not tasks:
        return []
    if backend == "ray" or workers > 1:
        _check_picklable(fn)
    if backend == "ray":
        ray = _import_ray()  # before the bar: a missing Ray fails at once
        bar = _Progress(len(tasks), desc, progress)
        try:
            return _run_ray(ray, fn, tasks, workers, address, bar)
        finally:
            bar.close()
    bar = _Progress(len(tasks), desc, progress)
    try:
        if workers == 1:
            return _run_inline(fn, tasks, bar)
        return _run_pool(fn, tasks, min(workers, len(tasks)), bar)
    finally:
        bar.close()


def _check_picklable(fn: Callable[[Any], Any]) -> None:
    """Workers import ``fn`` by name: refuse a lambda or a nested function at once."""
    import pickle

    try:
        pickle.dumps(fn)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        raise TypeError(
            f"fn must be a top-level function of an importable module to run in workers, "
            f"got {getattr(fn, '__qualname__', fn)!r}"
        ) from exc


def _run_inline(fn: Callable[[Any], R], tasks: list[Any], bar: _Progress) -> list[R]:
    before = set(_CACHE)
    results: list[Any] = []
    try:
        for i, task in enumerate(tasks):
            for attempt in (0, 1):
                try:
                    results.append(_call(fn, task))
                    break
                except Exception as exc:  # noqa: BLE001  (reported with its seed, retried)
                    _failed(bar, i, task, exc, attempt)
            bar.update()
    finally:
        _drop_cache(keep=before)  # what this call cached in this process goes with it
    return results


def _run_pool(fn: Callable[[Any], R], tasks: list[Any], workers: int, bar: _Progress) -> list[R]:
    """N workers: this process and N - 1 spawned ones, all fed from one queue of tasks.

    This process works too: its imports are done and it has no start-up to pay, so a
    pool of N starts N - 1 processes. A feeder thread hands a child its next task the
    moment it returns one (no task waits in a child's queue, so the run ends within one
    task on every worker); this process takes the next task whenever it is free.
    """
    import multiprocessing
    import queue
    import threading
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    children = workers - 1
    # one thread per child process: N workers on N cores, no oversubscription. The
    # children read the environment when they start, so it stays set while the pool lives.
    saved = {name: os.environ.get(name) for name in _THREAD_VARS}
    for name in _THREAD_VARS:
        os.environ.setdefault(name, "1")
    results: list[Any] = [None] * len(tasks)
    attempts = [0] * len(tasks)
    todo = deque(range(len(tasks)))
    state = {"remaining": len(tasks), "in_children": 0, "error": None}
    lock = threading.Lock()
    progressed = threading.Event()
    returned: queue.SimpleQueue = queue.SimpleQueue()
    context = multiprocessing.get_context("spawn")
    pools = [ProcessPoolExecutor(children, mp_context=context)]
    before = set(_CACHE)

    def done(i: int, result: Any) -> None:
        with lock:
            results[i] = result
            state["remaining"] -= 1
            bar.update()
        progressed.set()

    def failed(i: int, exc: BaseException) -> None:
        with lock:
            attempt = attempts[i]
            attempts[i] += 1
            _failed(bar, i, tasks[i], exc, attempt)  # raises after the retry
            todo.appendleft(i)
        progressed.set()

    def feed() -> None:
        """Give every idle child a task."""
        while True:
            with lock:
                if not todo or state["in_children"] >= children or state["error"]:
                    return
                i = todo.popleft()
                state["in_children"] += 1
            try:
                future = pools[-1].submit(_call, fn, tasks[i])
            except BrokenProcessPool:  # a child died (segfault, OOM): go on with a new pool
                pools[-1].shutdown(wait=False, cancel_futures=True)
                pools.append(ProcessPoolExecutor(children, mp_context=context))
                future = pools[-1].submit(_call, fn, tasks[i])
            future.add_done_callback(lambda f, i=i: returned.put((i, f)))

    def feeder() -> None:
        while True:
            item = returned.get()
            if item is None:
                return
            i, future = item
            with lock:
                state["in_children"] -= 1
            try:
                try:
                    result = future.result()
                except Exception as exc:  # noqa: BLE001  (reported with its seed, retried)
                    failed(i, exc)
                else:
                    done(i, result)
                feed()
            except BaseException as exc:  # noqa: BLE001  (handed to the main thread)
                with lock:
                    state["error"] = exc
                progressed.set()

    thread = threading.Thread(target=feeder, name="vsgym-pool-feeder", daemon=True)
    thread.start()
    try:
        feed()
        while True:
            with lock:
                if state["error"] is not None:
                    raise state["error"]
                if state["remaining"] == 0:
                    break
                i = todo.popleft() if todo else None
                progressed.clear()
            if i is None:  # everything is running in the children: wait for one
                progressed.wait(timeout=1.0)
                continue
            try:
                result = _call(fn, tasks[i])  # this process's own task
            except Exception as exc:  # noqa: BLE001  (reported with its seed, retried)
                failed(i, exc)
            else:
                done(i, result)
    except BaseException:
        # a task failed twice or Ctrl-C: the other results are not wanted, stop the children
        with lock:
            state["error"] = state["error"] or RuntimeError("stopped")
        for pool in pools:
            for process in list((getattr(pool, "_processes", None) or {}).values()):
                process.terminate()
        raise
    finally:
        for pool in pools:
            pool.shutdown(wait=True, cancel_futures=True)
        returned.put(None)
        thread.join()
        _drop_cache(keep=before)  # what this process cached goes with the call
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    return results


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError(RAY_MISSING) from exc
    return ray


def _run_ray(
    ray, fn: Callable[[Any], R], tasks: list[Any], workers: int, address: str | None, bar
) -> list[R]:
    import logging

    started = False
    if not ray.is_initialized():
        if address is not None:
            ray.init(address=address, logging_level=logging.WARNING)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING)
        started = True
    try:
        # our own single retry for errors and crashed workers alike, as on the local pool
        remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        fn_ref = ray.put(fn)
        results: list[Any] = [None] * len(tasks)
        pending = {remote.remote(fn_ref, task): (i, 0) for i, task in enumerate(tasks)}
        try:
            while pending:
                finished, _ = ray.wait(list(pending), num_returns=1)
                for ref in finished:
                    i, attempt = pending.pop(ref)
                    try:
                        results[i] = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001  (reported with its seed, retried)
                        cause = getattr(exc, "cause", None)
                        _failed(bar, i, tasks[i], cause if cause is not None else exc, attempt)
                        pending[remote.remote(fn_ref, tasks[i])] = (i, 1)
                        continue
                    bar.update()
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
        return results
    finally:
        if started:
            ray.shutdown()


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def add_backend_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--backend {local,ray}``, ``--workers N`` and ``--address ADDR`` to ``parser``.

    Read them back with ``backend_options(args)``.
    """
    group = parser.add_argument_group(
        "parallel execution",
        "results do not depend on these: the work is split into the same tasks, with the "
        "same seeds, on every backend and worker count",
    )
    group.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: a process pool of --workers (in-process for 1); ray: a Ray cluster "
        "(pip install 'vsgym[ray]')",
    )
    group.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        help="processes of the local pool, or CPUs of a local Ray (default 1)",
    )
    group.add_argument(
        "--address",
        default=None,
        help="with --backend ray: the running cluster ('auto' after `ray start --head`, "
        "or HOST:PORT); default a local Ray of --workers CPUs",
    )
    return parser


def backend_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``backend``, ``workers`` and ``address`` keyword arguments of parsed ``args``."""
    _check_options(args.backend, args.workers, args.address)
    return {"backend": args.backend, "workers": args.workers, "address": args.address}
