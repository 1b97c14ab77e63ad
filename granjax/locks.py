"""One writer per output: a lock file ``PATH.lock`` beside each file or checkpoint a run writes.

The lock file records its owner (pid, host, start time, command line) and the
owner holds an exclusive ``flock`` on it while it runs. The kernel drops that
lock when the owner exits, however it exits, so a second run on the same
output finds the lock held and refuses, while a lock left by a run that was
killed (kill -9, a crash, a power cut) is stale: on the host that wrote it, a
stale lock is taken over with a :class:`StaleLockWarning`. A lock written on
another host cannot be checked from here (its flock does not reach this
kernel on every network file system); it is refused with the command that
clears it. The lock file is deleted when its owner finishes.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import socket
import sys
import warnings

from .errors import InputError

try:
    import fcntl
except ImportError:  # no flock: liveness from the recorded pid alone
    fcntl = None

SUFFIX = ".lock"


class StaleLockWarning(UserWarning):
    """A lock left by a run that no longer runs was taken over."""


def lock_path(path) -> str:
    """The lock file of ``path``."""
    return os.fspath(path) + SUFFIX


@contextlib.contextmanager
def hold(*paths):
    """Hold the lock of each of ``paths`` (None entries skipped) while the block
    runs; raise :class:`InputError` if another live run holds one."""
    held = []
    try:
        for path in dict.fromkeys(os.path.abspath(os.fspath(p)) for p in paths if p is not None):
            held.append(_acquire(path))
        yield
    finally:
        for fd, name in reversed(held):
            _release(fd, name)


def _owner() -> dict:
    return dict(pid=os.getpid(), host=socket.gethostname(),
                started=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                command=" ".join(sys.argv) or "python")


def _describe(owner: dict) -> str:
    return (f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')}, since {owner.get('started', '?')}: "
            f"{owner.get('command', '?')}")


def _read(fd: int) -> dict:
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 1 << 16).decode(errors="replace")
    if not text.strip():
        return {}
    try:
        owner = json.loads(text)
    except json.JSONDecodeError:
        return dict(command=f"unreadable lock file ({text[:40]!r})")
    return owner if isinstance(owner, dict) else {}


def _alive_here(pid) -> bool:
    """Whether process ``pid`` runs on this host (a pid that may be signalled, or one we may not signal)."""
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def refuse_if_held(path) -> None:
    """Raise :class:`InputError` if a live run holds the lock of ``path``;
    changes nothing."""
    path = os.path.abspath(os.fspath(path))
    try:
        fd = os.open(lock_path(path), os.O_RDWR)
    except OSError:
        return
    try:
        _refuse_if_live(path, fd, _try_flock(fd))
    finally:
        os.close(fd)


def _refuse_if_live(path: str, fd: int, locked: bool | None) -> dict:
    """The lock file's owner, after refusing if that owner is a live run."""
    owner = _read(fd)
    if locked is False or (locked is None and owner and owner.get("host") == socket.gethostname()
                           and owner.get("pid") != os.getpid() and _alive_here(owner.get("pid"))):
        raise InputError(
            f"{path}: in use by another granjax run ({_describe(owner)}); wait for it to end or write "
            f"somewhere else (its lock file is {lock_path(path)})")
    return owner


def _acquire(path: str) -> tuple[int, str]:
    """Open, flock and fill ``path``'s lock file; refuse if a live run holds it."""
    name = lock_path(path)
    while True:
        fd = os.open(name, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            locked = _try_flock(fd)
            if locked and not _same_file(name, fd):
                os.close(fd)  # its owner deleted it as we opened it: take the new one
                continue
            owner = _refuse_if_live(path, fd, locked)
            if owner and owner.get("host") != socket.gethostname():
                raise InputError(
                    f"{path}: locked by {_describe(owner)}; this host cannot tell whether that run is still "
                    f"alive: if it is not, delete {name} and run again")
            if owner:
                warnings.warn(f"{name}: taking over the stale lock of a run that no longer runs "
                              f"({_describe(owner)})", StaleLockWarning, stacklevel=4)
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, (json.dumps(_owner()) + "\n").encode())
            os.fsync(fd)
            return fd, name
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise


def _try_flock(fd: int) -> bool | None:
    """True: this process now holds the flock; False: another one does; None:
    the file system has no flock."""
    if fcntl is None:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError:
        return None
    return True


def _same_file(name: str, fd: int) -> bool:
    """Whether ``name`` still is the file open as ``fd``."""
    try:
        return os.stat(name).st_ino == os.fstat(fd).st_ino
    except OSError:
        return False


def _release(fd: int, name: str) -> None:
    """Delete the lock file (while still holding it, so no one takes a file
    about to vanish), then let it go."""
    with contextlib.suppress(OSError):
        if _same_file(name, fd):
            os.remove(name)
    with contextlib.suppress(OSError):
        os.close(fd)


__all__ = ["SUFFIX", "StaleLockWarning", "hold", "lock_path", "refuse_if_held"]
