"""vsgym.parallel: order, retries, seeds in reports, progress, missing Ray, same results
on every backend (the convergence and robustness studies through the CLI), the task
store and resume, the timeout and resume arguments. Faults (kill -9, SIGSTOP, SIGTERM,
a Ray node removed) are injected in tests/test_failures.py."""

import argparse
import builtins
import json
import sys
from pathlib import Path

import pytest

from vsgym import parallel
from vsgym.cli import main
from vsgym.parallel import (
    TaskError,
    add_backend_args,
    backend_options,
    chunks,
    run_tasks,
    spawn_seeds,
)

HERE = Path(__file__).resolve().parent


@pytest.fixture
def helpers(monkeypatch):
    # spawned workers get this sys.path, so they import the helpers too
    monkeypatch.syspath_prepend(str(HERE))
    import parallel_helpers

    return parallel_helpers


def tasks(n, **extra):
    return [{"i": i, "n": n, "seed": 10 + i, **extra} for i in range(n)]


@pytest.mark.parametrize("workers", [1, 2])
def test_results_in_task_order(helpers, workers):
    out = run_tasks(helpers.square, tasks(6), workers=workers, progress=False)
    assert out == [i * i + 10 + i for i in range(6)]
    assert run_tasks(helpers.square, [], workers=workers) == []


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failed_task_is_reported_with_its_seed_and_retried_once(
    helpers, workers, tmp_path, capsys
):
    out = run_tasks(
        helpers.fail_once, tasks(4, dir=str(tmp_path), fail=[2]), workers=workers, progress=False
    )
    assert out == [0, 1, 2, 3]
    err = capsys.readouterr().err
    assert "task 2 (seed 12) failed: RuntimeError: boom in task 2; retrying it once" in err
    assert err.count("failed") == 1


@pytest.mark.parametrize("workers", [1, 2])
def test_a_task_failing_twice_raises_with_its_seed(helpers, workers, capsys):
    with pytest.raises(TaskError, match=r"task 3 \(seed 13\) failed twice.*bad task 3") as exc:
        run_tasks(helpers.always_fail, tasks(5, bad=3), workers=workers, progress=False)
    assert exc.value.index == 3 and exc.value.seed == 13
    assert "retrying it once" in capsys.readouterr().err


def test_task_labels_and_attribute_seeds_appear_in_reports(capsys):
    class Task:
        seed, label = 7, "runs 0-9"

    def boom(task):
        raise KeyError("x")

    with pytest.raises(TaskError, match=r"task 0 \(seed 7, runs 0-9\) failed twice"):
        run_tasks(boom, [Task()], progress=False)
    assert parallel.task_seed({"seed": 3}) == 3 and parallel.task_seed(object()) is None


def test_progress_advances_as_tasks_finish(helpers, capsys):
    run_tasks(helpers.square, tasks(3), desc="squares", progress=True)
    err = capsys.readouterr().err
    assert "squares" in err and "3/3" in err
    run_tasks(helpers.square, tasks(3), desc="squares", progress=False)
    assert capsys.readouterr().err == ""


def test_worker_cache_is_reused_and_closed_after_an_in_process_run(helpers):
    closed = helpers.Resource.closed
    pids = run_tasks(helpers.cached_pid, tasks(3), progress=False)
    assert len(set(pids)) == 1 and helpers.Resource.closed == closed + 1
    assert ("test-resource",) not in parallel._CACHE


def test_bad_options_raise_value_errors(helpers):
    for kwargs, message in [
        ({"backend": "dask"}, "backend must be one of local, ray, got 'dask'"),
        ({"workers": 0}, "workers must be a positive integer, got 0"),
        ({"address": "auto"}, "address 'auto' needs backend 'ray'"),
    ]:
        with pytest.raises(ValueError, match=message):
            run_tasks(helpers.square, tasks(1), **kwargs)
    with pytest.raises(TypeError, match="fn must be callable"):
        run_tasks(3, tasks(1))
    with pytest.raises(TypeError, match="top-level function of an importable module"):
        run_tasks(lambda t: t, tasks(2), workers=2)
    assert run_tasks(lambda t: t["i"], tasks(2), progress=False) == [0, 1]  # in-process: fine


def test_missing_ray_gives_an_install_hint(helpers, monkeypatch, capsys):
    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "ray", raising=False)
    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ImportError, match=r"pip install 'vsgym\[ray\]'"):
        run_tasks(helpers.square, tasks(2), backend="ray")
    with pytest.raises(SystemExit) as exc:
        main(["study", "convergence", "--runs", "4", "--backend", "ray"])
    assert exc.value.code == 2
    assert "pip install 'vsgym[ray]'" in capsys.readouterr().err


def test_backend_arguments():
    parser = add_backend_args(argparse.ArgumentParser())
    args = parser.parse_args([])
    assert backend_options(args) == {"backend": "local", "workers": 1, "address": None}
    args = parser.parse_args(["--backend", "ray", "--address", "auto", "--workers", "3"])
    assert backend_options(args) == {"backend": "ray", "workers": 3, "address": "auto"}
    for bad in (["--workers", "0"], ["--workers", "two"], ["--backend", "mpi"]):
        with pytest.raises(SystemExit):
            parser.parse_args(bad)
    with pytest.raises(ValueError, match="needs backend 'ray'"):
        backend_options(parser.parse_args(["--address", "auto"]))


def test_timeout_and_resume_arguments():
    parser = add_backend_args(argparse.ArgumentParser())
    args = parser.parse_args([])
    assert args.task_timeout == parallel.DEFAULT_TASK_TIMEOUT and args.resume is False
    args = parser.parse_args(["--task-timeout", "none", "--resume"])
    assert args.task_timeout is None and args.resume is True
    assert parser.parse_args(["--task-timeout", "2.5"]).task_timeout == 2.5
    for bad in ("0", "-1", "soon", "inf"):
        with pytest.raises(SystemExit):
            parser.parse_args(["--task-timeout", bad])
    with pytest.raises(ValueError, match="timeout must be a number of seconds > 0"):
        run_tasks(abs, [1], timeout=0)
    with pytest.raises(ValueError, match="resume needs a cache_dir"):
        run_tasks(abs, [1], resume=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_stored_results_are_reused_on_resume_and_only_then(helpers, tmp_path, workers, capsys):
    store = tmp_path / "store"
    marks = tmp_path / "marks"
    marks.mkdir()
    todo = tasks(4, dir=str(marks), fail=[])
    assert run_tasks(helpers.fail_once, todo, workers=workers, cache_dir=store) == [0, 1, 2, 3]
    files = sorted(p.name for p in store.iterdir())
    assert len(files) == 4 and all(f.startswith("seed1") and f.endswith(".npz") for f in files)
    # a stored result is returned as it was stored, without running its task
    from vsgym.taskstore import dump_result

    dump_result("stored", store / files[0])
    with parallel.task_settings(cache_dir=store, resume=True):
        out = run_tasks(helpers.fail_once, todo, workers=workers, progress=False)
    assert files[0].startswith("seed10-")  # task 0's file
    assert out == ["stored", 1, 2, 3]
    assert "resume: 4 of 4 tasks already done" in capsys.readouterr().err
    # another configuration (here another task list) is another hash: nothing is reused
    other = tasks(4, dir=str(marks), fail=[], extra=1)
    assert run_tasks(helpers.fail_once, other, cache_dir=store, resume=True) == [0, 1, 2, 3]
    assert len(list(store.iterdir())) == 8
    # without resume, stored results are ignored
    assert "stored" not in run_tasks(helpers.fail_once, todo, cache_dir=store, progress=False)


def test_batches_run_a_keys_pending_tasks_at_once_and_store_each_result(helpers, tmp_path, capsys):
    calls = []

    def batch(ts):  # the tasks of one parity at once, as fn would one by one
        calls.append([t["i"] for t in ts])
        return [helpers.square({**t, "n": t["i"]}) for t in ts]

    store, todo = tmp_path / "store", tasks(6)
    kw = dict(batch=batch, batch_key=lambda t: t["i"] % 2, progress=False)
    out = run_tasks(helpers.square, todo, cache_dir=store, **kw)
    assert out == [i * i + 10 + i for i in range(6)] and calls == [[0, 2, 4], [1, 3, 5]]
    # stored as fn's results: two workers, which do not batch, resume them all
    assert run_tasks(helpers.square, todo, workers=2, cache_dir=store, resume=True) == out
    assert "resume: 6 of 6 tasks already done" in capsys.readouterr().err
    (store / sorted(p.name for p in store.iterdir())[0]).unlink()  # task 0's result
    calls.clear()
    assert run_tasks(helpers.square, todo, cache_dir=store, resume=True, **kw) == out
    assert calls == [[0]]  # only the pending task

    def broken(ts):
        raise RuntimeError("no batch today")

    out = run_tasks(helpers.square, todo, batch=broken, progress=False)
    assert out == [i * i + 10 + i for i in range(6)]  # task by task instead
    assert "a batch of 6 tasks failed: RuntimeError: no batch today" in capsys.readouterr().err


def test_chunks_and_seeds_do_not_depend_on_workers():
    assert chunks(10, 4) == [range(0, 4), range(4, 8), range(8, 10)]
    assert chunks(0, 4) == []
    with pytest.raises(ValueError, match="size > 0"):
        chunks(3, 0)
    a = spawn_seeds(5, 4, key=(1,))
    assert a == spawn_seeds(5, 4, key=(1,)) and len(set(a)) == 4
    assert a != spawn_seeds(5, 4, key=(2,)) and a[:2] == spawn_seeds(5, 2, key=(1,))


def without_timing(path):
    doc = json.loads(Path(path).read_text())
    doc.pop("seconds", None)
    doc.pop("wall_time_s", None)
    return json.dumps(doc, sort_keys=True)


BACKENDS = [
    ["--workers", "1"],
    ["--backend", "local", "--workers", "2"],
    ["--backend", "ray", "--workers", "2"],
]


def test_convergence_study_is_identical_on_every_backend(tmp_path):
    pytest.importorskip("ray")
    docs = []
    for k, backend in enumerate(BACKENDS):
        js = tmp_path / f"c{k}.json"
        argv = ["study", "convergence", "--target", "square", "--features", "sdelta,points"]
        argv += ["--runs", "24", "--runs-per-task", "5", "--noisy", "--max-iter", "300"]
        assert main(argv + ["--seed", "3", "--json", str(js), *backend]) == 0
        docs.append(without_timing(js))
    assert docs[0] == docs[1] == docs[2]
    doc = json.loads(docs[0])
    assert doc["settings"]["runs_per_task"] == 5 and doc["runs"] == 24


def test_robustness_map_is_identical_on_one_and_two_workers(tmp_path):
    docs = []
    for k, workers in enumerate(("1", "2")):
        js = tmp_path / f"r{k}.json"
        argv = ["study", "robustness", "--controller", "points", "--target", "square"]
        argv += ["--x", "focal:-0.5:0.5", "--y", "depthdist:-0.2:0.2", "--grid", "9"]
        assert main(argv + ["--max-iter", "200", "--json", str(js), "--workers", workers]) == 0
        docs.append(without_timing(js))
    assert docs[0] == docs[1]
