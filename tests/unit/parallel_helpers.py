"""Task functions for tests/unit/test_parallel.py, importable by spawned pool workers."""

import os
import time
from pathlib import Path

from vsgym.parallel import worker_cache


def square(task):
    # later tasks finish first: results must still come back in task order
    time.sleep(0.02 * (task["n"] - task["i"]))
    return task["i"] ** 2 + task["seed"]


def fail_once(task):
    """Raise on the first call of a task (a marker file remembers it), then succeed."""
    marker = Path(task["dir"]) / f"tried-{task['i']}"
    if task["i"] in task["fail"] and not marker.exists():
        marker.write_text("x")
        raise RuntimeError(f"boom in task {task['i']}")
    return task["i"]


def always_fail(task):
    if task["i"] == task["bad"]:
        raise ValueError(f"bad task {task['i']}")
    return task["i"]


class Resource:
    closed = 0

    def __init__(self):
        self.pid = os.getpid()

    def close(self):
        Resource.closed += 1


def cached_pid(task):
    return worker_cache(("test-resource",), Resource).pid
