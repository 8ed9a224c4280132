"""One writer per store: an exclusive lock on OUT.h5.lock held by rank 0 for a whole run.

The lock is a POSIX record lock (fcntl F_SETLK through fcntl.lockf) on the whole file:

- The kernel drops it when the holder dies, however it dies (SIGKILL, a node's
  out-of-memory killer, the end of a batch job), so a lock left by a killed job is never
  stale in the lock itself: the next run simply takes it.  The file's text (host, pid,
  start time, batch job) only names the last holder for the error message; it is
  rewritten by each new holder.
- On NFS (v3 through the lock manager, v4 natively) the server arbitrates, so a run on
  another host sees the lock too.  If the holder's *host* dies the server keeps the lock
  until the client's lease expires (NFSv4, typically 90 s) or the client reboots (NFSv3).
  A mount with `nolock` or `local_lock=all|posix` (Lustre: `localflock`) keeps locks on
  one host: acquire warns about it on stderr; a file system without locks at all is an
  error (LockUnavailable), never a silent success.
- POSIX locks belong to a process, not to a file descriptor: a second acquire in the
  same process would succeed, and closing *any* descriptor of the file drops the lock.
  So this module keeps a table of the locks its process holds, refuses a second one
  without opening the file, and read_holder answers from memory for a held lock.
  Nothing else may open OUT.h5.lock in the holding process.
- The lock file is never deleted: deleting it while a run holds it would let the next run
  lock a new file of the same name.  acquire checks, after locking, that the path still
  names the file it locked (someone may have deleted it by hand) and retries if not.
"""
from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import os
import platform
import sys
import time
from pathlib import Path

__all__ = ["StoreLocked", "LockUnavailable", "StoreLock", "acquire", "lock_path",
           "holder_record", "read_holder", "describe_holder", "mount_warning"]

_HELD: dict[tuple[int, int], dict] = {}     # (st_dev, st_ino) -> record, of the locks held here


class StoreLocked(RuntimeError):
    """Another run holds the store (the message names the holder)."""


class LockUnavailable(StoreLocked):
    """The lock cannot be taken at all (permissions, a file system without locks): a
    StoreLocked too, so that every caller refuses to write."""


def lock_path(out) -> Path:
    return Path(str(out) + ".lock")


def holder_record() -> dict:
    """Who is taking the lock: written into the lock file for the error message of others."""
    job = ""
    if os.environ.get("SLURM_JOB_ID"):
        job = f"SLURM job {os.environ['SLURM_JOB_ID']}"
    elif os.environ.get("PBS_JOBID"):
        job = f"PBS job {os.environ['PBS_JOBID']}"
    return {"host": platform.node(), "pid": os.getpid(),
            "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "user": os.environ.get("USER") or os.environ.get("LOGNAME") or str(os.getuid()),
            "job": job}


def _held_here(path) -> dict | None:
    """The record of `path`'s lock if this process holds it (without opening the file)."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return _HELD.get((st.st_dev, st.st_ino))


def read_holder(path) -> dict | None:
    """The record in a lock file (None if empty or unreadable; {"text": ...} if not ours).
    For a lock this process holds, the record in memory: opening and closing the file
    here would drop the lock."""
    mine = _held_here(path)
    if mine is not None:
        return dict(mine)
    try:
        text = Path(path).read_text(errors="replace").strip()
    except OSError:
        return None
    if not text:
        return None
    try:
        rec = json.loads(text)
        return rec if isinstance(rec, dict) else {"text": text}
    except ValueError:
        return {"text": text}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:                     # another user's live process
        return True
    return True


def describe_holder(rec: dict | None) -> str:
    """'host vm, pid 12, started ..., SLURM job 7, user u (running on this host)'."""
    if not rec:
        return "holder unknown: its record is not written yet"
    if "text" in rec:
        return rec["text"]
    parts = [f"host {rec.get('host', '?')}", f"pid {rec.get('pid', '?')}",
             f"started {rec.get('started', '?')}"]
    if rec.get("job"):
        parts.append(str(rec["job"]))
    if rec.get("user"):
        parts.append(f"user {rec['user']}")
    text = ", ".join(parts)
    if rec.get("host") == platform.node() and isinstance(rec.get("pid"), int):
        text += (" (running on this host)" if _pid_alive(rec["pid"]) else
                 " (that pid is gone on this host: the lock is held by a newer run that "
                 "has not written its record yet)")
    else:
        text += " (on another host: the lock is shared through the file system)"
    return text


def mount_warning(path, mounts: str | None = None) -> str | None:
    """A warning when `path` is on a mount whose locks other hosts do not see (`mounts`:
    the text of /proc/self/mounts, read when not given)."""
    try:
        if mounts is None:
            with open("/proc/self/mounts") as fh:
                mounts = fh.read()
    except OSError:
        return None
    real = os.path.realpath(path)
    best = ("", "", "")
    for line in mounts.splitlines():
        f = line.split()
        if len(f) >= 4:
            mnt = f[1].replace("\\040", " ")
            inside = real == mnt or real.startswith(mnt.rstrip("/") + "/")
            if inside and len(mnt) >= len(best[0]):
                best = (mnt, f[2], f[3])
    mnt, fstype, opts = best
    o = set(opts.split(","))
    local = (fstype.startswith("nfs") and ({"nolock", "local_lock=all", "local_lock=posix"} & o)) \
        or (fstype == "lustre" and "localflock" in o)
    if not local:
        return None
    return (f"{path} is on {fstype} mount {mnt} with host-local locks ({opts}): a run on "
            "another host would not see this store's lock; start every run of this store "
            "from one host")


class StoreLock:
    """A held lock; release() (or leaving a `with` block) gives it up."""

    def __init__(self, fd: int, path: Path, key, record: dict):
        self.fd, self.path, self.key, self.record = fd, path, key, record

    def release(self) -> None:
        if self.fd >= 0:
            _HELD.pop(self.key, None)
            fcntl.lockf(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = -1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def _refusal(out, path: Path) -> StoreLocked:
    rec = None
    for _ in range(20):          # a new holder writes its record right after locking: an
        rec = read_holder(path)  # empty record, or a dead pid's of this host, is the old one
        if rec and not (rec.get("host") == platform.node() and isinstance(rec.get("pid"), int)
                        and not _pid_alive(rec["pid"])):
            break
        time.sleep(0.025)
    return StoreLocked(f"{out} is being written by another run ({describe_holder(rec)}); "
                       f"nothing was changed. Wait for that run to finish or stop it, then "
                       f"rerun to resume (--force does not override this; lock file {path})")


def _open(path: Path) -> int:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise LockUnavailable(f"cannot create the lock file {path}: {exc.strerror}; the "
                              "store's folder must be writable") from None


def acquire(out) -> StoreLock:
    """Take the lock of store `out` or raise StoreLocked naming the holder.  Changes
    nothing when refused (the lock file is created if missing, never rewritten)."""
    path = lock_path(out)
    for _ in range(10):
        if _held_here(path) is not None:   # checked before opening: see the docstring
            raise StoreLocked(f"{out} is already being written by this process (pid "
                              f"{os.getpid()}); nothing was changed")
        fd = _open(path)
        st = os.fstat(fd)
        key = (st.st_dev, st.st_ino)
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EACCES, errno.EAGAIN):
                raise _refusal(out, path) from None
            raise LockUnavailable(
                f"cannot lock {path}: {exc.strerror} (errno {errno.errorcode.get(exc.errno)}): "
                "the file system does not provide POSIX locks here (NFS mounted with "
                "nolock and no lock daemon? Lustre without -o flock?); write OUT to a "
                "file system with locks") from None
        try:
            now = os.stat(path)
        except FileNotFoundError:
            now = None
        if now is None or (now.st_dev, now.st_ino) != key:
            os.close(fd)                     # deleted or replaced meanwhile: lock anew
            continue
        record = holder_record()
        text = (json.dumps(record) + "\n").encode()
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, text, 0)
            os.fsync(fd)             # other hosts (NFS) read the record from the server
        except OSError as exc:
            fcntl.lockf(fd, fcntl.LOCK_UN)
            os.close(fd)
            raise LockUnavailable(f"cannot write the lock file {path}: {exc.strerror}; "
                                  "nothing was changed: free space (or make the folder "
                                  "writable) and rerun the same command") from None
        _HELD[key] = record
        warning = mount_warning(path)
        if warning:
            print(f"pyflow: warning: {warning}", file=sys.stderr, flush=True)
        return StoreLock(fd, path, key, record)
    raise LockUnavailable(f"the lock file {path} keeps being replaced by someone else: "
                          "do not delete it while runs may be using the store")
