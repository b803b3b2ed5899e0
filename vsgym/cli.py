"""The ``vsgym`` command line: one entry point, one module per sub-command.

    vsgym servo --target square --features points --camera pinhole --seed 0 --out runs/demo

Each module in ``COMMANDS`` (and ``STUDIES``, ``EXPERIMENTS`` under ``vsgym study`` and
``vsgym experiment``) has ``register(subparsers)``, which adds its parser and sets
``func``; modules are imported here, their heavy dependencies only when they run.

Exit codes: 0 done; 1 a task failed twice (reported with its seed; nothing written);
2 bad arguments or configuration, an output that cannot be written, an ``OSError`` or a
malformed YAML file (one line, before any task where it can be checked first); 130
Ctrl-C, 143 SIGTERM (one line; every worker is stopped). Commands with parallel tasks
store each finished task beside their outputs (``.<json name>.tasks/`` next to
``--json``, else ``<--out>/.tasks/``) until they complete; ``--resume`` reuses them.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import shutil
import signal
import stat
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

from vsgym import __version__
from vsgym.parallel import Interrupted, TaskError, task_settings

__all__ = ["main", "build_parser", "task_store", "COMMANDS", "STUDIES", "EXPERIMENTS"]

COMMANDS: tuple[str, ...] = (
    "vsgym.commands.servo",
    "vsgym.commands.evaluate",
    "vsgym.commands.train",
    "vsgym.commands.sweep",
    "vsgym.commands.plot",
)
STUDIES: tuple[str, ...] = (
    "vsgym.commands.convergence",
    "vsgym.commands.robustness",
    "vsgym.commands.robustness_learned",
    "vsgym.commands.zoom_study",
)
EXPERIMENTS: tuple[str, ...] = ("vsgym.commands.malis2003",)
EXTRA_OF_MODULE: dict[str, str] = {
    "torch": "train",
    "stable_baselines3": "train",
    "sb3_contrib": "train",
    "tensorboard": "train",
    "rl_zoo3": "train",
    "pybullet": "envs",
    "gymnasium": "envs",
    "ray": "ray",
}
"""The extra that installs each optional top-level module (``pyproject.toml``)."""


def _register_group(sub, name: str, help_: str, modules: Sequence[str]) -> None:
    if not modules:
        return
    group = sub.add_parser(name, help=help_).add_subparsers(
        dest=name, required=True, metavar=name.upper()
    )
    for module in modules:
        importlib.import_module(module).register(group)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``vsgym`` command."""
    parser = argparse.ArgumentParser(
        prog="vsgym", description="Eye-in-hand visual-servoing research suite."
    )
    parser.add_argument("--version", action="version", version=f"vsgym {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        importlib.import_module(module).register(sub)
    _register_group(sub, "study", "statistical studies of the controllers", STUDIES)
    _register_group(sub, "experiment", "the papers' experiments", EXPERIMENTS)
    return parser


def task_store(args: argparse.Namespace) -> Path | None:
    """The folder where a command stores its finished tasks, beside its outputs.

    ``.<name>.tasks/`` next to ``--json``, else ``<--out>/.tasks/``; None when the
    command writes neither (or its JSON goes to a device or FIFO and there is no
    ``--out``).
    """
    json_path = getattr(args, "json", None)
    if json_path is not None:
        json_path = Path(json_path)
        try:
            regular = stat.S_ISREG(json_path.stat().st_mode)
        except OSError:
            regular = True  # not there yet: it will be a regular file
        if regular:
            return json_path.parent / f".{json_path.name}.tasks"
    out = getattr(args, "out", None)
    return None if out is None else Path(out) / ".tasks"


@contextlib.contextmanager
def _run_settings(args: argparse.Namespace) -> Iterator[Path | None]:
    """``--task-timeout`` and ``--resume`` for every ``run_tasks`` call of the command."""
    if not hasattr(args, "task_timeout"):
        yield None
        return
    store = None if args.command == "sweep" else task_store(args)  # a sweep keeps its own
    if args.resume and store is None and args.command != "sweep":
        raise ValueError(
            "--resume needs --json (a file) or --out: finished tasks are stored beside them"
        )
    if store is not None and not args.resume and store.is_dir():
        shutil.rmtree(store)  # a fresh run never mixes in results of an older one
    with task_settings(timeout=args.task_timeout, cache_dir=store, resume=args.resume):
        yield store


def _raise_interrupted(signum: int, frame) -> None:
    raise Interrupted(signum)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv`` and run the sub-command (exit codes: module docstring)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    name = args.command if args.command not in ("study", "experiment") else (
        f"{args.command} {getattr(args, args.command)}"
    )
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _raise_interrupted)
    except ValueError:  # not the main thread: leave SIGTERM alone
        pass
    store = None
    try:
        with _run_settings(args) as store:
            code = args.func(args)
        if code == 0 and store is not None and store.is_dir():
            shutil.rmtree(store, ignore_errors=True)  # complete: nothing to resume
        return code
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM; the pool stopped its workers
        signum = getattr(exc, "signum", signal.SIGINT)
        print(
            f"\nvsgym {name}: interrupted ({signal.Signals(signum).name}); finished tasks "
            "are kept for --resume where the command stores them",
            file=sys.stderr,
        )
        return 128 + signum
    except TaskError as exc:  # reported with its seed; nothing was written
        parser.exit(1, f"vsgym {name}: error: {_one_line(exc)}\n")
    except (ValueError, TypeError, OSError) as exc:
        parser.exit(2, f"vsgym {name}: error: {_one_line(exc)}\n")
    except ImportError as exc:
        extra = EXTRA_OF_MODULE.get((getattr(exc, "name", None) or "").split(".")[0])
        if extra is not None:  # a missing optional dependency: say which extra brings it
            hint = " (install torch==2.13.0 first)" if extra == "train" else ""
            parser.exit(
                2,
                f"vsgym {name}: error: {exc.name} is missing: this command needs the "
                f"[{extra}] extra, pip install 'vsgym[{extra}]'{hint}\n",
            )
        if "vsgym[ray]" not in str(exc):
            raise
        parser.exit(2, f"vsgym {name}: error: {exc}\n")
    except Exception as exc:
        if type(exc).__module__.startswith("yaml"):  # a malformed YAML file (--hyperparams)
            parser.exit(2, f"vsgym {name}: error: invalid YAML: {_one_line(exc)}\n")
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if store is not None and store.is_dir() and not any(store.iterdir()):
            store.rmdir()  # nothing stored (a failure before the first task): no empty folder


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
