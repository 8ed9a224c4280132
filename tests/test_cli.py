"""The `pyflow` command (pyflow/cli.py) and the key reference behind
`pyflow config --explain` (pyflow/ensemble/keys.py)."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pyflow import cli
from pyflow.ensemble import config as cfg
from pyflow.ensemble import keys

from configs import config

ROOT = Path(__file__).resolve().parents[1]
PYFLOW = str(Path(sys.executable).with_name("pyflow"))

#: two drives, 2 realizations of N = 60 to t = 200, snapshots every 50
TINY = config(model={"N": 60, "phi": None, "sigma_obs": 2.0, "f_ext": [1e-3, 1e-2]},
              run={"realizations": 2, "t_max": 200.0, "seed": 5, "energy_every": 10.0,
                   "snapshot_every": 50.0})


def run(*args, cwd=None, timeout=600):
    return subprocess.run([PYFLOW, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def test_help_lists_every_job_and_version_names_the_commit():
    r = run("--help")
    assert r.returncode == 0
    for name in list(cli.COMMANDS) + ["study", "config", "--version"]:
        assert re.search(rf"^  {re.escape(name)}\s", r.stdout, re.M), name
    r = run("--version")
    assert r.returncode == 0
    assert re.fullmatch(r"pyflow \d+\.\d+\.\d+ \(git [0-9a-f]{40}(-dirty)?\)\n", r.stdout), r.stdout
    r = run("fly")
    assert r.returncode == 2 and "unknown command 'fly'" in r.stderr


@pytest.mark.parametrize("args", [["run"], ["summary"], ["tasks"], ["check"], ["plot"],
                                  ["export"], ["bench"], ["config"]] +
                         [["study", s] for s in cli.STUDIES])
def test_every_subcommand_has_its_help(args):
    r = run(*args, "--help")
    assert r.returncode == 0, (args, r.stderr)
    assert "usage" in r.stdout.lower()


def test_study_list_and_unknown_study():
    r = run("study", "--list")
    assert r.returncode == 0 and all(s in r.stdout for s in cli.STUDIES)
    r = run("study", "nothing")
    assert r.returncode == 2 and "unknown study 'nothing'" in r.stderr


@pytest.mark.slow
def test_run_summary_tasks_check_on_a_tiny_config(tmp_path):
    (tmp_path / "c.toml").write_text(TINY)
    r = run("run", "c.toml", "-o", "s.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = run("summary", "s.h5", cwd=tmp_path)
    assert r.returncode == 0 and "f_ext" in r.stdout
    r = run("tasks", "s.h5", cwd=tmp_path)
    assert r.returncode == 0 and "c0001_r0001" in r.stdout
    r = run("check", "s.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    r = run("plot", "energy", "s.h5", "-o", "e.png", cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "e.png").exists()


@pytest.mark.mpi
def test_mpirun_runs_the_command_on_two_ranks(tmp_path):
    (tmp_path / "c.toml").write_text(TINY)
    mpirun = str(Path(sys.executable).with_name("mpirun"))
    r = subprocess.run([mpirun, "-n", "2", PYFLOW, "run", "c.toml", "-o", "s.h5"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    from pyflow import store
    with store.open(tmp_path / "s.h5") as ens:
        assert len(ens) == 4


def test_config_example_is_the_default_and_parses():
    r = run("config", "--example")
    assert r.returncode == 0 and r.stdout == cfg.DEFAULT_CONFIG
    assert cfg.parse_config(r.stdout).tasks()


def test_config_explain():
    r = run("config", "--explain", "run.t_max")
    assert r.returncode == 0 and r.stdout.startswith("[run] t_max")
    assert "unit: t0" in r.stdout
    r = run("config", "--explain", "f_ext")          # in [model] and in [search]
    assert "[model] f_ext" in r.stdout and "[search] f_ext" in r.stdout
    r = run("config", "--explain", "phii")
    assert r.returncode == 2 and "no config key 'phii'" in r.stderr and "phi" in r.stderr


def test_the_key_reference_knows_the_parsers_keys():
    """Every key the reference lists is one the parser takes (no 'unknown key'), and
    a key it does not list is refused (the defaults: tests/ensemble/test_schema.py)."""
    import tomllib
    base = tomllib.loads(cfg.DEFAULT_CONFIG)
    listed = {(k.table, k.name) for k in keys.KEYS}
    assert len(listed) == len(keys.KEYS) > 40
    for table, name in sorted(listed) + [("run", "max_time"), ("arrest", "speed")]:
        data = {t: dict(v) for t, v in base.items()}
        data.setdefault(table, {})[name] = "probe"
        text = "\n".join(f"[{t}]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"')
                                            for k, v in body.items())
                         for t, body in data.items())
        with pytest.raises(cfg.ConfigError) as exc:
            cfg.parse_config(text)
        unknown = "unknown key" in str(exc.value)
        assert unknown == ((table, name) not in listed), (table, name, str(exc.value))


def test_docs_carry_the_generated_key_table():
    text = (ROOT / "docs" / "ensemble.md").read_text()
    assert keys.key_table() in text
