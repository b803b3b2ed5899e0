"""The ``vsgym`` command line: one entry point, one module per sub-command.

    vsgym servo --target square --features points --camera pinhole --seed 0 --out runs/demo

Each module in ``COMMANDS`` (and ``STUDIES``, ``EXPERIMENTS`` under ``vsgym study`` and
``vsgym experiment``) has ``register(subparsers)``, which adds its parser and sets
``func``; modules are imported here, their heavy dependencies only when they run.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from vsgym import __version__
from vsgym.parallel import TaskError

__all__ = ["main", "build_parser", "COMMANDS", "STUDIES", "EXPERIMENTS"]

COMMANDS: tuple[str, ...] = (
    "vsgym.commands.servo",
    "vsgym.commands.evaluate",
    "vsgym.commands.train",
    "vsgym.commands.sweep",
)
STUDIES: tuple[str, ...] = (
    "vsgym.commands.convergence",
    "vsgym.commands.robustness",
    "vsgym.commands.robustness_learned",
    "vsgym.commands.zoom_study",
)
EXPERIMENTS: tuple[str, ...] = ("vsgym.commands.malis2003",)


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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv`` and run the sub-command; bad values exit with code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        parser.exit(2, f"vsgym {args.command}: error: {exc}\n")
    except TaskError as exc:  # reported with its seed; nothing was written
        parser.exit(1, f"vsgym {args.command}: error: {exc}\n")
    except ImportError as exc:
        if "vsgym[ray]" not in str(exc):
            raise
        parser.exit(2, f"vsgym {args.command}: error: {exc}\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
