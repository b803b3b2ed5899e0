"""Fault injection: each failure of the reliability issue, and what the suite does about it.

Outputs (``vsgym.io``): a character device (``mknod``) and a FIFO are written in place,
a symlink through to its target, a block device, a folder, a path under a file and a
folder where even root cannot create a file (``/proc``: root ignores permission bits, so
a read-only folder is simulated by a pseudo file system) exit 2 before any work; NaN
statistics are written as null. Pool: kill -9 of the parent leaves no child; a frozen
(SIGSTOP) worker is killed at the task timeout and its task retried; SIGTERM and Ctrl-C
exit 143/130 with one line. Resume: kill -9 mid-study then ``--resume`` gives the JSON
of an uninterrupted run. Configuration: bad env arguments, a corrupted model, features
that do not fit the target and a malformed YAML exit 2 before any task. Ray: a node
removed mid-run, its tasks run again on the other, same results as a local run. The
training resume truncation is tested in tests/training/test_train.py.
"""

import json
import os
import pickle
import re
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from vsgym.cli import main
from vsgym.io import OutputError, check_output, to_jsonable, write_json
from vsgym.parallel import TaskError, run_tasks

HERE = Path(__file__).resolve().parent
CLI = [sys.executable, "-m", "vsgym.cli"]
STUDY = ["study", "convergence", "--target", "square", "--features", "sdelta,points"]


@pytest.fixture
def helpers(monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))  # spawned workers get this sys.path too
    import failure_helpers

    return failure_helpers


def exit_code(argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return exc.value.code


def descendants(pid):
    """Pids of the living (not zombie) descendants of ``pid``, from /proc."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                parents[int(entry.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(condition, timeout, what):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {timeout} s"
        time.sleep(0.05)


def without_timing(path):
    doc = json.loads(Path(path).read_text())
    doc.pop("seconds", None)
    return doc


# -- outputs ---------------------------------------------------------------------------------


def test_a_character_device_and_a_fifo_are_written_in_place(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mknod of a device needs root (CI runs as root)")
    device = tmp_path / "null"
    os.mknod(device, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # what /dev/null is
    write_json(device, {"a": 1})
    assert stat.S_ISCHR(device.stat().st_mode)  # still the device, not a JSON file
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got = {}
    reader = threading.Thread(target=lambda: got.update(text=fifo.read_text()))
    reader.start()
    write_json(fifo, {"b": [1, 2]})
    reader.join(10)
    assert json.loads(got["text"]) == {"b": [1, 2]} and stat.S_ISFIFO(fifo.stat().st_mode)
    # through the CLI: exit 0, the device stays
    assert main(["servo", "--max-iter", "5", "--json", str(device)]) == 0
    assert stat.S_ISCHR(device.stat().st_mode)


def test_a_symlink_is_written_through_to_its_target(tmp_path):
    target = tmp_path / "results" / "real.json"
    target.parent.mkdir()
    target.write_text("stale")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json(link, {"fresh": True})
    assert link.is_symlink() and json.loads(target.read_text()) == {"fresh": True}
    dangling = tmp_path / "dangling.json"
    dangling.symlink_to(tmp_path / "results" / "new.json")
    write_json(dangling, [1])
    assert dangling.is_symlink() and json.loads((tmp_path / "results" / "new.json").read_text())


def test_a_replaced_file_keeps_its_mode_and_owner(tmp_path):
    private = tmp_path / "private.json"
    private.write_text("{}")
    private.chmod(0o600)
    write_json(private, {"a": 1})
    assert stat.S_IMODE(private.stat().st_mode) == 0o600
    target = tmp_path / "target.json"  # through a symlink: the target keeps its own
    target.write_text("{}")
    target.chmod(0o640)
    (tmp_path / "link.json").symlink_to(target)
    write_json(tmp_path / "link.json", [1])
    assert stat.S_IMODE(target.stat().st_mode) == 0o640 and json.loads(target.read_text()) == [1]
    new = tmp_path / "new.json"
    umask = os.umask(0o022)
    try:
        write_json(new, 1)
    finally:
        os.umask(umask)
    assert stat.S_IMODE(new.stat().st_mode) == 0o644  # a new file: 0666 & ~umask
    if os.geteuid() == 0:  # another owner's file stays theirs (only root can give it)
        theirs = tmp_path / "theirs.json"
        theirs.write_text("{}")
        os.chown(theirs, 1234, 5678)
        write_json(theirs, {"b": 2})
        st = theirs.stat()
        assert (st.st_uid, st.st_gid) == (1234, 5678) and json.loads(theirs.read_text()) == {"b": 2}


def test_a_killed_writes_temporary_file_is_removed_by_the_next_write(tmp_path):
    out = tmp_path / "out.json"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    stale = tmp_path / f".out.json.{dead.stdout.strip()}.abc123.tmp.json"
    stale.write_text('{"half": ')
    live = tmp_path / f".out.json.{os.getpid()}.def456.tmp.json"  # a concurrent write
    live.write_text("{")
    other = tmp_path / ".other.json.1.x.tmp.json"  # another output's
    other.write_text("{")
    write_json(out, {"whole": True})
    assert not stale.exists() and live.exists() and other.exists()
    assert json.loads(out.read_text()) == {"whole": True}


def test_unwritable_outputs_exit_2_before_any_work(tmp_path, capsys):
    if os.geteuid() != 0:
        pytest.skip("mknod of a device needs root (CI runs as root)")
    block = tmp_path / "disk"
    os.mknod(block, stat.S_IFBLK | 0o600, os.makedev(7, 0))
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    cases = [
        (block, "block device"),
        (tmp_path, "is a folder"),
        (a_file / "x.json", "a parent of it is a file"),
        (Path("/proc/vsgym-test.json"), "is not writable"),  # not even root creates files
    ]
    for path, message in cases:
        argv = STUDY + ["--runs", "600", "--json", str(path)]
        assert exit_code(argv) == 2
        out, err = capsys.readouterr()
        assert message in err and err.count("\n") == 1, err
        assert out == ""  # before the study started (it prints its header first)
    assert stat.S_ISBLK(block.stat().st_mode)
    for path, message in [(tmp_path / "v.xyz", "must end with one of .mp4, .gif")]:
        with pytest.raises(OutputError, match=message):
            check_output(path, suffixes=(".mp4", ".gif"))
    # a figure under --out where --out is a file
    assert exit_code(["servo", "--out", str(a_file)]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_a_full_disk_is_one_line_and_exit_2(capsys, tmp_path, monkeypatch):
    assert exit_code(["servo", "--max-iter", "5", "--json", "/dev/full"]) == 2
    err = capsys.readouterr().err
    assert "No space left on device (writing /dev/full)" in err and err.count("\n") == 1
    # the disk full when the first task is stored: one line naming the file, and no empty
    # task folder left behind
    import errno

    import vsgym.taskstore

    def full(result, path):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(vsgym.taskstore, "dump_result", full)
    assert exit_code([*STUDY, "--runs", "4", "--json", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "No space left on device (writing " in err and ".r.json.tasks" in err, err
    assert not (tmp_path / ".r.json.tasks").exists() and not (tmp_path / "r.json").exists()


def test_nan_statistics_are_written_as_null(tmp_path):
    assert to_jsonable({"m": float("nan"), "a": np.array([1.0, np.inf])}) == {
        "m": None,
        "a": [1.0, None],
    }
    js = tmp_path / "c.json"
    argv = STUDY + ["--runs", "6", "--noisy", "--noise", "20", "--max-iter", "30"]
    assert main(argv + ["--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    assert doc["median_iterations"] == {"sdelta": None, "points": None}  # nothing converged


# -- the pool: parent death, frozen workers, signals -------------------------------------------


def start_study(tmp_path, *extra):
    argv = STUDY + ["--runs", "4000", "--runs-per-task", "5", "--max-iter", "2000"]
    return subprocess.Popen(
        CLI + argv + ["--json", str(tmp_path / "s.json"), *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        # as from a terminal: an ignored SIGINT would be inherited (Python then installs
        # no KeyboardInterrupt handler), whatever an earlier test left in this process
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def test_no_worker_survives_its_parent_killed_with_sigkill(tmp_path):
    proc = start_study(tmp_path, "--workers", "2")
    try:
        wait_for(lambda: len(descendants(proc.pid)) >= 2, 60, "two workers")
        time.sleep(1.0)  # the workers are running tasks
        children = descendants(proc.pid)
    finally:
        proc.kill()
        proc.wait()
    wait_for(lambda: not any(alive(p) for p in children), 5, "every child gone")


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_ctrl_c_stop_every_worker_with_one_line(tmp_path, sig, code):
    proc = start_study(tmp_path, "--workers", "2")
    try:
        wait_for(lambda: len(descendants(proc.pid)) >= 2, 60, "two workers")
        time.sleep(1.0)
        children = descendants(proc.pid)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)  # a loaded CI machine is slow to exit
    finally:
        proc.kill()
    assert proc.returncode == code
    progress = re.compile(r"^\s*convergence:\s+\d+%")  # the tqdm bar
    lines = [line for line in err.splitlines() if line.strip() and not progress.match(line)]
    assert len(lines) == 1 and f"interrupted ({signal.Signals(sig).name})" in lines[0], err
    assert "Traceback" not in err
    wait_for(lambda: not any(alive(p) for p in children), 5, "every child gone")


def test_sigterm_in_training_saves_a_checkpoint_and_exits_143(tmp_path, tiny_ppo):
    """SIGTERM: a checkpoint, exit 143, and a continue command that resumes the same run."""
    pytest.importorskip("stable_baselines3")
    from vsgym.training.train import latest_checkpoint

    logs = tmp_path / "logs"
    argv = ["train", "--env", "vsgym/PinholeServo-v0", "--algo", "ppo", "--timesteps",
            "1000000", "--log-folder", str(logs), "--hyperparams", str(tiny_ppo),
            "--env-kwargs", "control=kinematic", "max_episode_steps=40", "--save-freq", "64",
            "--eval-freq", "1000000", "--eval-episodes", "1", "--final-episodes", "0",
            "--vec", "batched", "--n-envs", "4", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(CLI + argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    run_dir = logs / "ppo" / "vsgym-PinholeServo-v0_1"
    try:
        wait_for(lambda: latest_checkpoint(run_dir) is not None, 60, "a checkpoint")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert b"interrupted: a checkpoint was saved" in err and b"Traceback" not in err
    continue_with = err.decode().split("continue with: ")[1].strip()
    assert continue_with == f"vsgym train --resume {run_dir}"  # every argument is recorded
    steps = latest_checkpoint(run_dir)[0]
    # the command as printed (plus a new budget), in this process: the recorded run goes on
    assert exit_code_or_zero([*continue_with.split()[1:], "--timesteps", str(steps + 64)]) == 0
    resumed = yaml.safe_load((run_dir / "args-resume-1.yml").read_text())
    assert (resumed["vec"], resumed["eval_freq"], resumed["eval_episodes"]) == (
        "batched", 1000000, 1
    )
    assert resumed["final_episodes"] == 0 and resumed["n_envs"] is None
    # an argument that differs from the record is refused, naming it
    code = exit_code(["train", "--resume", str(run_dir), "--vec", "pybullet",
                      "--timesteps", str(steps + 128)])  # fmt: skip
    assert code == 2


def exit_code_or_zero(argv):
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_a_frozen_worker_is_killed_at_the_task_timeout_and_its_task_retried(
    helpers, tmp_path, capsys
):
    tasks = [{"i": i, "seed": 100 + i, "parent": os.getpid(), "dir": str(tmp_path)}
             for i in range(4)]  # fmt: skip
    t0 = time.perf_counter()
    out = run_tasks(helpers.stop_once, tasks, workers=2, timeout=3.0, progress=False)
    assert out == [i * 10 + 100 + i for i in range(4)]
    assert time.perf_counter() - t0 < 30
    err = capsys.readouterr().err
    assert re.search(r"task \d \(seed 10\d\) failed: vsgym.parallel.TaskTimeout: it ran past", err)
    assert err.count("TaskTimeout") == 1  # retried once, then done
    frozen = int((tmp_path / "frozen").read_text())
    assert frozen != os.getpid() and not alive(frozen)


def test_a_task_timeout_in_process_raises_after_its_retry(helpers, tmp_path):
    tasks = [{"i": 0, "seed": 5, "n": 1}]
    with pytest.raises(TaskError, match="ran past the task timeout of 0.2 s"):
        run_tasks(time_waster, tasks, timeout=0.2, progress=False)


def time_waster(task):
    time.sleep(5)


# -- resume -----------------------------------------------------------------------------------


def test_a_study_killed_with_sigkill_resumes_to_the_identical_json(tmp_path, capsys):
    argv = STUDY + ["--runs", "60", "--runs-per-task", "5", "--max-iter", "400", "--seed", "4"]
    killed = tmp_path / "killed.json"
    store = tmp_path / ".killed.json.tasks"
    proc = subprocess.Popen(
        CLI + argv + ["--json", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        wait_for(lambda: len(list(store.glob("*.npz"))) >= 3, 60, "three tasks stored")
    finally:
        proc.kill()
        proc.wait()
    assert not killed.exists()
    done = len(list(store.glob("*.npz")))
    assert done < 24  # killed mid-study
    # a planted pickle, in place of a stored task and beside them, is never loaded
    marker = tmp_path / "code-ran"
    planted = pickle.dumps(_Planted(str(marker)))
    victim = sorted(store.glob("*.npz"))[0]
    victim.write_bytes(planted)
    (store / (victim.stem + ".pkl")).write_bytes(planted)
    assert main(argv + ["--json", str(killed), "--resume"]) == 0
    err = capsys.readouterr().err
    assert f"resume: {done - 1} of 24 tasks already done" in err and "unreadable" in err
    assert not marker.exists()
    assert not store.exists()  # complete: the stored tasks are gone
    fresh = tmp_path / "fresh.json"
    assert main(argv + ["--json", str(fresh)]) == 0
    assert without_timing(killed) == without_timing(fresh)


class _Planted:
    """A pickle that would create a file when loaded: what a planted task file can do."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_resume_needs_an_output_to_store_tasks_beside(capsys):
    assert exit_code(STUDY + ["--runs", "4", "--resume"]) == 2
    assert "--resume needs --json" in capsys.readouterr().err


# -- configuration errors before any task ---------------------------------------------------


def test_bad_configuration_exits_2_before_any_task(tmp_path, capsys):
    pytest.importorskip("pybullet")
    bad_zip = tmp_path / "agent.zip"
    bad_zip.write_bytes(b"PK\x03\x04 not really a zip")
    cases = [
        (["--env", "vsgym/PinholeServo-v0", "--env-kwargs", "difficuly=0.3"], "difficuly"),
        (["--env", "vsgym/PinholeServo-v0", "--env-kwargs", "difficulty=abc"], "difficulty"),
        (["--env", "vsgym/ZoomControl-v0", "--controller", "zoom-agent", "--model",
          str(bad_zip)], "agent.zip"),  # fmt: skip
    ]
    for extra, message in cases:
        assert exit_code(["evaluate", "--episodes", "4", *extra]) == 2
        err = capsys.readouterr().err
        assert message in err and "retrying" not in err and err.count("\n") == 1, err
    argv = ["study", "convergence", "--features", "invariant", "--target", "square"]
    assert exit_code(argv + ["--runs", "8"]) == 2
    err = capsys.readouterr().err
    assert "--features invariant on --target square" in err and "retrying" not in err
    assert exit_code(STUDY + ["--runs", "8", "--runs-per-task", "0"]) == 2
    assert "--runs-per-task must be > 0" in capsys.readouterr().err


def test_bad_training_input_is_one_line_and_exit_2_with_no_run_left(tmp_path, capsys, tiny_ppo):
    """Arguments the env takes but cannot start from, a folder as a hyperparameter file,
    a truncated statistics file on resume, a tilt cap past the sphere, an empty output."""
    pytest.importorskip("stable_baselines3")
    logs = tmp_path / "logs"
    base = ["train", "--env", "vsgym/PinholeServo-v0", "--algo", "ppo", "--log-folder",
            str(logs), "--hyperparams", str(tiny_ppo), "--no-progress"]  # fmt: skip
    for extra, message in (
        (["--env-kwargs", "focal=1e308"], "no reachable start pose"),
        (["--hyperparams", str(tmp_path)], "is a folder, not a yml file"),
    ):
        assert exit_code(base + extra) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not (logs / "ppo").exists()  # no run folder to count as the latest run
    # a normalized run whose statistics file was cut short: resume says so in one line
    argv = base + ["--timesteps", "64", "--save-freq", "64", "--eval-freq", "64",
                   "--eval-episodes", "1", "--final-episodes", "0", "--env-kwargs",
                   "control=kinematic", "horizon=20", "--set", "normalize=true"]  # fmt: skip
    assert main(argv) == 0
    run_dir = logs / "ppo" / "vsgym-PinholeServo-v0_1"
    stats = run_dir / "checkpoints" / "model_64_steps_vecnormalize.pkl"
    stats.write_bytes(stats.read_bytes()[:40])
    assert exit_code(["train", "--resume", str(run_dir), "--timesteps", "128"]) == 2
    err = capsys.readouterr().err
    assert "is unreadable" in err and err.count("\n") == 1, err
    assert exit_code(["study", "convergence", "--runs", "4", "--max-tilt", "1e9"]) == 2
    assert "at most 180" in capsys.readouterr().err
    assert exit_code(["servo", "--max-iter", "2", "--json", ""]) == 2
    assert "an empty path" in capsys.readouterr().err


def test_a_missing_extra_is_one_line_naming_it(tmp_path, monkeypatch, capsys):
    """Without the [train] extra (torch shadowed): one line and exit 2, no traceback."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch: ModuleNotFoundError
    assert exit_code(["train", "--env", "vsgym/PinholeServo-v0", "--algo", "ppo"]) == 2
    err = capsys.readouterr().err
    assert "needs the [train] extra" in err and err.count("\n") == 1, err


def test_a_malformed_hyperparameter_file_is_one_line_and_exit_2(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    bad = tmp_path / "bad.yml"
    bad.write_text("default:\n  n_steps: [64,\n  batch_size: 32\n")
    argv = ["train", "--env", "vsgym/PinholeServo-v0", "--algo", "PPO", "--hyperparams"]
    assert exit_code(argv + [str(bad), "--log-folder", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert "bad.yml: line" in err and "not valid YAML" in err and err.count("\n") == 1, err
    assert not (tmp_path / "logs" / "ppo").exists()


def test_no_silent_substitution_of_zero_values():
    from vsgym.commands._common import make_camera

    for kwargs in ({"focal": 0.0}, {"size": 0}):
        with pytest.raises(ValueError, match="must be > 0"):
            make_camera("pinhole", **kwargs)


def test_algorithm_names_are_case_insensitive():
    from vsgym.training.algorithms import algorithm_name, get_algorithm

    assert algorithm_name("PPO") == "ppo" and get_algorithm("Sac").off_policy
    with pytest.raises(ValueError, match="algo must be one of ppo, sac"):
        get_algorithm("dqn")


# -- controllers --------------------------------------------------------------------------------


def test_degenerate_points_raise_or_stay_bounded():
    from vsgym.commands._common import make_camera
    from vsgym.controllers import IBVS, make_features
    from vsgym.geometry import invert, transform_points
    from vsgym.targets import get_target

    camera, target = make_camera("pinhole"), get_target("square")
    X = transform_points(invert(target.desired_pose), target.points)
    uv, _ = camera.project(X)
    depth = camera.depth(X)
    same = np.full((4, 2), 400.0)
    near = same + 1e-9 * np.arange(8.0).reshape(4, 2)
    for name in ("points", "sdelta", "it"):
        with pytest.raises(ValueError, match="points 0 and 1 of uv_star coincide"):
            IBVS(make_features(name, camera, target), same, depth)
        ctrl = IBVS(make_features(name, camera, target), uv, depth)
        if name == "points":  # finite features: the threshold keeps the twist bounded
            assert np.all(np.abs(ctrl.twist(same, depth, strict=True)[0]) < 1e3)
        else:  # areas and invariants of coincident points are not defined
            assert np.all(np.isnan(ctrl.twist(same, depth)[0]))
            with pytest.raises(ValueError, match=f"the {name} twist is not finite.*coincide"):
                ctrl.twist(same, depth, strict=True)
        twist, _ = ctrl.twist(near, depth)
        assert not np.any(np.abs(twist[np.isfinite(twist)]) > 1e3)  # not 7e10
    from vsgym.controllers.sphere import SphereFeatures

    with pytest.raises(ValueError, match=r"triangle \(0, 0, 1\) repeats a point"):
        SphereFeatures(camera, ((0, 1, 2), (0, 0, 1), (1, 2, 3)))
    with pytest.raises(ValueError, match="pinv_threshold"):
        IBVS(make_features("points", camera, target), uv, depth, pinv_threshold=2.0)


# -- Ray beyond one node ---------------------------------------------------------------------


@pytest.mark.slow
def test_ray_two_nodes_one_removed_mid_run_gives_the_local_result(
    helpers, tmp_path, monkeypatch, capsys
):
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), *sys.path]))
    tasks = [{"i": i, "seed": 50 + i, "dir": str(tmp_path), "sleep": 1.5} for i in range(6)]
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        doomed = cluster.add_node(num_cpus=1)
        ray.init(address=cluster.address)
        cluster.wait_for_nodes()
        doomed_id = doomed.node_id

        def remove_when_busy():
            wait_for(lambda: any(tmp_path.glob(f"start-*-{doomed_id}-*")), 60, "a task there")
            time.sleep(0.3)
            cluster.remove_node(doomed)

        remover = threading.Thread(target=remove_when_busy, daemon=True)
        remover.start()
        out = run_tasks(helpers.slow_on_nodes, tasks, backend="ray", progress=False)
        remover.join(60)
    finally:
        ray.shutdown()
        cluster.shutdown()
    nodes = {p.name.split("-")[2] for p in tmp_path.glob("start-*")}
    assert len(nodes) == 2  # the tasks spread over both nodes
    lost = {int(p.name.split("-")[1]) for p in tmp_path.glob(f"start-*-{doomed_id}-*")}
    assert lost and not any(tmp_path.glob(f"done-*-{doomed_id}"))  # its tasks ran again
    assert "retrying it once" in capsys.readouterr().err
    local = run_tasks(helpers.pure, tasks, progress=False)
    assert out == local
    write_json(tmp_path / "ray.json", out)
    write_json(tmp_path / "local.json", local)
    assert (tmp_path / "ray.json").read_text() == (tmp_path / "local.json").read_text()
