"""A full disk, for real: a small tmpfs (mounted here as root, as the CI runs) filled to
leave room for a chosen number of the store's files, so that the disk fills while a
task file, a checkpoint segment or the index rewrite is written.  The run stops with one
line (the file, the space it needs, what to do) and exit code 4, leaves no temporary,
every file already in the store stays intact (check), and after space is freed the same
command completes the store bit for bit as an uninterrupted run made it."""
import shutil
import subprocess
import time

import pytest

from ensemble_runs import TINY, assert_same, run_cli, task_arrays

PAGE = 4096
NO_CKPT = TINY.replace("checkpoint_every = 100.0", "checkpoint_every = 400.0")


def _pages(n: int) -> int:
    return -(-n // PAGE) * PAGE


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Uninterrupted stores of both configs, and the sizes of their files."""
    d = tmp_path_factory.mktemp("disk_ref")
    out = {}
    for name, text in (("ckpt", TINY), ("plain", NO_CKPT)):
        (d / f"{name}.toml").write_text(text)
        r = run_cli([f"{name}.toml", "-o", f"{name}.h5"], np_=1, cwd=d)
        assert r.returncode == 0, r.stderr
        parts = sorted((d / f"{name}.h5.parts").glob("task_*.h5"))
        out[name] = (task_arrays(d / f"{name}.h5"), (d / f"{name}.h5").stat().st_size,
                     [f.stat().st_size for f in parts])
    return out


@pytest.fixture
def tmpfs(tmp_path):
    m = tmp_path / "disk"
    m.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(m)], check=True)
    yield m
    for _ in range(50):              # the ranks of an aborted run may hold it a moment
        if subprocess.run(["umount", str(m)], capture_output=True).returncode == 0:
            return
        time.sleep(0.2)
    subprocess.run(["umount", "-l", str(m)], check=True)


def _leave(m, room: int) -> None:
    """Fill the tmpfs so that `room` bytes (whole pages) stay free."""
    free = shutil.disk_usage(m).free
    (m / "filler").write_bytes(b"\0" * (free - room))
    assert abs(shutil.disk_usage(m).free - room) < PAGE


@pytest.mark.mpi
@pytest.mark.parametrize("where,np_", [("task file", 1),
                                      pytest.param("checkpoint", 2, marks=pytest.mark.slow),
                                      pytest.param("index", 1, marks=pytest.mark.slow)])
def test_a_full_disk_stops_cleanly_and_the_rerun_completes_bit_for_bit(reference, tmpfs,
                                                                       where, np_):
    name = "ckpt" if where == "checkpoint" else "plain"
    ref, index_size, task_sizes = reference[name]
    (tmpfs / "c.toml").write_text(TINY if name == "ckpt" else NO_CKPT)
    # the lock file, the index, and the in-flight record (with its replacement's page)
    base = PAGE + _pages(index_size) + 2 * PAGE
    room = {"task file": base + _pages(task_sizes[0]) + PAGE,       # one task file fits
            "checkpoint": base + PAGE,                              # no segment fits
            "index": base + sum(_pages(s) for s in task_sizes) + PAGE}[where]
    _leave(tmpfs, room)
    r = run_cli(["c.toml", "-o", "s.h5"], np_=np_, cwd=tmpfs)
    assert r.returncode == 4, (r.returncode, r.stderr)
    # (the MPI launcher may add lines of its own after the abort)
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("pyflow.ensemble: error:")]
    assert len(err) == 1 and "no space left on the file system" in err[0], r.stderr
    assert "free space and rerun the same command to resume" in err[0]
    assert "Traceback" not in r.stderr
    want = {"task file": "task_c", "checkpoint": "ckpt_c", "index": "s.h5 ("}[where]
    assert f"while writing {want}" in err[0], err[0]
    assert not list(tmpfs.rglob("*.tmp*")), list(tmpfs.rglob("*"))
    check = run_cli(["check", "s.h5"], cwd=tmpfs)             # what is there is intact
    assert check.returncode == 0 and "0 damaged" in check.stdout, check.stdout
    if where == "index":                                      # every task file made it
        assert len(list((tmpfs / "s.h5.parts").glob("task_*.h5"))) == len(task_sizes)
    (tmpfs / "filler").unlink()
    r = run_cli(["c.toml", "-o", "s.h5"], np_=1, cwd=tmpfs)
    assert r.returncode == 0, r.stderr
    assert_same(ref, task_arrays(tmpfs / "s.h5"))
