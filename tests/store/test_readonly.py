"""Read-only and foreign stores: a store on a read-only file system (a real read-only
bind mount, made as root as the CI runs) and a store copied elsewhere without its lock
file are read by summary, tasks, check, the figures and the export without writing
anything; writing into the read-only one is refused at once, before any compute,
with a clear line."""
import shutil
import subprocess
import sys

import pytest

from ensemble_runs import TINY, run_cli, store_bytes


def _mount_ro(src, dst):
    dst.mkdir()
    subprocess.run(["mount", "--bind", str(src), str(dst)], check=True)
    subprocess.run(["mount", "-o", "remount,bind,ro", str(dst)], check=True)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("ro")
    src = d / "src"
    src.mkdir()
    (src / "tiny.toml").write_text(TINY)
    r = run_cli(["tiny.toml", "-o", "s.h5"], np_=1, cwd=src)
    assert r.returncode == 0, r.stderr
    return d, src


def _reads(where, store, out):
    """Every read-only command on `store`; their outputs go to `out`."""
    py = [sys.executable, "-m"]
    for cmd in (["summary", str(store)], ["tasks", str(store)], ["check", str(store)]):
        r = run_cli(cmd, cwd=out)
        assert r.returncode == 0, (cmd, r.stdout, r.stderr)
    r = subprocess.run(py + ["pyflow.plot", "flow-fraction", str(store), "-o",
                             str(out / "ff.png")], capture_output=True, text=True, cwd=out)
    assert r.returncode == 0 and (out / "ff.png").stat().st_size > 0, r.stderr
    r = subprocess.run(py + ["pyflow.export", str(store), "c0001_r0000", "-o",
                             str(out / "x.xyz")], capture_output=True, text=True, cwd=out)
    assert r.returncode == 0 and "3 frame(s)" in r.stdout, r.stdout + r.stderr


@pytest.mark.slow
def test_a_read_only_store_reads_and_refuses_to_be_written(made, tmp_path):
    d, src = made
    ro = tmp_path / "ro"
    _mount_ro(src, ro)
    try:
        before = store_bytes(ro / "s.h5")
        _reads(ro, ro / "s.h5", tmp_path)
        # continuing it, or a new store in that folder: refused before any compute
        for out in ("s.h5", "new.h5"):
            r = run_cli([str(src / "tiny.toml"), "-o", out], cwd=ro)
            assert r.returncode == 2, r.stderr
            assert "Read-only file system" in r.stderr and "Traceback" not in r.stderr
            assert "must be writable" in r.stderr
        assert store_bytes(ro / "s.h5") == before
    finally:
        subprocess.run(["umount", str(ro)], check=True)


def test_a_copied_store_without_its_lock_file_reads_without_making_one(made, tmp_path):
    d, src = made
    dst = tmp_path / "copy"
    dst.mkdir()
    shutil.copy(src / "s.h5", dst / "s.h5")
    shutil.copytree(src / "s.h5.parts", dst / "s.h5.parts")
    _reads(dst, dst / "s.h5", tmp_path)
    assert not (dst / "s.h5.lock").exists()
