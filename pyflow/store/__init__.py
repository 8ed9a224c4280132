"""The ensemble store: the HDF5 layout (layout), its writer (writer) and its typed
reader (reader), the one-writer lock (lock), the integrity check (integrity).  No other module knows an HDF5 path.

    from pyflow import store
    with store.open("OUT.h5") as ens:
        rec = ens["c0000_r0000"]; rec.params, rec.status, rec.traces, rec.snapshots

docs/store.md describes the layout and the API.
"""
from .integrity import FileCheck, check_file, check_store, set_aside, set_aside_damaged
from .layout import (H5PY_VERSION, READABLE_VERSIONS, SCHEMA, SCHEMA_VERSION, DamagedFile,
                     StoreError, StoreFull, parts_dir, task_id)
from .reader import (Ensemble, FinalState, SearchLine, SearchProbe, Snapshots, TaskRecord,
                     TRACE_NAMES, open)
from .writer import (clear_running, create, drop_checkpoint, merge, read_checkpoint,
                     read_running, remove, write_checkpoint, write_running, write_search,
                     write_task)

__all__ = ["H5PY_VERSION", "SCHEMA", "SCHEMA_VERSION", "READABLE_VERSIONS", "StoreError",
           "DamagedFile", "StoreFull", "FileCheck", "check_file", "check_store", "set_aside",
           "set_aside_damaged", "task_id",
           "parts_dir", "open", "open_ensemble", "Ensemble", "TaskRecord", "Snapshots",
           "FinalState", "SearchLine", "SearchProbe", "TRACE_NAMES", "create", "write_task",
           "write_checkpoint", "write_search",
           "read_checkpoint", "drop_checkpoint", "merge", "remove", "stored_config",
           "write_running", "read_running", "clear_running"]


def open_ensemble(path) -> Ensemble:
    """The reader (the name of pyflow 0.1; same as open)."""
    return Ensemble(path)


def stored_config(path) -> str:
    """The TOML text a store was run with."""
    with Ensemble(path) as ens:
        return ens.config_text
