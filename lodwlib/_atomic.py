"""Atomic file publication and exclusive locks (internal; no third-party imports).

Every file lodwlib writes goes through :func:`atomic_path`: the content is
written to a temporary name in the destination folder, fsynced, renamed over
the destination with :func:`os.replace` and the folder is fsynced, so the
destination only ever holds the old or the new complete file, whenever the
process is killed.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

from .errors import LodwError

__all__ = ["TEMP_MARK", "atomic_path", "exclusive_lock", "fsync_path", "remove_stale_temps", "temp_path"]

#: Marker in the names of temporary files (``<name>.tmp-<pid>`` or ``.<name>.tmp-<pid>``).
TEMP_MARK = ".tmp-"


def fsync_path(path: str) -> None:
    """fsync a file, or a folder (its entry list, after a rename)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temp_path(path: str, hidden: bool = False) -> str:
    """Temporary name for ``path`` in the same folder (``hidden``: a dot file)."""
    folder, name = os.path.split(os.path.abspath(path))
    return os.path.join(folder, f"{'.' if hidden else ''}{name}{TEMP_MARK}{os.getpid()}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], hidden: bool = False) -> Iterator[str]:
    """Yield a temporary path to write; on success publish it at ``path`` durably.

    On an exception the temporary file is removed and ``path`` is untouched.
    """
    path = os.path.abspath(os.fspath(path))
    tmp = temp_path(path, hidden)
    try:
        yield tmp
        fsync_path(tmp)
        os.replace(tmp, path)
        fsync_path(os.path.dirname(path))
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def remove_stale_temps(folder: str, name: str | None = None) -> int:
    """Delete temporary files left in ``folder`` by killed writers (of ``name`` only, if given)."""
    removed = 0
    for entry in os.listdir(folder):
        if TEMP_MARK not in entry:
            continue
        if name is not None and entry.lstrip(".").split(TEMP_MARK)[0] != name:
            continue
        full = os.path.join(folder, entry)
        if os.path.isfile(full):
            os.unlink(full)
            removed += 1
    return removed


@contextlib.contextmanager
def exclusive_lock(path: str, what: str, error: type[LodwError] = LodwError) -> Iterator[None]:
    """Hold an exclusive, non-blocking ``flock`` on ``path`` (created if needed), removed on release.

    Raises
    ------
    error
        Another process holds it (``what`` names the resource in the message).
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no locking
            fcntl = None  # type: ignore[assignment]
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                raise error(f"another process is writing {what} (lock {path!r} is held)") from exc
        try:
            yield
        finally:
            # unlinking while still holding the lock is safe: a newcomer either opened the old
            # file (its flock fails until we close) or creates a new one after we are done
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
    finally:
        os.close(fd)
