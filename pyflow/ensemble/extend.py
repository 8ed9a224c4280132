"""A longer t_max on an existing store: ``python -m pyflow.ensemble CONFIG.toml -o OUT.h5
--extend`` (docs/ensemble.md, "Extending t_max").

CONFIG may differ from the stored config only by a larger [run] t_max.  The index then
takes the new config (one atomic rewrite, before any task runs), and every task that
finished flowing or undecided short of the new t_max is *pending*: it continues from the
full state its finished record holds (TaskRecord.state, Simulation.get_state) with its
samples and snapshots, so that it ends with the same bits as a task run with the new
t_max from the start.  Arrested tasks stopped for good, unstable and failed ones stay as
they are.  A pending task is scheduled like an unfinished one, through the same
checkpoints, so an extension stopped by a signal resumes by rerunning the command (with
or without --extend).
"""
from __future__ import annotations

import json
import tomllib

from .. import store
from ..analysis.ensemble import FLOWING
from .config import ConfigError, EnsembleConfig
from .provenance import canonical

__all__ = ["pending", "extension_error", "difference", "differs_text", "check_states", "resume_point", "from_record"]

_RUN = ("realizations", "seed", "energy_every", "checkpoint_every", "skin", "stability",
        "cg_maxiter")


def pending(rec, cfg: EnsembleConfig) -> bool:
    """A record that finished flowing or undecided before the config's t_max: its
    extension is pending (only a store extended with --extend has such records)."""
    return rec.status in FLOWING and rec.steps < cfg.steps(rec.params, cfg.t_max)


def _snapshot_spec(cfg: EnsembleConfig) -> dict:
    """[run] snapshot_every / snapshot_times as written (the times derived from
    snapshot_every grow with t_max; the spec must not change)."""
    run = tomllib.loads(cfg.text)["run"]
    every = run.get("snapshot_every")
    times = run.get("snapshot_times")
    return {"snapshot_every": None if every is None else float(every),
            "snapshot_times": [float(t) for t in times or []]}


def _model_keys(old: EnsembleConfig, new: EnsembleConfig) -> list[str]:
    a, b = [p.to_dict() for p in old.cells], [p.to_dict() for p in new.cells]
    if len(a) == len(b):
        return sorted({k for x, y in zip(a, b) for k in x if x[k] != y.get(k)})
    return sorted(k for k in set(old.scan) | set(new.scan)
                  if old.scan.get(k) != new.scan.get(k)) or ["(the scan)"]


def difference(old: EnsembleConfig, new: EnsembleConfig):
    """(where, old value, new value) of the first key other than [run] t_max in which
    two configs differ (the [model] keys of a changed scan together), or None."""
    if (old.search is None) != (new.search is None) or \
            (old.search is not None and old.search != new.search):
        return ("[search]", None if old.search is None else vars(old.search),
                None if new.search is None else vars(new.search))
    if (old.methods, old.method_scan) != (new.methods, new.method_scan):
        return ("[run] method", list(old.methods) if old.method_scan else old.method,
                list(new.methods) if new.method_scan else new.method)
    if [p.identity() for p in old.cells] != [p.identity() for p in new.cells]:
        keys = _model_keys(old, new)

        def value(cfg):          # a scan's list, else the value every cell has
            v = [cfg.scan[k] if k in cfg.scan else getattr(cfg.cells[0], k, None)
                 for k in keys]
            return v[0] if len(v) == 1 else dict(zip(keys, v))
        return ("[model] " + ", ".join(keys), value(old), value(new))
    for key in _RUN:
        if getattr(old, key) != getattr(new, key):
            return (f"[run] {key}", getattr(old, key), getattr(new, key))
    a, b = _snapshot_spec(old), _snapshot_spec(new)
    for key in a:
        if a[key] != b[key]:
            return (f"[run] {key}", a[key], b[key])
    for table, x, y in (("arrest", vars(old.arrest), vars(new.arrest)),
                        ("monitor", old.monitor, new.monitor)):
        for key in sorted(set(x) | set(y)):
            if x.get(key) != y.get(key):
                return (f"[{table}] {key}", x.get(key), y.get(key))
    return None


def differs_text(diff) -> str:
    """'WHERE = new differs from the store's WHERE = old' of difference()'s result."""
    where, a, b = diff
    a, b = ("unset (the default)" if v is None else repr(v) for v in (a, b))
    return f"{where} = {b} differs from the store's {where} = {a}"


def extension_error(old: EnsembleConfig, new: EnsembleConfig) -> str | None:
    """Why `new` cannot extend a store made with `old` (the message names the key),
    or None: they differ at most by a larger [run] t_max."""
    if new.t_max < old.t_max:
        return (f"--extend: [run] t_max = {new.t_max!r} is below the store's t_max = "
                f"{old.t_max!r}: allowed range t_max >= {old.t_max!r} (an extension only "
                "lengthens the runs)")
    diff = difference(old, new)
    if diff is not None:
        return (f"--extend: {differs_text(diff)}; an extension may change [run] t_max only "
                "(to a larger value): start from the stored config (summary OUT.h5 --config)")
    return None


def check_states(ens, cfg: EnsembleConfig) -> set[str]:
    """The ids of the store's pending tasks under `cfg`; ConfigError if one of them
    has no stored state to continue from (a store written before records kept it)."""
    out = set()
    for rec in ens:
        if pending(rec, cfg):
            if not rec.has_state:
                raise ConfigError(
                    f"--extend: task {rec.task_id} finished {rec.status} at t = "
                    f"{rec.t_end:g} without its full final state (the store was written by "
                    "a pyflow before finished tasks kept it), so it cannot be continued bit "
                    "for bit; run the new config into a new store (-o)")
            out.add(rec.task_id)
    return out


def extension_provenance(ens, old: EnsembleConfig, new: EnsembleConfig, when: str) -> dict:
    """The header attributes an extension rewrites: the new config's meaning, the run
    not finished, and the history of extensions (JSON list)."""
    hist = json.loads(str(ens.provenance.get("extensions", "[]")) or "[]")
    hist.append({"t_max_from": old.t_max, "t_max_to": new.t_max, "started": when})
    return {"config_canonical": canonical(new), "finished": "", "extensions": json.dumps(hist)}


def from_record(rec) -> dict:
    """A finished record as the checkpoint to continue from (TaskRun.restore)."""
    tr, sn = rec.traces, rec.snapshots
    return {"state": rec.state, "traces": dict(tr), "snap_t": list(sn.t),
            "snap_pos": list(sn.positions), "snap_img": list(sn.image),
            "snap_img_y": list(sn.image_y), "checked": len(tr["t"]),
            "wall_seconds": rec.wall_seconds, "seq": 0, "from_record": True}


def resume_point(out, task, pend: set) -> dict | None:
    """Where a task continues: its checkpoint, else (a pending task) its finished
    record, else None (from the start)."""
    ck = store.read_checkpoint(out, task)
    if ck is not None or task.task_id not in pend:
        return ck
    with store.open(out) as ens:
        return from_record(ens[task.task_id])
