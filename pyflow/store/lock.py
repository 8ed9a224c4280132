"""One writer per store: an exclusive lock on OUT.h5.lock held by rank 0 for a whole run.

fcntl (POSIX record) locks are released by the kernel when the holder dies, so a lock
left by a killed job is never stale in the lock itself; the file's text only names the
last holder (host, pid, start time) for the error message.
"""
from __future__ import annotations

import datetime as _dt
import fcntl
import os
import platform
from pathlib import Path

__all__ = ["StoreLocked", "StoreLock", "acquire", "lock_path"]


class StoreLocked(RuntimeError):
    """Another run holds the store (the message names the holder)."""


def lock_path(out) -> Path:
    return Path(str(out) + ".lock")


class StoreLock:
    def __init__(self, fd: int, path: Path):
        self.fd, self.path = fd, path

    def release(self) -> None:
        if self.fd >= 0:
            fcntl.lockf(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = -1


def acquire(out) -> StoreLock:
    """Take the lock of store `out` or raise StoreLocked naming the holder."""
    path = lock_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise StoreLocked(f"{out} is being written by another run ({holder}); wait for it "
                          f"to finish or stop it (lock file {path})") from None
    now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    text = f"host {platform.node()}, pid {os.getpid()}, started {now}\n".encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, text, 0)
    return StoreLock(fd, path)
