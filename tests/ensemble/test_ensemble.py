"""The ensemble driver end to end: MPI ranks, resume after SIGTERM and
SIGKILL, config errors, and the pieces (arrest rule, Wilson interval, store)."""
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.stats import binomtest

from pyflow import store
from pyflow.ensemble.arrest import ArrestRule, final_status, first_arrest
from pyflow.ensemble.config import ConfigError, DEFAULT_CONFIG, parse_config
from pyflow.ensemble.driver import dispatch_order, summary_table, wilson_interval

from ensemble_runs import (MPIRUN, TINY, assert_same, copy_store,  # noqa: F401
                           long_reference, run_cli, start_and_wait_for_checkpoint,
                           store_bytes, task_arrays)

@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    (d / "tiny.toml").write_text(TINY)
    r1 = run_cli(["tiny.toml", "-o", "one.h5"], np_=1, cwd=d)
    r2 = run_cli(["tiny.toml", "-o", "two.h5"], np_=2, cwd=d)
    return d, r1, r2


@pytest.mark.mpi
def test_the_realizations_of_a_stored_cell_are_different_samples(tiny_runs):
    """Each realization of a cell ran its own sample: the stored diameters and start
    positions (snapshot 0) differ between realizations: the seed that reached the
    kernel, read back from the store."""
    d, _, _ = tiny_runs
    with store.open(d / "one.h5") as ens:
        by = {(r.cell, r.realization): (r.final.diameters, r.snapshots.positions[0])
              for r in ens}
    cells = sorted({c for c, _ in by})
    reals = sorted({r for _, r in by})
    assert len(cells) == 2 and len(reals) == 3
    for c in cells:
        for a in reals:
            for b in reals:
                if a < b:
                    assert not np.array_equal(by[(c, a)][0], by[(c, b)][0])
                    assert not np.array_equal(by[(c, a)][1], by[(c, b)][1])


@pytest.mark.mpi
def test_one_and_two_ranks_give_identical_tasks(tiny_runs):
    d, r1, r2 = tiny_runs
    assert r1.returncode == 0, r1.stderr
    assert r2.returncode == 0, r2.stderr
    a, b = task_arrays(d / "one.h5"), task_arrays(d / "two.h5")
    assert len([k for k in a if k.endswith("/traces/t")]) == 6
    assert_same(a, b)
    with store.open(d / "two.h5") as ens:
        pv = ens.provenance
        assert pv["mpi_size"] == 2 and "MPICH" in pv["mpi_library"]
        assert ens.schema_version == store.SCHEMA_VERSION
        assert pv["finished"] and ens.config_text.strip() == TINY.strip()
        s = ens["c0001_r0002"].snapshots
        assert list(s.t) == [0.0, 100.0, 400.0]
        assert s.positions.shape == (3, 80, 2) and s.positions.dtype == np.float64
        assert ens.checkpoints == []
    # the index links every task file (h5py follows the links: a plain reader works)
    with h5py.File(d / "two.h5") as fh:
        assert sorted(fh["tasks"]) == [t.task_id for t in parse_config(TINY).tasks()]
    assert "flow_frac" in r2.stdout and (d / "two_flow_fraction.png").stat().st_size > 10_000


@pytest.mark.mpi
def test_seeds_follow_task_identity(tiny_runs):
    d, _, _ = tiny_runs
    cfg = parse_config(TINY)
    with store.open(d / "one.h5") as ens:
        for t in cfg.tasks():
            rec = ens[t.task_id]
            assert rec.seed_entropy == 11
            assert rec.seed_spawn_key == t.seed_key
            ss = np.random.SeedSequence(11, spawn_key=rec.seed_spawn_key)
            from pyflow.engine.geometry import diameters
            d0 = diameters(t.params.N, t.params.delta, np.random.default_rng(ss))
            assert np.array_equal(d0, rec.final.diameters)
    # adding a value to the scan keeps the seeds of the existing cells
    more = parse_config(TINY.replace("[1e-4, 1e-2]", "[1e-4, 3e-3, 1e-2]"))
    keys = {t.params.f_ext: t.seed_key for t in cfg.tasks() if t.realization == 1}
    keys2 = {t.params.f_ext: t.seed_key for t in more.tasks() if t.realization == 1}
    assert keys2[1e-4] == keys[1e-4] and keys2[1e-2] == keys[1e-2]


@pytest.mark.mpi
def test_rerun_of_a_finished_file_changes_nothing(tiny_runs):
    d, _, _ = tiny_runs
    before = task_arrays(d / "one.h5")
    r = run_cli(["tiny.toml", "-o", "one.h5"], np_=1, cwd=d)
    assert r.returncode == 0, r.stderr
    assert "6 already finished" in r.stderr
    assert_same(before, task_arrays(d / "one.h5"))


@pytest.mark.mpi
def test_summary_command(tiny_runs):
    d, _, _ = tiny_runs
    r = run_cli(["summary", "one.h5"], cwd=d)
    assert r.returncode == 0, r.stderr
    assert "critical force f_c [phi = 1.2]: " in r.stdout     # never a bare [all]
    assert "key: real = realizations, fin = finished" in r.stdout
    assert "incomplete" not in r.stdout
    rows = summary_table(d / "one.h5")
    assert [row["f_ext"] for row in rows] == [1e-4, 1e-2]
    for row in rows:
        assert row["finished"] == 3
        n = row["flowing"] + row["undecided"] + row["arrested"]
        assert row["flow_fraction"] == (row["flowing"] + row["undecided"]) / n
    # every run at the larger drive flows and moves at nearly f_ext / zeta on average
    assert rows[1]["flowing"] == 3 and 0.3e-2 < rows[1]["mean_velocity"] < 1.01e-2


@pytest.mark.mpi
@pytest.mark.parametrize("edit,key", [
    (("N = 80", "N = 80\nbogus = 1"), "[model] bogus"),
    (("realizations = 3", "realizations = 'three'"), "[run] realizations"),
    (("t_max = 400.0", "t_max = -4.0"), "[run] t_max"),
    (("phi = 1.2", "phi = -1.2"), "[model] phi"),
    (("energy_every = 5.0", "energy_every = 0.05"), "[run] energy_every"),
    (("window = 50.0", "window = 50.0\nspeed = 3"), "[arrest] speed"),
    (("seed = 11", "seed = 11\nmax_time = 5"), "[run] max_time"),
])
def test_bad_config_fails_cleanly_and_touches_nothing(tiny_runs, tmp_path, edit, key):
    d, _, _ = tiny_runs
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace(*edit))
    # a new output is not created
    r = run_cli([str(bad), "-o", str(tmp_path / "new.h5")])
    assert r.returncode == 2 and key in r.stderr, r.stderr
    assert not (tmp_path / "new.h5").exists()
    assert not store.parts_dir(tmp_path / "new.h5").exists()
    # an existing file is left byte for byte as it was
    target = tmp_path / "old.h5"
    copy_store(d / "one.h5", target)
    stamp = target.stat().st_mtime_ns
    r = run_cli([str(bad), "-o", str(target)], np_=2)
    assert r.returncode == 2 and key in r.stderr
    assert store_bytes(target) == store_bytes(d / "one.h5")
    assert target.stat().st_mtime_ns == stamp


@pytest.mark.mpi
def test_a_changed_config_names_the_key_and_how_to_add_runs(tiny_runs, tmp_path):
    d, _, _ = tiny_runs
    (d / "more.toml").write_text(TINY.replace("realizations = 3", "realizations = 5"))
    before = store_bytes(d / "one.h5")
    r = run_cli(["more.toml", "-o", "one.h5"], cwd=d)
    assert r.returncode == 2
    assert "[run] realizations = 5 differs from the store's [run] realizations = 3" in r.stderr
    assert "second store" in r.stderr and "--pool" in r.stderr
    (d / "drives.toml").write_text(TINY.replace("f_ext = [1e-4, 1e-2]", "f_ext = [1e-4, 1e-3]"))
    r = run_cli(["drives.toml", "-o", "one.h5"], cwd=d)
    assert r.returncode == 2 and "[model] f_ext = [0.0001, 0.001] differs" in r.stderr
    (d / "longer.toml").write_text(TINY.replace("t_max = 400.0", "t_max = 800.0"))
    r = run_cli(["longer.toml", "-o", "one.h5"], cwd=d)
    assert r.returncode == 2 and "add --extend" in r.stderr
    assert store_bytes(d / "one.h5") == before


@pytest.mark.mpi
@pytest.mark.parametrize("force", [False, True])
def test_output_naming_a_directory_is_refused_and_left_alone(tiny_runs, tmp_path, force):
    d, _, _ = tiny_runs
    (tmp_path / "out.h5").mkdir()
    (tmp_path / "out.h5" / "keep.txt").write_text("mine")
    r = run_cli([str(d / "tiny.toml"), "-o", "out.h5"] + (["--force"] if force else []),
                cwd=tmp_path)
    assert r.returncode == 2 and "is a directory where the store's index file goes" in \
        r.stderr and "Traceback" not in r.stderr, r.stderr
    assert (tmp_path / "out.h5" / "keep.txt").read_text() == "mine"


@pytest.mark.mpi
def test_tasks_lists_ids_parameters_and_status(tiny_runs):
    d, _, _ = tiny_runs
    r = run_cli(["tasks", "one.h5"], cwd=d)
    assert r.returncode == 0, r.stderr
    with store.open(d / "one.h5") as ens:
        for rec in ens:
            line = next(x for x in r.stdout.splitlines() if x.strip().startswith(rec.task_id))
            assert rec.status in line and f"{rec.params.f_ext:.4g}" in line
    import json
    j = json.loads(run_cli(["tasks", "one.h5", "--json", "--status", "flowing"], cwd=d).stdout)
    with store.open(d / "one.h5") as ens:
        assert sorted(t["task"] for t in j["tasks"]) == \
            sorted(rec.task_id for rec in ens if rec.status == "flowing")
    assert "summary OUT.h5" in run_cli(["--help"], cwd=d).stdout
    assert "tasks OUT.h5" in run_cli(["--help"], cwd=d).stdout


@pytest.mark.mpi
def test_different_config_on_existing_file_is_an_error(tiny_runs, tmp_path):
    d, _, _ = tiny_runs
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("seed = 11", "seed = 12"))
    target = tmp_path / "x.h5"
    copy_store(d / "one.h5", target)
    r = run_cli([str(other), "-o", str(target)])
    assert r.returncode == 2 and "different configuration" in r.stderr
    assert store_bytes(target) == store_bytes(d / "one.h5")
    r = run_cli([str(other), "-o", str(target), "--force"])
    assert r.returncode == 0, r.stderr
    with store.open(target) as ens:
        assert len(ens) and all(rec.seed_entropy == 12 for rec in ens)


# ---- interruption -------------------------------------------------------------------

@pytest.mark.mpi
@pytest.mark.parametrize("sig,name", [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT")])
@pytest.mark.slow
def test_signal_checkpoints_and_resume_is_bit_identical(long_reference, sig, name):
    d, ref = long_reference
    out = f"{name}.h5"
    p = start_and_wait_for_checkpoint(d, out)
    os.killpg(p.pid, sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode != 0
    assert f"stopped by {name}" in err and "Rerun the same command to resume" in err, err
    m = re.search(rf"stopped by {name}; (?:(\d+) tasks? in flight checkpointed|no task "
                  r"was in flight)\.", err)
    assert m, err
    with store.open(d / out) as ens:              # opens, partial
        n_done = len(ens)
        assert ens.provenance["finished"] == ""
        assert len(ens.checkpoints) == int(m.group(1) or 0), (ens.checkpoints, err)
    assert 1 <= n_done < 6
    r = run_cli(["summary", out], cwd=d)            # a stopped store says so
    assert r.returncode == 0 and f"incomplete: {n_done} of 6 tasks finished" in r.stdout
    assert run_cli(["summary", out, "--counts"], cwd=d).stdout.split() == [str(n_done), "6"]
    r = run_cli(["long.toml", "-o", out], np_=2, cwd=d)
    assert r.returncode == 0, r.stderr
    assert f"{n_done} already finished" in r.stderr
    assert_same(ref, task_arrays(d / out))


@pytest.mark.mpi
@pytest.mark.slow
def test_sigkill_loses_only_work_since_checkpoint(long_reference):
    d, ref = long_reference
    p = start_and_wait_for_checkpoint(d, "kill.h5")
    time.sleep(0.3)
    os.killpg(p.pid, signal.SIGKILL)
    p.communicate(timeout=60)
    with store.open(d / "kill.h5") as ens:       # the file still opens
        finished = len(ens)
        ckpts = len(ens.checkpoints)
    assert finished >= 1 and ckpts >= 1
    r = run_cli(["long.toml", "-o", "kill.h5"], np_=1, cwd=d)
    assert r.returncode == 0, r.stderr
    assert_same(ref, task_arrays(d / "kill.h5"))


@pytest.mark.mpi
def test_unstable_task_is_recorded_and_others_go_on(tmp_path):
    # eps = 1e4: contact kicks of ~1e2 diameters per step throw disks past the walls
    cfg = TINY.replace("f_ext = [1e-4, 1e-2]", "f_ext = 1e-2\neps = [1.0, 1e4]")
    # a dt above the walls' bound is refused before anything runs
    (tmp_path / "refused.toml").write_text(cfg.replace("eps = [1.0, 1e4]",
                                                       "eps = [1.0, 1e4]\ndt = 0.5"))
    r = run_cli(["refused.toml", "-o", "r.h5"], cwd=tmp_path)
    assert r.returncode == 2 and "[model] dt = 0.5 is at or above the stability bound" in \
        r.stderr and "safe value is dt = 0.1" in r.stderr
    (tmp_path / "u.toml").write_text(cfg)
    r = run_cli(["u.toml", "-o", "u.h5"], np_=2, cwd=tmp_path)
    # the study finishes, says which tasks did not and why, and exits with 3
    assert r.returncode == 3, r.stderr
    assert "3 of 6 tasks did not run to their verdict" in r.stderr
    assert all(f"c0001_r000{i} unstable: step " in r.stderr for i in range(3)), r.stderr
    with store.open(tmp_path / "u.h5") as ens:
        st = {rec.task_id: rec.status for rec in ens}
        assert all(st[f"c0000_r000{i}"] in ("flowing", "arrested", "undecided") for i in range(3))
        for i in range(3):
            g = ens[f"c0001_r000{i}"]
            assert g.status == "unstable"
            err = g.error
            # caught by a monitor (wall, obstacle, energy jump) or as NaN, with the step
            assert err.startswith("step ") and ("beyond a wall" in err or "NaN" in err or
                                                "obstacle" in err or "energy rose" in err)
            assert np.all(np.isfinite(g.final.positions))   # the last good state


# ---- pieces -------------------------------------------------------------------------

@pytest.mark.parametrize("k,n", [(0, 5), (0, 3), (3, 3), (3, 10), (10, 10), (37, 100)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ci.low, abs=1e-12) and hi == pytest.approx(ci.high, abs=1e-12)
    if k == 0:
        assert lo == 0.0                        # exactly: plots take frac - lo >= 0
    if k == n:
        assert hi == 1.0


def test_arrest_rule_on_synthetic_traces():
    rule = ArrestRule(window=100.0, energy_rtol=1e-9, disp_tol=1e-6)
    m = 10                                     # samples per window
    t = np.arange(120.0)
    e = 5.0 + np.exp(-t / 3.0)                 # relaxes to a constant
    disp = 1e-2 * np.exp(-t / 3.0)
    k = first_arrest(e, disp, m, rule)
    # brute force: the first k whose window k-m..k satisfies both conditions
    want = next(i for i in range(m, 120) if np.ptp(e[i - m:i + 1]) <= 1e-9 * abs(
        e[i - m:i + 1].mean()) and disp[i - m + 1:i + 1].sum() <= 1e-6)
    assert k == want
    # a crystal sliding at constant energy is not arrested
    assert first_arrest(np.full(120, 5.0), np.full(120, 1e-3), m, rule) is None
    # the incremental check finds the same index
    assert first_arrest(e, disp, m, rule, start=want - 3) == want
    assert final_status(np.full(20, 0.5e-3), m, 1e-3, 1.0, rule) == "flowing"
    assert final_status(np.full(20, 1e-7), m, 1e-3, 1.0, rule) == "undecided"


@pytest.mark.parametrize("edit,key", [
    (("N = 80", "N = 1"), "[model] delta = 0.15 needs N >= 2"),
    (("sigma_obs = 3.0", "sigma_obs = 30.0"), "[model] sigma_obs = 30.0 does not fit"),
    (("f_ext = [1e-4, 1e-2]", "f_ext = [1, 1.0]"), "same parameters twice"),
    (("N = 80", "N = 80\ndelta = 0.8"), "[model] delta = 0.8: at N = 80 almost every "
     "realization draws a non-positive diameter"),
    (("N = 80", "N = 900\ndelta = 0.5"), "allowed range delta <= 0.412"),
    (("f_ext = [1e-4, 1e-2]", "f_ext = [-1e-3, 1e-2]"), "[model] f_ext = -0.001: allowed "
     "range f_ext >= 0"),
])
def test_config_rejects_what_every_task_would_fail_on(edit, key):
    with pytest.raises(ConfigError, match=re.escape(key)):
        parse_config(TINY.replace(*edit))


def test_an_obstacle_that_leaves_less_than_a_disk_to_the_walls_is_warned_of():
    from pyflow.ensemble.config import ConfigWarning
    narrow = TINY.replace("N = 80", "N = 400").replace("sigma_obs = 3.0", "sigma_obs = 10.0")
    with pytest.warns(ConfigWarning, match=r"sigma_obs = 10.0 at N = 400.*leaves 0\.\d\d "
                      "mean diameters to each wall"):
        parse_config(narrow, warn=True)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parse_config(TINY.replace("N = 80", "N = 400"), warn=True)   # 2.6 diameters a side
        parse_config(narrow)               # reading a stored config: quiet


@pytest.mark.mpi
def test_stored_images_match_stored_positions(tiny_runs):
    d, _, _ = tiny_runs
    with store.open(d / "one.h5") as ens:
        for g in ens:
            pos, img = g.snapshots.positions, g.snapshots.image
            L_x = g.box[0]
            assert np.all((pos[..., 0] >= 0) & (pos[..., 0] < L_x))
            # consecutive snapshots move a disk by a few diameters (< L_x / 2), so a wrong
            # image count would show as a jump of about L_x
            un = pos[..., 0] + img * L_x
            assert np.all(np.abs(np.diff(un, axis=0)) < L_x / 2)
            assert g.traces["contacts"].dtype == np.int64


def test_default_config_parses():
    cfg = parse_config(DEFAULT_CONFIG)
    assert cfg.scan == {"f_ext": [1e-5, 1e-4, 1e-3]} and len(cfg.tasks()) == 12
    with pytest.raises(ConfigError, match=r"\[run\] snapshot_times"):
        parse_config(DEFAULT_CONFIG.replace("snapshot_times = []", "snapshot_times = [0.05]"))


def test_dispatch_is_realization_major():
    """A study cut short has every cell's realizations 0..k done before any k+1."""
    cfg = parse_config(DEFAULT_CONFIG)          # 3 cells x 4 realizations
    tasks = cfg.tasks()
    order = dispatch_order(tasks, finished={tasks[0].task_id, tasks[5].task_id})
    assert len(order) == len(tasks) - 2
    for k in range(1, len(order) + 1):          # every prefix is balanced to within one
        done = {t.task_id for t in order[:k]} | {tasks[0].task_id, tasks[5].task_id}
        per_cell = [sum(t.task_id in done for t in tasks if t.cell == c)
                    for c in range(len(cfg.cells))]
        assert max(per_cell) - min(per_cell) <= 2    # two were done out of order already
    reals = [t.realization for t in order]
    assert reals == sorted(reals)


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[2] / "runs")
                                        .rglob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_config_is_valid(path):
    """Every config in runs/ parses (keys, ranges, times on whole steps): a config
    written for a study nobody has run yet fails here, not on a cluster."""
    cfg = parse_config(path.read_text())
    assert len(cfg.cells) * cfg.realizations >= 1


def test_numerics_stay_out_of_the_seed_and_every_realization_has_its_own():
    """A scan of cg_tol and dt starts every cell of one realization from the same
    diameters and positions (the seed follows the physics only), and the realizations
    of one cell start from different ones: checked on the samples Simulation draws
    from each task's seed, not only on the seed keys."""
    import warnings
    from pyflow.engine.simulation import Simulation
    cfg = parse_config("""
[model]
N = 60
phi = 1.2
sigma_obs = 2.5
b = 1.0
f_ext = 1e-3
dt = [0.05, 0.1]
cg_tol = [1e-6, 1e-10]
[run]
realizations = 3
t_max = 100.0
seed = 7
energy_every = 10.0
checkpoint_every = 50.0
""")
    tasks = cfg.tasks()
    assert len(tasks) == 12
    start = {}
    for t in tasks:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sim = Simulation(t.params, seed=t.seed_sequence(), stability="off")
        start.setdefault(t.realization, []).append(
            np.concatenate([sim.diameters, sim.positions.ravel()]))
    for r, samples in start.items():
        assert len(samples) == 4 and all(np.array_equal(s, samples[0]) for s in samples)
    firsts = [start[r][0] for r in sorted(start)]
    for a in range(3):
        for b in range(a + 1, 3):
            assert not np.allclose(firsts[a], firsts[b])


def _rank_pid(launcher_pid: int, rank: int) -> int | None:
    """The pid of MPI rank `rank` under a launcher (its PMI_RANK), or None."""
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            env = (p / "environ").read_bytes().split(b"\0")
            cmd = (p / "cmdline").read_bytes()
        except OSError:
            continue
        if b"pyflow.ensemble" in cmd and f"PMI_RANK={rank}".encode() in env and \
                b"long.toml" in cmd:
            return int(p.name)
    return None


@pytest.mark.slow
@pytest.mark.mpi
def test_one_rank_lost_ends_the_job_and_the_resume_names_its_task(long_reference):
    """SIGKILL to rank 1 alone (not the group) while it holds a task: the job ends
    within a bounded time (the launcher ends the others), the next run of the same
    command names the task rank 1 held and completes the store bit for bit."""
    d, ref = long_reference
    p = start_and_wait_for_checkpoint(d, "lost.h5")
    pid = _rank_pid(p.pid, 1)
    assert pid is not None, "rank 1 not found"
    running = store.layout.running_file(d / "lost.h5")
    # wait until rank 1 holds a task (it may be between two when the first checkpoint
    # appears); bounded by the run itself
    t0 = time.time()
    while "1" not in json.loads(running.read_text())["ranks"]:
        assert p.poll() is None and time.time() - t0 < 120, "rank 1 never held a task"
        time.sleep(0.01)
    os.kill(pid, signal.SIGKILL)
    t0 = time.time()
    p.communicate(timeout=120)                       # bounded: not a hang
    assert p.returncode != 0 and time.time() - t0 < 120
    held = json.loads(running.read_text())["ranks"]  # what the ranks held at the kill
    r = run_cli(["long.toml", "-o", "lost.h5"], np_=2, cwd=d)
    assert r.returncode == 0, r.stderr
    assert "ended without a clean stop" in r.stderr, r.stderr
    # rank 1's task, unless the kill fell between its result and its next request
    # (rank 0 had then written the result and the record without rank 1)
    assert "1" in held or not held or set(held) == {"0"}, held
    for rank, task in held.items():
        assert f"rank {rank} held task {task}" in r.stderr, r.stderr
    assert not running.exists()
    assert_same(ref, task_arrays(d / "lost.h5"))


@pytest.mark.mpi
@pytest.mark.slow
def test_a_second_term_during_the_clean_stop_and_a_stopped_rank_lose_nothing(long_reference):
    """Two SIGTERMs 20 ms apart to every rank (the second arrives during the clean stop:
    checkpoints and the index being written), then a resume; and a rank SIGSTOPped for 2 s and
    continued: both stores equal the uninterrupted one bit for bit, no temporary left."""
    d, ref = long_reference
    p = start_and_wait_for_checkpoint(d, "term2.h5")
    # to the ranks, as the batch system's signal reaches them (a second TERM to mpirun
    # itself makes the launcher abort the job: its business, not the ranks')
    ranks = [_rank_pid(p.pid, r) for r in (0, 1)]
    assert None not in ranks
    for pid in ranks:
        os.kill(pid, signal.SIGTERM)
    time.sleep(0.02)
    for pid in ranks:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:     # it had already stopped
            pass
    out, err = p.communicate(timeout=120)
    assert p.returncode == 143, (p.returncode, err[-3000:])
    assert not list(store.parts_dir(d / "term2.h5").glob("*.tmp*"))
    r = run_cli(["long.toml", "-o", "term2.h5"], np_=2, cwd=d)
    assert r.returncode == 0, r.stderr
    assert_same(ref, task_arrays(d / "term2.h5"))
    p = start_and_wait_for_checkpoint(d, "sigstop.h5")
    pid = _rank_pid(p.pid, 1)
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    time.sleep(2.0)
    os.kill(pid, signal.SIGCONT)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert_same(ref, task_arrays(d / "sigstop.h5"))


def test_a_hanging_mpi_finalize_cannot_keep_the_process_alive():
    """finalize_within: a finalize that never returns and holds the GIL (as mpi4py's
    MPI.Finalize does: a Python timer could not fire) ends the process after the
    deadline, with exit code 1 and a Timeout traceback; one that returns changes
    nothing.  The stand-in holds the GIL in C: a catastrophic regular expression."""
    code = ("import re, sys; from pyflow.ensemble.driver import finalize_within; "
            "print('final', flush=True); "
            "finalize_within(lambda: re.match(r'(a+)+$', 'a' * 64 + 'b'), 0, 1.0); "
            "sys.exit(0)")
    t0 = time.time()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1 and r.stdout.strip() == "final", (r.returncode, r.stderr)
    assert "Timeout" in r.stderr and time.time() - t0 < 60
    from pyflow.ensemble.driver import finalize_within
    assert finalize_within(lambda: None, 0, 1.0) == 0


@pytest.mark.slow
@pytest.mark.mpi
def test_a_rank_held_before_the_final_barrier_cannot_keep_the_job_alive(tmp_path):
    """The final barrier under the exit deadline: rank 0 stands for a rank that never
    reaches it (its closing report blocks, holding the GIL), so rank 1 waits in the
    barrier; with the deadlines shortened to 3 s, rank 1's watchdog ends it (exit 1,
    a Timeout traceback) and mpirun ends the job, instead of both waiting forever."""
    (tmp_path / "c.toml").write_text(TINY)
    script = tmp_path / "held.py"
    script.write_text(
        "import re, sys\n"
        "from pyflow import _threads\n"
        "from pyflow.ensemble import driver\n"
        "driver.WORKER_EXIT_DEADLINE = driver.FINALIZE_DEADLINE = 3.0\n"
        "from mpi4py import MPI\n"
        "if MPI.COMM_WORLD.Get_rank() == 0:\n"
        "    def _report(out, code, quiet):\n"
        "        print('held', flush=True)\n"
        "        while True:\n"
        "            re.match(r'(a+)+$', 'a' * 64 + 'b')\n"
        "    driver._report = _report\n"
        "sys.exit(driver.main(['c.toml', '-o', 's.h5']))\n")
    t0 = time.time()
    r = subprocess.run([MPIRUN, "-n", "2", sys.executable, str(script)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert "held" in r.stdout, r.stdout + r.stderr
    assert r.returncode != 0 and "Timeout" in r.stderr, (r.returncode, r.stderr[-2000:])
    assert time.time() - t0 < 120
    from pyflow import store
    from pyflow.ensemble.config import parse_config
    with store.open(tmp_path / "s.h5") as ens:       # the store was final before the hold
        assert len(ens) == len(parse_config(TINY).tasks())
