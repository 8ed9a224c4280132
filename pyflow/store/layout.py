"""The HDF5 layout of an ensemble store (docs/store.md): names, paths, atomic files.

Schema "pyflow.ensemble", version 2:

    OUT.h5                     the index: attrs schema, schema_version, provenance;
                               dataset config (the TOML text); group tasks/ with one
                               external link per finished task -> its file below
    OUT.h5.parts/
      task_<id>.h5             one finished task, group /task (written once, never
                               rewritten: attrs, traces/, snapshots/, final/)
      search.h5                a drive search's decisions (dataset `lines`, JSON; only
                               in a searched store; rewritten after every probe)
      ckpt_<id>.<seq>.h5       checkpoint segments of a task in flight: each holds the
                               samples and snapshots taken since the previous segment
                               and the full (O(N)) state to continue from

Version 1 (pyflow 0.1 before this layout) embedded every task group in OUT.h5 and
kept one whole-history checkpoint file ckpt_<id>.h5; both are still read.

Every file is written under a temporary name, fsynced and renamed into place, so a
kill at any moment leaves each file as it was or complete.

Integrity (files written from schema 2 on by this version; earlier files read as before,
unverified): every array of one or more elements is stored with HDF5's fletcher32
checksum, so a flipped byte fails its read; the attributes of a task, checkpoint, index
and search file, and each text dataset, carry a SHA-256 digest (attribute
`pyflow_digest`) of their values, checked when read.  pyflow.store.integrity verifies a
whole store (`python -m pyflow.ensemble check OUT.h5`).
"""
from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import re
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

SCHEMA = "pyflow.ensemble"
SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)
H5PY_VERSION = h5py.__version__          # for the provenance of every store
TASK_ID = re.compile(r"^c(\d{4,})_r(\d{4,})$")

__all__ = ["SCHEMA", "SCHEMA_VERSION", "READABLE_VERSIONS", "StoreError", "DamagedFile",
           "StoreFull", "no_space",
           "task_id", "parts_dir", "task_file", "segment_file", "search_file",
           "running_file", "atomic",
           "text", "DIGEST", "digest_of", "seal", "verify_attrs", "checksum_options"]

#: the attribute that holds the SHA-256 digest of an object's other attributes (or of a
#: text dataset's value)
DIGEST = "pyflow_digest"


class StoreError(RuntimeError):
    """A file that is not a readable pyflow store, or a store that is inconsistent."""


class DamagedFile(StoreError):
    """A store file that fails its checksum, is truncated or cannot be parsed: never
    read as data.  .file names it."""

    def __init__(self, file, why: str):
        self.file = Path(file)
        super().__init__(f"{file} is damaged ({why})")


class StoreFull(StoreError):
    """The file system of the store ran out of space while a file was written: that
    file was not written (its temporary is removed), every other file is intact."""

    def __init__(self, path, need: int | None = None):
        path = Path(path)
        try:
            free = shutil.disk_usage(path.parent).free
        except OSError:
            free = None
        need_s = f"it needs {need / 1e6:.3g} MB, " if need else ""
        free_s = f"{free / 1e6:.3g} MB free" if free is not None else "free space unknown"
        super().__init__(
            f"no space left on the file system of {path.parent} while writing {path.name} "
            f"({need_s}{free_s}); it was not written, and every file already in the store "
            "is intact: free space and rerun the same command to resume")


def no_space(exc: BaseException) -> bool:
    """Whether an OS or HDF5 error is a full file system (HDF5 reports it in the text
    of a RuntimeError or OSError: 'errno = 28', 'No space left on device')."""
    if getattr(exc, "errno", None) in (errno.ENOSPC, errno.EDQUOT):
        return True
    t = str(exc)
    return ("No space left on device" in t or "errno = 28" in t or "Disk quota exceeded" in t
            or "errno = 122" in t)


def _plain(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()] if v.dtype.kind in "SOU" else v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def digest_of(attrs) -> str:
    """SHA-256 of a mapping's values (DIGEST itself left out), the same for the values
    as written and as h5py reads them back (numpy scalars and arrays, bytes)."""
    plain = {k: _plain(v) for k, v in attrs.items() if k != DIGEST}
    return hashlib.sha256(json.dumps(plain, sort_keys=True).encode()).hexdigest()


def seal(obj) -> None:
    """Record the digest of an HDF5 object's attributes (a text dataset: with its value
    under the key 'value') as its DIGEST attribute."""
    obj.attrs[DIGEST] = digest_of(_sealed_items(obj))


def _sealed_items(obj) -> dict:
    items = dict(obj.attrs)
    if isinstance(obj, h5py.Dataset) and obj.dtype.kind == "O":
        items["value"] = obj.asstr()[()] if obj.shape == () else list(obj.asstr()[()])
    return items


def verify_attrs(obj, file) -> None:
    """DamagedFile when obj's DIGEST does not match its attributes (and text value);
    objects written before digests existed pass unverified."""
    if DIGEST in obj.attrs and text(obj.attrs[DIGEST]) != digest_of(_sealed_items(obj)):
        raise DamagedFile(file, f"the attributes of {obj.name} fail their checksum")


def checksum_options(data) -> dict:
    """create_dataset options: fletcher32 (chunked) for arrays of one or more numbers."""
    a = np.asarray(data)
    if a.ndim >= 1 and a.size > 0 and a.dtype.kind in "biuf":
        return {"fletcher32": True, "chunks": True}
    return {}


def task_id(cell: int, realization: int) -> str:
    """The one spelling of a task's id: c<cell>_r<realization>, four digits at least."""
    return f"c{cell:04d}_r{realization:04d}"


def parts_dir(path) -> Path:
    return Path(str(path) + ".parts")


def task_file(path, tid: str) -> Path:
    return parts_dir(path) / f"task_{tid}.h5"


def search_file(path) -> Path:
    return parts_dir(path) / "search.h5"


def running_file(path) -> Path:
    """Which rank holds which task while a run goes on (JSON; removed at a clean end)."""
    return parts_dir(path) / "running.json"


def segment_file(path, tid: str, seq: int) -> Path:
    return parts_dir(path) / f"ckpt_{tid}.{seq:06d}.h5"


def text(value) -> str:
    """An HDF5 string attribute or dataset value as str."""
    return value.decode() if isinstance(value, bytes) else str(value)


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic(path, need: int | None = None):
    """Build an HDF5 file in memory (HDF5's core driver), then write its image under a
    temporary name, fsync and rename it into place (the rename made durable too); the
    temporary is removed on failure.  HDF5 itself never writes to the disk, so a full
    file system is a plain OSError from os.write, raised as StoreFull (HDF5 left to
    meet it in its own writes cannot close the file and its library state breaks)."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    fh = h5py.File(f"{tmp}.image", "w", driver="core", backing_store=False)
    try:
        yield fh
        fh.flush()
        image = fh.id.get_file_image()
    finally:
        fh.close()
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(image)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        _fsync_path(path.parent)
    except OSError as exc:
        if no_space(exc):
            if tmp.exists():
                tmp.unlink()                  # first: the message says what is free
            raise StoreFull(path, len(image)) from None
        raise
    finally:
        if tmp.exists():
            tmp.unlink()
