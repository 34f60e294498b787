"""Files and folders the package writes: checked before the work, written atomically.

A command that runs for minutes must not find out at the end that its output cannot be
written, and an interrupted or failed write must not leave a half-written file, a partial
folder or stale results beside new ones. So the commands check their output paths first
(:func:`check_file`, :func:`check_folder`), write each file under a temporary name in the same
folder and rename it into place (:func:`atomic_file`; a rename within one file system is
atomic), and build a folder of results in a temporary sibling whose files then move into
place, the stale ones of an earlier run removed (:func:`staged_outputs`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any, Union

__all__ = ["OutputError", "atomic_file", "check_file", "check_folder", "staged_outputs"]

PathLike = Union[str, os.PathLike]


class OutputError(ValueError):
    """An output path that cannot be written (the message names it and says why)."""


def _writable_parent(path: Path, what: str) -> None:
    parent = path.parent
    if not parent.exists():
        raise OutputError(f"{what} {path}: its folder {parent} does not exist")
    if not parent.is_dir():
        raise OutputError(f"{what} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {path}: cannot write into {parent} (permission denied)")


def check_file(path: PathLike, what: str = "output file") -> Path:
    """``path`` as a :class:`~pathlib.Path` if a file can be written there: its folder exists
    and is writable, and ``path`` is not a folder (an existing file is replaced).

    Raises:
        OutputError: it cannot (the message names ``what``, the path and the reason).
    """
    out = Path(os.fspath(path))
    if out.is_dir():
        raise OutputError(f"{what} {out}: is a folder, not a file")
    _writable_parent(out.absolute(), what)
    if out.exists() and not os.access(out, os.W_OK):
        raise OutputError(f"{what} {out}: exists and is not writable")
    return out


def check_folder(path: PathLike, what: str = "output folder") -> Path:
    """``path`` as a :class:`~pathlib.Path` if a folder of results can be written there: it
    is a writable folder or does not exist yet, and its parent exists and is writable (the
    results are staged beside it).

    Raises:
        OutputError: it cannot (the message names ``what``, the path and the reason).
    """
    out = Path(os.fspath(path))
    if out.exists() and not out.is_dir():
        raise OutputError(f"{what} {out}: is a file, not a folder")
    _writable_parent(out.absolute(), what)
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {out}: cannot write into it (permission denied)")
    return out


@contextlib.contextmanager
def atomic_file(path: PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` (``mode`` ``"w"`` or ``"wb"``, ``kwargs`` for
    :func:`open`); when the block ends without an exception it replaces ``path``, otherwise it
    is removed and ``path`` is left as it was."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    out = Path(os.fspath(path))
    if mode == "w":
        kwargs.setdefault("encoding", "utf-8")
    fd, temp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent if str(out.parent) else ".")
    try:
        with open(fd, mode, **kwargs) as f:
            yield f
        os.chmod(temp, 0o666 & ~_umask())
        os.replace(temp, out)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temp)
        raise


def _umask() -> int:
    # The umask is only readable by setting it; set it back at once.
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def staged_outputs(path: PathLike, known: Iterable[str]) -> Iterator[Path]:
    """A new empty folder beside the folder ``path``, to write a command's files into. When
    the block ends without an exception, each file moves into ``path`` (created if need be)
    by one rename, and each name in ``known`` (the files the command can write) that was not
    written this time is removed from ``path``, so that no stale result stays beside the new
    ones; other files in ``path`` are left alone. Otherwise the new folder is removed and
    ``path`` is left as it was."""
    out = Path(os.fspath(path))
    parent = out.absolute().parent
    temp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        yield temp
        out.mkdir(exist_ok=True)
        written = {item.name for item in temp.iterdir()}
        for name in sorted(written):
            os.chmod(temp / name, 0o666 & ~_umask())
            os.replace(temp / name, out / name)
        for name in sorted(set(known) - written):
            with contextlib.suppress(FileNotFoundError):
                (out / name).unlink()
    finally:
        shutil.rmtree(temp, ignore_errors=True)
