"""What a run does with its output before any task starts: create the store, or
check an existing one and resume it (what the previous run held when it died, the
damaged files set aside, the config compared key by key, the seeds checked), or
extend it to a larger t_max (pyflow/ensemble/extend.py)."""
from __future__ import annotations

import sys
from pathlib import Path

from .. import store
from .config import ConfigError, EnsembleConfig, parse_config
from .extend import (check_states, difference, differs_text, extension_error,
                     extension_provenance, pending)
from .provenance import canonical, now, provenance

__all__ = ["prepare", "report_lost", "set_aside_damaged", "refusal", "check_seeds"]


def prepare(cfg: EnsembleConfig, out: Path, force: bool, MPI, size: int,
            extend: bool = False):
    """Create or check OUT.h5 (rank 0); returns (finished task ids, pending task ids:
    finished short of t_max, to continue; see pyflow/ensemble/extend.py).  With
    extend, a config that differs from the stored one only by a larger t_max replaces
    it (after every check passed: a refused extension changes nothing)."""
    if out.is_dir() or store.parts_dir(out).is_file():
        bad = out if out.is_dir() else store.parts_dir(out)
        raise ConfigError(f"-o {out}: {bad} is a {'directory' if bad.is_dir() else 'file'} "
                          f"where the store's {'index file' if bad == out else 'parts folder'} "
                          "goes; name a file such as OUT.h5 (nothing was changed)")
    if extend and cfg.search is not None:
        raise ConfigError("--extend with [search]: a searched store cannot be extended (its "
                          "drives were chosen from the verdicts at its t_max); run the "
                          "search with the larger t_max into a new -o")
    if force:
        store.remove(out)
    parts = store.parts_dir(out)
    if out.exists():
        return _resume(cfg, out, extend)
    if extend:
        raise ConfigError(f"--extend: {out} does not exist (an extension continues the runs "
                          "of an existing store)")
    if parts.exists() and any(parts.iterdir()):
        raise ConfigError(f"{parts} exists without {out}: the parts of another store's "
                          "run; use --force to start over")
    prov = provenance(MPI, size)
    prov["config_canonical"] = canonical(cfg)
    store.create(out, cfg.text, prov)
    return set(), set()


def _resume(cfg: EnsembleConfig, out: Path, extend: bool):
    """An existing store: (finished, pending) task ids, after every check."""
    new_prov = None
    report_lost(out)
    set_aside_damaged(out)
    try:
        with store.open(out) as ens:
            if str(ens.provenance.get("config_canonical", "")) != canonical(cfg):
                old = _changed_config(ens, cfg, out, extend)
                check_states(ens, cfg)
                new_prov = extension_provenance(ens, old, cfg, now())
            if cfg.search is None:
                check_seeds(ens, cfg, out)
            if new_prov is not None or "extensions" in ens.provenance:
                recs = list(ens)
                pend = {r.task_id for r in recs if pending(r, cfg)}
                finished = {r.task_id for r in recs} - pend
            else:
                pend, finished = set(), set(ens.task_ids)
    except store.DamagedFile as exc:
        raise ConfigError(f"{exc}: the index of the store cannot be trusted. Its tasks "
                          f"are in {store.parts_dir(out)} (python -m pyflow.ensemble check "
                          f"{out} lists them); restore the index from a copy, or use --force "
                          "to start over") from None
    except (OSError, store.StoreError) as exc:
        raise ConfigError(f"{out} exists but is not a readable pyflow ensemble ({exc}); "
                          "use --force to overwrite it or choose another -o") from None
    if new_prov is not None:
        store.merge(out, new_prov, config_text=cfg.text)     # one atomic rewrite
    return finished, pend


def _changed_config(ens, cfg: EnsembleConfig, out: Path, extend: bool) -> EnsembleConfig:
    """The store's config, when the run's differs from it and --extend allows the
    difference; else the refusal naming the key that differs."""
    try:
        old = parse_config(ens.config_text)
        why = extension_error(old, cfg)
    except ConfigError as exc:
        old, why = None, f"--extend: the store's config does not parse ({exc})"
    if not extend:
        raise ConfigError(refusal(out, old, cfg, why))
    if why is not None:
        raise ConfigError(why)
    return old


def report_lost(out: Path) -> None:
    """Say what the previous run held when it died without a clean stop (its in-flight
    record is still there), then drop the record."""
    rec = store.read_running(out)
    if rec is None:
        if store.layout.running_file(out).exists():
            store.clear_running(out)
        return
    ranks = rec.get("ranks", {})
    held = "; ".join(f"rank {r} held task {t}" for r, t in
                     sorted(ranks.items(), key=lambda kv: int(kv[0]))) or "no rank held a task"
    print(f"pyflow.ensemble: the previous run of {out} (pid {rec.get('pid')} on "
          f"{rec.get('host')}, last update {rec.get('updated')}) ended without a clean "
          f"stop (a rank or node lost, a kill): {held}; those tasks continue from their "
          "last checkpoints", file=sys.stderr, flush=True)
    store.clear_running(out)


def set_aside_damaged(out: Path) -> None:
    """The resume's integrity check (pyflow.store.integrity): damaged task files and
    checkpoint segments are set aside and said so; their tasks run again."""
    for c in store.set_aside_damaged(out):
        what = {"task": "the task runs again from its start",
                "checkpoint": "the task runs again from its last intact checkpoint (or "
                              "its start)",
                "search": "the search's record is rebuilt from the task files"}[c.kind]
        print(f"pyflow.ensemble: {c.file.name} is damaged ({c.problem}); set aside as "
              f"{c.file.name}.damaged: {what}", file=sys.stderr, flush=True)


def refusal(out: Path, old, cfg: EnsembleConfig, why) -> str:
    """The message for a config that differs from the store's: which key, and what to do
    (--extend for a larger t_max; for more realizations or drives a second store, pooled)."""
    if old is None:
        what = why
    elif why is None and cfg.t_max > old.t_max:
        return (f"{out} holds a different configuration: only [run] t_max = {cfg.t_max!r} "
                f"differs from the store's {old.t_max!r}: add --extend to continue the "
                "flowing runs to it")
    else:
        diff = difference(old, cfg)
        what = differs_text(diff) if diff is not None else (
            f"[run] t_max = {cfg.t_max!r} differs from the store's t_max = {old.t_max!r}")
    return (f"{out} holds a different configuration: {what}. Rerun with the config stored "
            f"in it (python -m pyflow.ensemble summary {out} --config prints it), or use "
            "--force or a new -o. To add realizations or drives, run them into a second "
            "store (-o OTHER.h5; more realizations of the same cells need another [run] "
            "seed) and pool the two: python -m pyflow.plot flow-fraction A.h5 B.h5 --pool "
            "(more realizations or other drives), python -m pyflow.results yield-drag A.h5 "
            "B.h5 (other drives)")


def check_seeds(ens, cfg: EnsembleConfig, out: Path) -> None:
    """Refuse to add runs to a store whose finished tasks were seeded otherwise than
    this version seeds them (a store made by a version with another seed rule):
    mixing the two would silently pair different initial states."""
    want = {t.task_id: (t.seed_entropy, tuple(t.seed_key)) for t in cfg.tasks()}
    for rec in ens:
        have = (rec.seed_entropy, rec.seed_spawn_key)
        if rec.task_id in want and have != want[rec.task_id]:
            raise ConfigError(
                f"{out}: task {rec.task_id} was seeded with spawn key {have[1]} but this "
                f"version seeds it with {want[rec.task_id][1]} (the seed rule changed: a "
                "cell's seed no longer depends on dt or cg_tol, see "
                "pyflow/ensemble/config.py SEED_FREE); finish this store with the version "
                "that made it, or start a new one with -o or --force")
