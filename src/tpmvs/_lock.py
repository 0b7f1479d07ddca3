"""An exclusive lock on an output folder, so two runs never write one folder at once.

``with folder_lock(out):`` holds an advisory ``fcntl.flock`` on the hidden file
``<parent>/.<name>.lock`` beside the folder. Why ``flock`` rather than a lock
file whose mere existence means "busy":

- the kernel drops the lock when its process ends, however it ends (Ctrl-C,
  ``kill -9``, out-of-memory kill, power loss of the process): a crashed run
  never leaves a stale lock, and no guess about whether a recorded pid is still
  alive (or is another host's pid, or a recycled one) is needed;
- it is per file, so any number of runs on distinct folders (``tpmvs batch``
  cells) run side by side.

The lock file sits *beside* the folder, not inside it, because scene writers
build a scene in a hidden sibling and swap it into place (``data.writer``):
a lock file inside would be swapped away with the old folder. It records the
pid, host and start time of the holder for the error message only. It is
removed on release; the inode check in :func:`_acquire` makes that safe
against a second process that opened the file just before the unlink.

Locks are re-entrant within one thread (``run_benchmark`` holds OUT while
``reconstruct`` and ``evaluate_run`` lock folders inside it, and ``demo`` runs
them in sequence). Where ``fcntl`` is missing (Windows) no lock is taken.
On network file systems ``flock`` is as reliable as the server's locking.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from tpmvs._atomic import make_parent
from tpmvs.errors import SceneError

try:
    import fcntl
except ImportError:  # Windows: no advisory locks
    fcntl = None  # type: ignore[assignment]

_held: dict[Path, tuple[int, int, int]] = {}  # lock path -> (thread id, fd, depth)
_guard = threading.Lock()


def lock_path(folder: str | os.PathLike) -> Path:
    """The lock file of ``folder``: ``<parent>/.<name>.lock`` (absolute)."""
    folder = Path(os.path.abspath(folder))
    return folder.parent / f".{folder.name}.lock"


def _holder(path: Path) -> str:
    try:
        text = path.read_text(errors="replace").strip()
    except OSError:
        text = ""
    return f" ({text})" if text else ""


def _acquire(path: Path, folder: Path) -> int:
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise SceneError(folder, f"cannot create its lock file {path} ({e.strerror})") from e
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise SceneError(
                folder,
                f"is in use by another tpmvs process{_holder(path)}; wait for it to finish or "
                "choose another folder",
            ) from None
        except OSError as e:
            os.close(fd)
            raise SceneError(folder, f"cannot lock {path} ({e.strerror})") from e
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the previous holder unlinked the file we opened: retry
    note = f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%H:%M:%S')}"
    with contextlib.suppress(OSError):  # only the message needs it (a full disk may refuse)
        os.ftruncate(fd, 0)
        os.write(fd, note.encode())
    return fd


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold the exclusive lock of ``folder`` for the ``with`` block.

    The folder itself need not exist; its parent is created.

    Yields:
        The lock file's path.

    Raises:
        SceneError: naming ``folder`` if another process holds the lock (with its
            pid, host and start time), or if the lock file cannot be made.
    """
    path = lock_path(folder)
    folder = Path(folder)
    if fcntl is None:
        yield path
        return
    me = threading.get_ident()
    with _guard:
        held = _held.get(path)
        if held is not None and held[0] == me:
            _held[path] = (me, held[1], held[2] + 1)
            fd = None
        else:
            make_parent(path)  # SceneError naming a file in the way, if one is
            fd = _acquire(path, folder)
            _held[path] = (me, fd, 1)
    try:
        yield path
    finally:
        with _guard:
            tid, fd, depth = _held[path]
            if depth > 1:
                _held[path] = (tid, fd, depth - 1)
            else:
                del _held[path]
                with contextlib.suppress(OSError):
                    os.unlink(path)
                os.close(fd)


def locks_folder(param: str) -> Callable[[Callable], Callable]:
    """Decorator: the function holds :func:`folder_lock` on its argument ``param``
    (the output folder) for its whole call; no lock where that argument is None."""

    def decorate(fn: Callable) -> Callable:
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def locked(*args, **kwargs):
            folder = sig.bind(*args, **kwargs).arguments.get(param)
            if folder is None:
                return fn(*args, **kwargs)
            with folder_lock(folder):
                return fn(*args, **kwargs)

        return locked

    return decorate


__all__ = ["folder_lock", "lock_path", "locks_folder"]
