"""Locks that hold across processes and across threads of one process, on Linux, macOS and
Windows (where live Kinect v2 capture runs).

A lock is a file beside what it guards (`labels.csv` is guarded by `.labels.csv.lock`). Across
processes it is taken with the `filelock` package (flock on POSIX, msvcrt.locking on Windows);
inside one process a threading.RLock per lock file comes first, so two threads of one server
exclude each other too, and a thread may take the same lock again while it holds it.

    with locked(session_dir / "labels.csv"):
        ...read, modify, write...
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
from pathlib import Path

from reach.core.errors import ReachError

DEFAULT_TIMEOUT_S = 60.0

_registry_guard = threading.Lock()
_thread_locks: dict[str, threading.RLock] = {}
_held = threading.local()


class LockTimeout(ReachError):
    """Another process or thread held a lock for longer than we were willing to wait."""


def lock_path(guarded) -> Path:
    """The lock file for `guarded`: a hidden file beside it."""
    guarded = Path(guarded)
    return guarded.parent / f".{guarded.name}.lock"


def _refused_link(path: Path, exc: OSError) -> ReachError | None:
    """A lock file that is a symbolic link is never followed (filelock opens it O_NOFOLLOW and
    the OS answers ELOOP); say so in one line instead of passing the bare OSError on."""
    if exc.errno == errno.ELOOP:
        return ReachError(f"{path}: the lock file is a symbolic link; refusing to follow it "
                          "(remove the link and retry)")
    return None


def _thread_lock(key: str) -> threading.RLock:
    with _registry_guard:
        lock = _thread_locks.get(key)
        if lock is None:
            lock = _thread_locks[key] = threading.RLock()
        return lock


def _depths() -> dict:
    if not hasattr(_held, "depth"):
        _held.depth = {}
    return _held.depth


@contextlib.contextmanager
def locked(guarded, timeout: float = DEFAULT_TIMEOUT_S, what: str | None = None):
    """Hold the lock for `guarded` (a path) for the block. Re-entrant within one thread.
    Raises LockTimeout naming the path after `timeout` seconds."""
    import filelock

    path = lock_path(guarded)
    key = os.path.abspath(path)
    tlock = _thread_lock(key)
    if not tlock.acquire(timeout=timeout):
        raise LockTimeout(f"{guarded}: {what or 'locked'} by another thread for over {timeout:.0f} s")
    depth = _depths()
    try:
        if depth.get(key, 0) == 0:
            path.parent.mkdir(parents=True, exist_ok=True)
            flock = filelock.FileLock(str(path), timeout=timeout, thread_local=False)
            try:
                flock.acquire()
            except filelock.Timeout:
                raise LockTimeout(f"{guarded}: {what or 'locked'} by another process for over "
                                  f"{timeout:.0f} s (lock file {path})") from None
            except OSError as exc:
                raise _refused_link(path, exc) or exc from None
            depth[key] = 1
            try:
                yield
            finally:
                depth[key] = 0
                flock.release()
        else:
            depth[key] += 1
            try:
                yield
            finally:
                depth[key] -= 1
    finally:
        tlock.release()


@contextlib.contextmanager
def exclusive(guarded, what: str):
    """Hold the lock for `guarded` without waiting: a second holder fails at once with a
    message (for a run folder that one `reach train` owns while it runs)."""
    import filelock

    path = lock_path(guarded)
    key = os.path.abspath(path)
    tlock = _thread_lock(key)
    if not tlock.acquire(blocking=False):
        raise LockTimeout(f"{guarded}: {what}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        flock = filelock.FileLock(str(path), timeout=0, thread_local=False)
        try:
            flock.acquire()
        except filelock.Timeout:
            raise LockTimeout(f"{guarded}: {what}") from None
        except OSError as exc:
            raise _refused_link(path, exc) or exc from None
        try:
            yield
        finally:
            flock.release()
    finally:
        tlock.release()


__all__ = ["DEFAULT_TIMEOUT_S", "LockTimeout", "lock_path", "locked", "exclusive"]
