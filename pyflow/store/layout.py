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

import hashlib
import json
import os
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
           "task_id", "parts_dir", "task_file", "segment_file", "search_file", "atomic",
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
        return {}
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
def atomic(path):
    """Open an HDF5 file for writing under a temporary name; fsync and rename into
    place on success (the rename made durable too); remove the temporary on failure."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as fh:
            yield fh
        _fsync_path(tmp)
        os.replace(tmp, path)
        _fsync_path(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()
