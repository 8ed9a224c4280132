"""Shared test fixtures: stores made once per session by the real command line (the
configs they are made from: the builders of tests/configs.py; the end-to-end helpers:
tests/ensemble_runs.py)."""
import hashlib
import subprocess
import sys

import pytest


@pytest.fixture(scope="session")
def ensemble_store(tmp_path_factory):
    """make(config_text) -> the path of a store made from it by `python -m
    pyflow.ensemble` (serially), once per session for each distinct config."""
    made = {}

    def make(text: str, timeout: float = 900):
        key = hashlib.sha256(text.encode()).hexdigest()[:16]
        if key not in made:
            d = tmp_path_factory.mktemp(f"store_{key}")
            (d / "c.toml").write_text(text)
            r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "c.toml", "-o", "s.h5"],
                               cwd=d, capture_output=True, text=True, timeout=timeout)
            assert r.returncode == 0, r.stderr
            made[key] = d / "s.h5"
        return made[key]
    return make
