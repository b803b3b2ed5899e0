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

Failures. A task that raises, runs past the per-task ``timeout`` or loses its worker
(a crash, a signal, a Ray node removed) is reported on stderr with its index and seed
and run once more (with fresh per-worker resources, see ``worker_cache``); if it fails
again the whole call raises ``TaskError`` and returns nothing, so no partial result can
be written as if it were complete. Pool workers die with this process (Linux
``PR_SET_DEATHSIG``, and a parent-pid watch thread elsewhere); on Ctrl-C or SIGTERM (see
``Interrupted``) every worker is killed before the exception goes on.

Resume. With a ``cache_dir``, every finished task's result is stored there as
``seed<seed>-<hash>.npz`` (the hash of the function's name and the pickled task: the
task's whole configuration, or its ``resume_key``), atomically, as data that loading
cannot run code from (``vsgym.taskstore``: JSON and arrays, no pickle); with ``resume`` the
tasks whose file exists are not run again, so a run killed at any point and resumed
returns exactly the results of an uninterrupted one. ``task_settings`` sets the
timeout, cache folder and resume flag of every ``run_tasks`` call inside it (the CLI
sets them from ``--task-timeout`` and ``--resume``). This module imports nothing heavy
(no numpy at import time).

(Over 500 lines: the in-process, pool and Ray backends share the task store, the retry,
the timeouts and the signal handling, which split across files would reach into each
other's state.)
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import os
import pickle
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "BACKENDS",
    "DEFAULT_TASK_TIMEOUT",
    "Interrupted",
    "TaskError",
    "TaskTimeout",
    "WorkerLost",
    "run_tasks",
    "task_settings",
    "add_backend_args",
    "backend_options",
    "chunks",
    "spawn_seeds",
    "task_seed",
    "worker_cache",
]

BACKENDS: tuple[str, ...] = ("local", "ray")
DEFAULT_TASK_TIMEOUT = 3600.0
"""Seconds one task may run (a study chunk or a few episodes take seconds to minutes)."""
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


class TaskTimeout(RuntimeError):
    """A task ran past the per-task timeout (its worker was stopped)."""


class WorkerLost(RuntimeError):
    """The worker process running a task died (killed, crashed, its Ray node removed)."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM: the run stops, its workers are killed.

    Attributes:
        signum: the signal; the CLI exits with ``128 + signum`` (130, 143).
    """

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


@dataclasses.dataclass
class _Settings:
    timeout: float | None = DEFAULT_TASK_TIMEOUT
    cache_dir: Path | None = None
    resume: bool = False


_SETTINGS: list[_Settings] = [_Settings()]
_UNSET: Any = object()


@contextlib.contextmanager
def task_settings(
    *,
    timeout: float | None = _UNSET,
    cache_dir: str | os.PathLike | None = _UNSET,
    resume: bool = _UNSET,
) -> Iterator[None]:
    """Defaults of ``timeout``, ``cache_dir`` and ``resume`` for ``run_tasks`` inside.

    Commands call library functions (``convergence_study``, ``evaluate_policy``) that
    call ``run_tasks``; this sets how their tasks run without threading three more
    arguments through every function. Arguments given to ``run_tasks`` win.
    """
    current = dataclasses.replace(_SETTINGS[-1])
    if timeout is not _UNSET:
        current.timeout = _check_timeout(timeout)
    if cache_dir is not _UNSET:
        current.cache_dir = None if cache_dir is None else Path(cache_dir)
    if resume is not _UNSET:
        current.resume = bool(resume)
    _SETTINGS.append(current)
    try:
        yield
    finally:
        _SETTINGS.pop()


def _check_timeout(timeout: Any) -> float | None:
    if timeout is None:
        return None
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
        raise ValueError(f"timeout must be a number of seconds > 0 or None, got {timeout!r}")
    return float(timeout)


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

    def skip(self, n: int) -> None:
        """Count ``n`` tasks done before this run (resumed)."""
        self.done += n
        if self.bar is not None:
            self.bar.update(n)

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
    detail = _exception_text(exc)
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


def _task_file(cache_dir: Path, fn: Callable[[Any], Any], task: Any) -> Path:
    """``seed<seed>-<hash>.npz``: the hash covers the function and the whole task.

    A task with a ``resume_key`` attribute is hashed by it instead (what decides its
    result, without e.g. the command line that changes when the run is resumed).
    """
    try:
        data = pickle.dumps(getattr(task, "resume_key", task), protocol=4)
    except Exception as exc:  # noqa: BLE001  (any pickling failure means the same)
        raise TypeError(f"tasks must be picklable to be stored for resume: {exc}") from exc
    name = f"{getattr(fn, '__module__', '')}.{getattr(fn, '__qualname__', repr(fn))}"
    digest = hashlib.sha256(name.encode() + b"\0" + data).hexdigest()[:24]
    seed = task_seed(task)
    return cache_dir / (f"{digest}.npz" if seed is None else f"seed{seed}-{digest}.npz")


def _store(path: Path, result: Any, bar: _Progress) -> None:
    """Store a task's result as data (``vsgym.taskstore``); one that is not data is not."""
    from vsgym.io import atomic_write
    from vsgym.taskstore import Unstorable, dump_result

    try:
        atomic_write(path, lambda tmp: dump_result(result, tmp))
    except Unstorable as exc:
        bar.write(f"the result of {path.name} holds {exc}: not stored, resume runs it again")


def _load(path: Path, bar: _Progress) -> tuple[bool, Any]:
    """A stored result (data only: no pickle is loaded), or (False, None) to run it again."""
    from vsgym.taskstore import load_result

    try:
        return True, load_result(path)
    except Exception as exc:  # noqa: BLE001  (an unreadable file is simply redone)
        bar.write(f"stored result {path} unreadable ({exc}); running its task again")
        return False, None


def run_tasks(
    fn: Callable[[Any], R],
    tasks: Iterable[Any],
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    desc: str | None = None,
    progress: bool = True,
    timeout: float | None = _UNSET,
    cache_dir: str | os.PathLike | None = _UNSET,
    resume: bool = _UNSET,
    batch: Callable[[list[Any]], list[R]] | None = None,
    batch_key: Callable[[Any], Hashable] | None = None,
) -> list[R]:
    """``[fn(task) for task in tasks]``, in task order, on the chosen backend.

    Args:
        fn: a top-level (picklable, importable) function of one task.
        tasks: picklable task objects, each carrying its seed (``.seed`` or ``"seed"``)
            and optionally a ``label`` used in the failure reports.
        backend: ``"local"`` (in-process when ``workers`` is 1, else this process and
            ``workers - 1`` spawned ones) or ``"ray"``.
        workers: processes of the local pool (this one included), or CPUs of a local
            Ray (ignored with an
            ``address``: the cluster's CPUs decide).
        address: a running Ray cluster (``"auto"``, ``"HOST:PORT"``, ``"ray://..."``);
            default a local Ray of ``workers`` CPUs. An already initialised Ray is used
            as it is.
        desc: the progress bar's label.
        progress: show a progress bar (stderr) that advances as tasks finish.
        timeout: seconds one task may run before it counts as failed (its worker is
            killed; in-process, a SIGALRM interrupts it); None: no limit. Default: the
            enclosing ``task_settings``, else ``DEFAULT_TASK_TIMEOUT``.
        cache_dir: a folder where each finished task's result is stored (default: the
            enclosing ``task_settings``'s, else none).
        resume: take the results already stored in ``cache_dir`` instead of running
            their tasks again.
        batch: in one process, run the pending tasks of one ``batch_key`` (default: all
            of them) at once: ``batch(ts)`` must equal ``[fn(t) for t in ts]``. Each
            result is stored as ``fn``'s would be, so that any backend resumes it; a batch
            that fails is run again task by task with ``fn``.
        batch_key: which tasks ``batch`` may run together.

    Returns:
        The results, ``results[i] = fn(tasks[i])``.

    Raises:
        ValueError: an unknown backend, a non-positive ``workers`` or ``timeout``, an
            address without Ray, ``resume`` without ``cache_dir``.
        ImportError: backend ``"ray"`` without Ray installed.
        TaskError: a task failed on its first try and on its retry.
        Interrupted: Ctrl-C or SIGTERM (every worker is stopped first).
    """
    settings = _SETTINGS[-1]
    timeout = settings.timeout if timeout is _UNSET else _check_timeout(timeout)
    cache_dir = settings.cache_dir if cache_dir is _UNSET else cache_dir
    resume = settings.resume if resume is _UNSET else bool(resume)
    _check_options(backend, workers, address)
    if not callable(fn):
        raise TypeError(f"fn must be callable, got {type(fn).__name__}")
    if resume and cache_dir is None:
        raise ValueError("resume needs a cache_dir where the finished tasks were stored")
    tasks = list(tasks)
    if not tasks:
        return []
    if backend == "ray" or workers > 1:
        _check_picklable(fn)
    ray = _import_ray() if backend == "ray" else None  # before the bar: fails at once
    results: list[Any] = [None] * len(tasks)
    files = None if cache_dir is None else [_task_file(Path(cache_dir), fn, t) for t in tasks]
    bar = _Progress(len(tasks), desc, progress)
    try:
        todo = []
        for i in range(len(tasks)):
            if resume and files[i].is_file():
                found, results[i] = _load(files[i], bar)
                if found:
                    continue
            todo.append(i)
        if files is not None and len(todo) < len(tasks):
            bar.write(f"resume: {len(tasks) - len(todo)} of {len(tasks)} tasks already done")
            bar.skip(len(tasks) - len(todo))

        def done(i: int, result: Any) -> None:
            if files is not None:
                _store(files[i], result, bar)
            results[i] = result
            bar.update()

        if not todo:
            pass
        elif ray is not None:
            _run_ray(ray, fn, tasks, todo, done, workers, address, timeout, bar)
        elif min(workers, len(todo)) == 1:
            _run_inline(fn, tasks, todo, done, timeout, bar, batch, batch_key)
        else:
            _run_pool(fn, tasks, todo, done, min(workers, len(todo)), timeout, bar)
    finally:
        bar.close()
    return results


def _check_picklable(fn: Callable[[Any], Any]) -> None:
    """Workers import ``fn`` by name: refuse a lambda or a nested function at once."""
    try:
        pickle.dumps(fn)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        raise TypeError(
            f"fn must be a top-level function of an importable module to run in workers, "
            f"got {getattr(fn, '__qualname__', fn)!r}"
        ) from exc


@contextlib.contextmanager
def _alarm(timeout: float | None) -> Iterator[None]:
    """Raise ``TaskTimeout`` in this (main) thread after ``timeout`` seconds."""
    usable = (
        timeout is not None
        and hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
    )
    if not usable:
        yield
        return

    def expire(signum, frame):
        raise TaskTimeout(f"it ran past the task timeout of {timeout:g} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _exception_text(exc: BaseException) -> str:
    """``RuntimeError: boom``: an exception's type and message, on one line."""
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


def _run_batches(batch, key, tasks: list, todo: list[int], done, timeout, bar) -> list[int]:
    """Run ``todo``'s tasks in batches of one key; returns those of the failed batches."""
    groups: dict[Any, list[int]] = {}
    for i in todo:
        groups.setdefault(None if key is None else key(tasks[i]), []).append(i)
    left = []
    for group in groups.values():
        limit = None if timeout is None else timeout * len(group)
        try:
            with _alarm(limit):
                results = _call(batch, [tasks[i] for i in group])
            if len(results) != len(group):
                raise ValueError(f"batch returned {len(results)} results for {len(group)}")
        except Exception as exc:  # noqa: BLE001  (its tasks run again one by one)
            detail = _exception_text(exc)
            bar.write(f"a batch of {len(group)} tasks failed: {detail}; running them one by one")
            left += group
            continue
        for i, result in zip(group, results):
            done(i, result)
    return sorted(left)


def _run_inline(
    fn, tasks: list, todo: list[int], done, timeout, bar: _Progress, batch=None, batch_key=None
) -> None:
    before = set(_CACHE)
    try:
        if batch is not None:  # the batches first; the tasks of a failed one after, alone
            todo = _run_batches(batch, batch_key, tasks, todo, done, timeout, bar)
        for i in todo:
            for attempt in (0, 1):
                try:
                    with _alarm(timeout):
                        result = _call(fn, tasks[i])
                except Exception as exc:  # noqa: BLE001  (reported with its seed, retried)
                    _failed(bar, i, tasks[i], exc, attempt)
                else:
                    done(i, result)
                    break
    finally:
        _drop_cache(keep=before)  # what this call cached in this process goes with it


def _die_with_parent(parent_pid: int) -> None:
    """Make this worker die when the process that started it dies (even by kill -9)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass

    def watch() -> None:  # elsewhere (and belt and braces): poll the parent's pid
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=watch, name="vsgym-parent-watch", daemon=True).start()


def _worker_main(conn, parent_pid: int) -> None:
    """A pool worker: run the tasks it is sent until it gets None or its pipe closes."""
    _die_with_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the parent stops the workers itself
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                return
            except Exception as exc:  # noqa: BLE001  (a task this process cannot unpickle)
                conn.send(("error", exc))
                continue
            if message is None:
                return
            fn, task = message
            try:
                reply = ("ok", _call(fn, task))
            except BaseException as exc:  # noqa: BLE001  (sent back, reported with its seed)
                reply = ("error", exc)
            try:
                conn.send(reply)
            except Exception as exc:  # noqa: BLE001  (an unpicklable result or exception)
                detail = _exception_text(exc)
                conn.send(("error", RuntimeError(f"its result could not be sent back: {detail}")))
    finally:
        _drop_cache()


class _Worker:
    """One pool process, its end of the pipe and the task it runs."""

    def __init__(self, context) -> None:
        self.conn, child = context.Pipe()
        # not daemonic, so that a task may start processes itself (a SubprocVecEnv);
        # it still dies with this process (_die_with_parent)
        self.process = context.Process(
            target=_worker_main, args=(child, os.getpid()), name="vsgym-worker", daemon=False
        )
        self.process.start()
        child.close()
        self.index: int | None = None
        self.deadline: float | None = None

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(timeout=5)
        self.conn.close()


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _run_pool(fn, tasks: list, todo: list[int], done, workers: int, timeout, bar) -> None:
    """N workers: this process and N - 1 spawned ones, all fed from one queue of tasks.

    This process works too: its imports are done and it has no start-up to pay, so a
    pool of N starts N - 1 processes. A monitor thread hands a child its next task the
    moment it returns one (no task waits in a child's queue, so the run ends within one
    task on every worker), kills and replaces a child that dies or runs past ``timeout``
    (its task counts as failed); this thread takes the next task whenever it is free
    (``timeout`` is a SIGALRM here).
    """
    import multiprocessing
    from collections import deque
    from multiprocessing.connection import wait

    context = multiprocessing.get_context("spawn")
    # one thread per child process: N workers on N cores, no oversubscription. The
    # children read the environment when they start, so it stays set while the pool lives.
    saved = {name: os.environ.get(name) for name in _THREAD_VARS}
    for name in _THREAD_VARS:
        os.environ.setdefault(name, "1")
    queue = deque(todo)
    attempts = dict.fromkeys(todo, 0)
    state: dict[str, Any] = {"remaining": len(todo), "error": None, "stop": False}
    lock = threading.Lock()
    progressed = threading.Event()
    wake_r, wake_w = os.pipe()  # wakes the monitor when this thread stops it
    pool: list[_Worker] = []
    before = set(_CACHE)

    def finished(i: int, result: Any) -> None:
        with lock:
            state["remaining"] -= 1
            done(i, result)
        progressed.set()

    def failed(i: int, exc: BaseException) -> None:
        with lock:
            attempt, attempts[i] = attempts[i], attempts[i] + 1
            _failed(bar, i, tasks[i], exc, attempt)  # raises after the retry
            queue.appendleft(i)
        progressed.set()

    def monitor() -> None:
        idle_deaths = 0  # children that died without a task: the environment is broken
        while not state["stop"]:
            for w in pool:
                with lock:
                    if w.index is not None or not queue or state["error"] is not None:
                        continue
                    w.index = queue.popleft()
                w.deadline = None if timeout is None else time.monotonic() + timeout
                try:
                    w.conn.send((fn, tasks[w.index]))
                except (BrokenPipeError, EOFError, OSError):
                    pass  # it died: found below through its sentinel
            busy = [w for w in pool if w.index is not None]
            deadlines = [w.deadline for w in busy if w.deadline is not None]
            wait_s = 1.0 if not deadlines else max(0.0, min(deadlines) - time.monotonic())
            watched = [w.conn for w in busy] + [w.process.sentinel for w in pool] + [wake_r]
            ready = set(wait(watched, min(wait_s, 1.0)))
            if state["stop"]:
                return
            now = time.monotonic()
            for k, w in enumerate(pool):
                i = w.index
                if i is not None and w.conn in ready:
                    try:
                        reply = w.conn.recv()
                    except (EOFError, OSError):
                        reply = None  # its process is gone: below
                    except Exception as exc:  # noqa: BLE001  (a result that cannot be read)
                        reply = ("error", RuntimeError(f"its result could not be read: {exc}"))
                    if reply is not None:
                        w.index = None
                        if reply[0] == "ok":
                            finished(i, reply[1])
                        else:
                            failed(i, reply[1])
                        continue
                if not w.process.is_alive():
                    code = w.process.exitcode
                    w.kill()
                    if i is None:
                        idle_deaths += 1
                        if idle_deaths > len(pool):
                            raise RuntimeError(
                                f"pool workers keep dying before any task "
                                f"({_exit_reason(code)}); see their messages above"
                            )
                    pool[k] = _Worker(context)
                    if i is not None:
                        failed(i, WorkerLost(f"its worker process died ({_exit_reason(code)})"))
                elif i is not None and w.deadline is not None and now >= w.deadline:
                    pid = w.process.pid
                    w.kill()
                    pool[k] = _Worker(context)
                    message = f"it ran past the task timeout of {timeout:g} s (worker {pid} killed)"
                    failed(i, TaskTimeout(message))

    def guarded_monitor() -> None:
        try:
            monitor()
        except BaseException as exc:  # noqa: BLE001  (handed to the main thread)
            with lock:
                state["error"] = exc
            progressed.set()

    thread = threading.Thread(target=guarded_monitor, name="vsgym-pool-monitor", daemon=True)
    try:
        # the children start here, in this thread (their parent-death signal follows it)
        pool.extend(_Worker(context) for _ in range(workers - 1))
        thread.start()
        while True:
            with lock:
                if state["error"] is not None:
                    raise state["error"]
                if state["remaining"] == 0:
                    break
                i = queue.popleft() if queue else None
                progressed.clear()
            if i is None:  # everything is running in the children: wait for one
                progressed.wait(timeout=1.0)
                continue
            try:
                with _alarm(timeout):
                    result = _call(fn, tasks[i])  # this process's own task
            except Exception as exc:  # noqa: BLE001  (reported with its seed, retried)
                failed(i, exc)
            else:
                finished(i, result)
    except BaseException:
        # a task failed twice, Ctrl-C or SIGTERM: the other results are not wanted
        state["stop"] = True  # first, so that the monitor replaces none of them
        state["abort"] = True
        for w in list(pool):
            if w.process.is_alive():
                w.process.kill()
        raise
    finally:
        state["stop"] = True
        os.write(wake_w, b"x")
        if thread.ident is not None:  # started
            thread.join()
        os.close(wake_r)
        os.close(wake_w)
        for w in pool:
            if state.get("abort"):  # a child the monitor started meanwhile: no waiting
                w.kill()
                continue
            with contextlib.suppress(OSError, ValueError):
                w.conn.send(None)
        for w in pool:
            w.process.join(timeout=10)
            w.kill()
        _drop_cache(keep=before)  # what this process cached goes with the call
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError(RAY_MISSING) from exc
    return ray


def _run_ray(ray, fn, tasks: list, todo: list[int], done, workers, address, timeout, bar) -> None:
    """Ray tasks of one CPU, at most as many in flight as the cluster has CPUs.

    Keeping the others here (not queued in Ray) makes a task's deadline count from its
    start. A task whose worker or node died comes back as an error and is run again on
    the nodes that are left (our one retry, as on the local pool).
    """
    import logging
    from collections import deque

    started = False
    if not ray.is_initialized():
        if address is not None:
            ray.init(address=address, logging_level=logging.WARNING)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING)
        started = True
    pending: dict[Any, tuple[int, float | None]] = {}
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        fn_ref = ray.put(fn)
        queue = deque(todo)
        attempts = dict.fromkeys(todo, 0)

        def failed(i: int, exc: BaseException) -> None:
            attempt, attempts[i] = attempts[i], attempts[i] + 1
            _failed(bar, i, tasks[i], exc, attempt)
            queue.appendleft(i)

        while queue or pending:
            slots = max(1, int(ray.cluster_resources().get("CPU", workers)))
            while queue and len(pending) < slots:
                i = queue.popleft()
                deadline = None if timeout is None else time.monotonic() + timeout
                pending[remote.remote(fn_ref, tasks[i])] = (i, deadline)
            deadlines = [d for _, d in pending.values() if d is not None]
            wait_s = 1.0 if not deadlines else min(1.0, max(0.0, min(deadlines) - time.monotonic()))
            finished, _ = ray.wait(list(pending), num_returns=1, timeout=wait_s)
            for ref in finished:
                i, _ = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # noqa: BLE001  (reported with its seed, retried)
                    cause = getattr(exc, "cause", None)
                    failed(i, cause if isinstance(cause, BaseException) else exc)
                    continue
                done(i, result)
            now = time.monotonic()
            for ref, (i, deadline) in list(pending.items()):
                if deadline is not None and now >= deadline:
                    del pending[ref]
                    ray.cancel(ref, force=True)
                    failed(i, TaskTimeout(f"it ran past the task timeout of {timeout:g} s"))
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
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


def _timeout(text: str) -> float | None:
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be seconds > 0 or 'none', got {text!r}")
    return value


def add_backend_args(
    parser: argparse.ArgumentParser, *, task_timeout: float | None = DEFAULT_TASK_TIMEOUT
) -> argparse.ArgumentParser:
    """Add ``--backend``, ``--workers``, ``--address``, ``--task-timeout``, ``--resume``.

    Read the first three back with ``backend_options(args)``; the CLI applies the last
    two to every ``run_tasks`` call of the command (``task_settings``).

    Args:
        parser: the sub-command's parser.
        task_timeout: the default of ``--task-timeout`` (seconds, None for no limit).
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
    group.add_argument(
        "--task-timeout",
        type=_timeout,
        default=task_timeout,
        metavar="SECONDS",
        help="a task running longer is stopped, reported and retried once ('none': no "
        f"limit; default {task_timeout if task_timeout is None else f'{task_timeout:g}'})",
    )
    group.add_argument(
        "--resume",
        action="store_true",
        help="skip the tasks that an interrupted run of the same command finished (their "
        "results are stored beside the outputs until the run completes)",
    )
    return parser


def backend_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``backend``, ``workers`` and ``address`` keyword arguments of parsed ``args``."""
    _check_options(args.backend, args.workers, args.address)
    return {"backend": args.backend, "workers": args.workers, "address": args.address}
