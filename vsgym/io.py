"""The one output module: result files written atomically, output paths checked early.

Policy (every command writes through it):

- A **regular file** (or a path that does not exist yet) is written atomically: a
  temporary file in the same folder, then a rename, so a crash never leaves half a JSON,
  figure or video behind, and a reader never sees one. A replaced file keeps its mode
  and owner; a new one gets ``0666 & ~umask``. The temporary file of a write that was
  killed before its rename is removed by the next write of the same output.
- A **symlink** is followed: its final target is written atomically and the link stays a
  link (a dangling link creates its target).
- A **character device or a FIFO** (``/dev/null``, ``/dev/stdout``, ``>(jq .)``) is
  written in place: the bytes are first written to a temporary regular file (writers such
  as ffmpeg need one), then copied into it. ``/dev/full`` gives ``OSError`` (no space).
- A **directory, a block device or a socket** is refused with ``OutputError``.

``check_output`` (and ``check_folder``) run the same checks before any work starts: the
commands call them on every output path first, so a path that cannot be written (a
directory, a path under a regular file, a read-only folder, a wrong suffix) fails at
once, not after the run. JSON has no NaN or infinity: ``to_jsonable`` writes ``null``
for every non-finite float (an undefined statistic such as the median of nothing).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "OutputError",
    "atomic_write",
    "check_output",
    "check_folder",
    "write_json",
    "save_figure",
    "to_jsonable",
    "FIGURE_SUFFIXES",
]

FIGURE_SUFFIXES: tuple[str, ...] = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps")
"""Suffixes ``save_figure`` accepts (matplotlib formats)."""


class OutputError(ValueError):
    """An output path that cannot be written (the CLI reports it and exits 2)."""


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars and arrays (nested in dicts and lists) to JSON types.

    Non-finite floats (NaN, +-inf) become ``None`` (``null``): JSON has no such numbers,
    and a statistic of nothing (the median of zero converged runs) is undefined.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _kind(path: Path) -> str:
    """'missing', 'file', 'dir', 'stream' (char device, FIFO) or 'other' (block, socket)."""
    try:
        mode = path.stat().st_mode  # follows links: the target decides
    except FileNotFoundError:
        return "missing"
    except NotADirectoryError:
        raise OutputError(f"cannot write {str(path)!r}: a parent of it is a file") from None
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "dir"
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return "stream"
    return "other"


def _nearest_existing(folder: Path) -> Path:
    """The deepest existing ancestor of ``folder`` (itself if it exists)."""
    for candidate in (folder, *folder.parents):
        if os.path.lexists(candidate):
            return candidate
    return Path(".")  # pragma: no cover  (the root always exists)


def _check_folder_writable(folder: Path, what: str) -> None:
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise OutputError(f"cannot write {what}: {str(base)!r} is not a folder")
    try:  # the real test: root ignores permission bits, a read-only mount does not
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as exc:
        raise OutputError(
            f"cannot write {what}: folder {str(base)!r} is not writable ({exc.strerror})"
        ) from None


def check_output(
    path: str | os.PathLike, *, suffixes: Iterable[str] | None = None, what: str = "output"
) -> Path:
    """Check, before any work, that ``path`` can be written as a result file.

    Args:
        path: the output file.
        suffixes: allowed suffixes (lower case, with the dot), or None for any.
        what: the option's name for the message (``--json``).

    Returns:
        The path.

    Raises:
        OutputError: a wrong suffix, a directory, a block device or socket, a path under
            a regular file, or a folder where no file can be created.
    """
    if not str(path):  # Path("") is "." : say what was given
        raise OutputError(f"{what} is empty: give a file name")
    path = Path(path)
    if suffixes is not None:
        allowed = tuple(suffixes)
        if path.suffix.lower() not in allowed:
            raise OutputError(f"{what} {str(path)!r} must end with one of {', '.join(allowed)}")
    kind = _kind(path)
    if kind == "dir":
        raise OutputError(f"{what} {str(path)!r} is a folder, not a file")
    if kind == "other":
        raise OutputError(
            f"{what} {str(path)!r} is a block device or socket: refusing to write to it"
        )
    if kind == "stream":
        return path  # written in place
    target = Path(os.path.realpath(path))
    _check_folder_writable(target.parent, f"{what} {str(path)!r}")
    if kind == "file" and not os.access(target, os.W_OK):
        raise OutputError(f"{what} {str(path)!r} is not writable")
    return path


def check_folder(path: str | os.PathLike, *, what: str = "output folder") -> Path:
    """Check, before any work, that files can be created in folder ``path``.

    Raises:
        OutputError: ``path`` is a file, lies under a file, or cannot be written to.
    """
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise OutputError(f"{what} {str(path)!r} is not a folder")
    _check_folder_writable(path, f"{what} {str(path)!r}")
    return path


def atomic_write(path: str | os.PathLike, write: Callable[[str], Any]) -> Path:
    """Write a result file with ``write(tmp_path)``, following this module's policy.

    ``write`` gets the name of a temporary regular file in the destination's folder
    (with the destination's suffix: writers such as ffmpeg choose the format from it)
    and writes the whole result there; it is then renamed over the destination, or, for
    a character device or FIFO, copied into it.

    Returns:
        The path as given.

    Raises:
        OutputError: a directory, block device or socket, or a path under a file.
        OSError: the write itself failed (full disk, ...); nothing is left behind.
    """
    given = Path(path)
    kind = _kind(given)
    if kind in ("dir", "other"):
        check_output(given)  # raises with the reason
    try:
        return _atomic_write(given, kind, write)
    except OSError as exc:  # a full disk, an I/O error: say which output
        if str(given) in str(exc):
            raise
        raise type(exc)(exc.errno, f"{exc.strerror or exc} (writing {given})") from None


def _atomic_write(given: Path, kind: str, write: Callable[[str], Any]) -> Path:
    if kind == "stream":
        fd, tmp = tempfile.mkstemp(suffix=f".tmp{given.suffix}")
        os.close(fd)
        try:
            write(tmp)
            with open(tmp, "rb") as src, open(given, "wb") as dst:
                shutil.copyfileobj(src, dst)
        finally:
            Path(tmp).unlink(missing_ok=True)
        return given
    target = Path(os.path.realpath(given))  # a link stays a link; its target is replaced
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputError(f"cannot write {str(given)!r}: a parent of it is a file") from None
    _remove_stale_temporaries(target)
    before = target.stat() if kind == "file" else None
    fd, tmp = tempfile.mkstemp(
        dir=target.parent,
        prefix=f".{target.name}.{os.getpid()}.",
        suffix=f".tmp{target.suffix}",
    )
    os.close(fd)
    try:
        write(tmp)
        if before is None:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make results private
        else:  # a replaced file keeps its mode and owner
            os.chmod(tmp, stat.S_IMODE(before.st_mode))
            if (before.st_uid, before.st_gid) != (os.geteuid(), os.getegid()):
                try:
                    os.chown(tmp, before.st_uid, before.st_gid)
                except PermissionError:  # not root: the file becomes the writer's
                    pass
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return given


def _remove_stale_temporaries(target: Path) -> None:
    """Remove the temporary files of earlier writes of ``target`` whose process is gone.

    ``atomic_write`` names them ``.<name>.<pid>.<random>.tmp<suffix>``; a write killed
    before its rename leaves one behind. A live process's file (a concurrent write) stays.
    """
    prefix, suffix = f".{target.name}.", f".tmp{target.suffix}"
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(suffix)):
            continue
        pid = name[len(prefix) :].split(".", 1)[0]
        if not pid.isdigit() or _alive(int(pid)):
            continue
        try:
            os.unlink(entry.path)
        except OSError:
            pass


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it exists
        return True
    return True


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as indented JSON to ``path`` (``atomic_write``); NaN/inf as null."""
    text = json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n"

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    return atomic_write(path, write)


def save_figure(fig, path: str | os.PathLike, **kwargs: Any) -> Path:
    """Save a matplotlib figure (``atomic_write``); the format follows the file's suffix."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, **kwargs))
