"""A torn or rotten store file (pyflow.store.integrity): a task file cut short, flipped
bytes in an array, an attribute changed, a damaged checkpoint segment.  Each is injected
into a real file; the outcome: detected and never read as data, named by the reader and
by `check` (exit code 1), and a rerun of the same command computes what was lost, the
store then equal bit for bit to one never damaged.  Stores without checksums (written
before them) still open and check as unverified."""
import os
import signal
import time

import h5py
import numpy as np
import pytest

from pyflow import store

from ensemble_runs import (TINY, start_and_wait_for_checkpoint, assert_same, copy_store,
                           long_reference, run_cli, task_arrays)  # noqa: F401


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("integrity")
    (d / "tiny.toml").write_text(TINY)
    r = run_cli(["tiny.toml", "-o", "ref.h5"], np_=1, cwd=d)
    assert r.returncode == 0, r.stderr
    return d, task_arrays(d / "ref.h5")


def _copy(d, name):
    copy_store(d / "ref.h5", d / name)
    return d / name


def _flip_in_array(f, dataset):
    """Flip one byte in the middle of the stored (chunked) bytes of `dataset` of f."""
    with h5py.File(f, "r") as fh:
        info = fh[dataset].id.get_chunk_info(0)
    with open(f, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(1)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes([b[0] ^ 0x5A]))


def test_every_array_is_checksummed_and_a_fresh_store_checks_clean(tiny):
    d, _ = tiny
    with h5py.File(store.parts_dir(d / "ref.h5") / "task_c0000_r0000.h5") as fh:
        arrays = []
        fh.visititems(lambda n, o: arrays.append(o) if isinstance(o, h5py.Dataset) else None)
        full = [a for a in arrays if a.size > 0 and a.ndim >= 1]
        assert full and all(a.fletcher32 for a in full)
        assert store.layout.DIGEST in fh["task"].attrs
    r = run_cli(["check", "ref.h5"], cwd=d)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "every file intact" in r.stdout and "task: 6 file(s), 0 damaged" in r.stdout


@pytest.mark.mpi
@pytest.mark.parametrize("damage", ["truncated", pytest.param("flipped", marks=pytest.mark.slow),
                                    pytest.param("attribute", marks=pytest.mark.slow)])
def test_a_damaged_task_file_is_named_checked_and_recomputed(tiny, damage):
    d, ref = tiny
    out = _copy(d, f"{damage}.h5")
    f = store.parts_dir(out) / "task_c0001_r0001.h5"
    if damage == "truncated":
        os.truncate(f, f.stat().st_size // 2)
    elif damage == "flipped":
        _flip_in_array(f, "task/traces/e_pair")
    else:                                 # a value changed on a bad copy: arrested <-> not
        with h5py.File(f, "r+") as fh:
            st = fh["task"].attrs["status"]
            fh["task"].attrs["status"] = "flowing" if st != "flowing" else "arrested"
    # the reader names the task, never returns the damaged data
    with pytest.raises(store.DamagedFile, match="c0001_r0001"):
        with store.open(out) as ens:
            for rec in ens:
                rec.traces
    # check names it and fails; with --set-aside it drops it from the store
    r = run_cli(["check", out.name], cwd=d)
    assert r.returncode == 1 and "damaged task:" in r.stdout and "task_c0001_r0001.h5" \
        in r.stdout and "task: 6 file(s), 1 damaged" in r.stdout, r.stdout
    if damage == "flipped":              # the arrays are only verified when read: check
        # a rerun before that finds it in its closing report: said, exit 4, no hang
        # (on two ranks: a rank left in the final barrier would wait forever)
        r = run_cli(["tiny.toml", "-o", out.name], np_=2, cwd=d)
        assert r.returncode == 4 and "check " in r.stderr and "--set-aside" in r.stderr, \
            (r.returncode, r.stderr)
        r = run_cli(["check", out.name, "--set-aside"], cwd=d)
        assert r.returncode == 1 and "set aside 1 file(s)" in r.stdout, r.stdout
        assert (f.parent / (f.name + ".damaged")).exists() and not f.exists()
        with store.open(out) as ens:
            assert len(ens) == 5
    # the same command again computes it; the store is the undamaged one, bit for bit
    r = run_cli(["tiny.toml", "-o", out.name], np_=1, cwd=d)
    assert r.returncode == 0, r.stderr
    if damage != "flipped":
        assert "task_c0001_r0001.h5 is damaged" in r.stderr and "runs again from its " \
            "start" in r.stderr, r.stderr
    assert_same(ref, task_arrays(out))
    assert run_cli(["check", out.name], cwd=d).returncode == 0


@pytest.mark.slow
def test_a_damaged_checkpoint_resumes_from_the_last_intact_segment(long_reference):
    """SIGKILL in flight, then flipped bytes in the newest segment of a task with two
    or more: the rerun sets that segment aside, continues from the one before, and
    the store equals the uninterrupted run's bit for bit."""
    d, ref = long_reference
    p = start_and_wait_for_checkpoint(d, "ckdamage.h5")
    parts = store.parts_dir(d / "ckdamage.h5")
    t0 = time.time()
    while time.time() - t0 < 120:
        segs = {}
        for f in parts.glob("ckpt_*.h5"):
            segs.setdefault(f.name.split(".")[0], []).append(f)
        many = [sorted(v) for v in segs.values() if len(v) >= 2]
        if many:
            break
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGKILL)
    p.communicate(timeout=60)
    segs = {}
    for f in parts.glob("ckpt_*.h5"):
        segs.setdefault(f.name.split(".")[0], []).append(f)
    many = [sorted(v) for v in segs.values() if len(v) >= 2]
    assert many, "no task had two checkpoint segments when killed"
    last = many[0][-1]
    _flip_in_array(last, "state/x")
    r = run_cli(["check", "ckdamage.h5"], cwd=d)
    assert r.returncode == 1 and "damaged checkpoint:" in r.stdout, r.stdout
    r = run_cli(["long.toml", "-o", "ckdamage.h5"], np_=1, cwd=d)
    assert r.returncode == 0, r.stderr
    assert f"{last.name} is damaged" in r.stderr and "last intact checkpoint" in r.stderr
    assert_same(ref, task_arrays(d / "ckdamage.h5"))


def _strip_checksums(src, dst):
    """A copy of an HDF5 file as written before checksums: every dataset rewritten
    without filters, every digest attribute gone."""
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        def copy(ga, gb):
            for k, v in ga.attrs.items():
                if k != store.layout.DIGEST:
                    gb.attrs[k] = v
            for name, obj in ga.items():
                if isinstance(obj, h5py.Group):
                    copy(obj, gb.create_group(name))
                else:
                    ds = gb.create_dataset(name, data=obj[()], dtype=obj.dtype)
                    for k, v in obj.attrs.items():
                        if k != store.layout.DIGEST:
                            ds.attrs[k] = v
        copy(a, b)


def test_a_store_without_checksums_still_opens_and_checks_unverified(tiny, tmp_path):
    d, ref = tiny
    old = tmp_path / "old.h5"
    copy_store(d / "ref.h5", old)
    for f in store.parts_dir(old).glob("task_*.h5"):
        _strip_checksums(f, f.with_suffix(".tmp"))
        os.replace(f.with_suffix(".tmp"), f)
    store.merge(old, rewrite=True)                       # the index stays as it was
    with h5py.File(store.parts_dir(old) / "task_c0000_r0000.h5") as fh:
        assert not fh["task/traces/t"].fletcher32
    assert_same(ref, task_arrays(old))
    r = run_cli(["check", str(old)], cwd=tmp_path)
    assert r.returncode == 0 and "6 without checksums" in r.stdout, r.stdout
