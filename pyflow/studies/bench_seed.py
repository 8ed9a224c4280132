"""The seed authors' code and pyflow's step side by side: ``python -m pyflow.bench
--seed-code PATH/Foam_Dollet_2D.cpp [--quick]``.

The seed authors' C++ program (github.com/mazloum-bahaa/2D-Amorphous-Flow-Simulation,
Foam_Dollet_2D.cpp; not part of pyflow, the user supplies it) is compiled here with
g++ -O2 (its header compiles with icpc's default, -O2) against a stand-in for the
twister.h it includes: MT19937 from the C++ standard library behind the two functions
it calls (init_genrand, genrand_real3), the generator only seeding its start.  It runs
the paper's case (N = 900, phi = 1.2, delta = 0.15, gamma = 3, w = 0.5, sigma_obs = 10,
K = 10, f_ext = 1e-3, dt = 0.1) without trajectory output, its standard output (two
lines per step) to /dev/null, in a scratch directory.  Its time per step is the
difference of two run lengths divided by the difference of steps, so the start (an
O(N^2) list build, directory creation) cancels; pyflow's is time_steps() of
pyflow.studies.bench on the same case.  The two alternate, `repeats` times each, in
this one process's core; the median of each and their ratio are printed.
"""
from __future__ import annotations

import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

__all__ = ["TWISTER_H", "TWISTER_CPP", "build_seed_code", "seed_code_step", "compare"]

#: the stand-in for the seed code's twister.h: the two functions it calls
TWISTER_H = """#ifndef PYFLOW_TWISTER_STANDIN_H
#define PYFLOW_TWISTER_STANDIN_H
void init_genrand(unsigned long s);
double genrand_real3(void);
#endif
"""

#: MT19937 of the standard library: std::mt19937(s) seeds as init_genrand(s) does,
#: and genrand_real3 is (k + 0.5) / 2^32 on the open interval (0, 1)
TWISTER_CPP = """#include <random>
#include "twister.h"
static std::mt19937 generator(5489u);
void init_genrand(unsigned long s) { generator.seed((std::uint32_t) s); }
double genrand_real3(void) { return ((double) generator() + 0.5) * (1.0 / 4294967296.0); }
"""

#: the paper's case in the seed program's flags (its -sigm_obs sizes the box; the force
#: acts on its hard-coded diameter 5, the seed-code scene: docs/model.md)
PAPER_CASE = ["-N", "900", "-phi", "1.2", "-delta", "0.15", "-gamma", "3.0", "-w", "0.5",
              "-sigm_obs", "10.0", "-K", "10.0", "-fx_ext", "0.001", "-dt", "0.1",
              "-trajectory", "0", "-output_step", "100", "-run", "1"]


def build_seed_code(source: Path, workdir: Path, flags=("-O2",)) -> Path:
    """The seed program compiled in workdir with the twister stand-in; ValueError
    naming the file when it is not there, RuntimeError with g++'s message if the build
    fails."""
    source = Path(source)
    if not source.is_file():
        raise ValueError(f"--seed-code {source}: no such file (the seed authors' "
                         "Foam_Dollet_2D.cpp)")
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        raise RuntimeError("--seed-code needs a C++ compiler: apt-get install g++")
    (workdir / "twister.h").write_text(TWISTER_H)
    (workdir / "twister.cpp").write_text(TWISTER_CPP)
    shutil.copy(source, workdir / "seed.cpp")
    exe = workdir / "seed.exe"
    out = subprocess.run([cxx, *flags, "-o", str(exe), "seed.cpp", "twister.cpp"],
                         cwd=workdir, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"building {source} failed:\n{out.stderr[-2000:]}")
    return exe


def _run_seconds(exe: Path, steps: int, workdir: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([str(exe), *PAPER_CASE, "-total_step", str(steps)], cwd=workdir,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def seed_code_step(exe: Path, workdir: Path, steps: int) -> float:
    """Microseconds per step of the seed program: (T(2 steps) - T(steps)) / steps, so
    its start-up cancels."""
    short = _run_seconds(exe, steps, workdir)
    long = _run_seconds(exe, 2 * steps, workdir)
    return 1e6 * (long - short) / steps


def compare(source: Path, repeats: int = 5, seed_steps: int = 2000,
            pyflow_steps: int = 4000) -> dict:
    """The two steps alternated `repeats` times: medians (us/step) and the ratio."""
    from .bench import time_steps
    seed_us, ours_us = [], []
    with tempfile.TemporaryDirectory(prefix="pyflow-seed-") as tmp:
        work = Path(tmp)
        exe = build_seed_code(source, work)
        for _ in range(repeats):
            seed_us.append(seed_code_step(exe, work, seed_steps))
            ours_us.append(time_steps(900, pyflow_steps, repeats=1, relax=4000,
                                      phi=1.2, delta=0.15, f_ext=1e-3)["us_per_step"])
    s, o = statistics.median(seed_us), statistics.median(ours_us)
    return {"seed_us": seed_us, "pyflow_us": ours_us, "seed_median_us": s,
            "pyflow_median_us": o, "ratio": s / o}


def main(source: str, quick: bool = False) -> int:
    r = compare(Path(source), repeats=3 if quick else 7,
                seed_steps=500 if quick else 2000)
    print("the paper's case (N = 900, phi = 1.2, delta = 0.15, f_ext = 1e-3, dt = 0.1), "
          "one core, alternated")
    print("seed authors' code (g++ -O2), us/step: " +
          ", ".join(f"{v:.1f}" for v in r["seed_us"]))
    print("pyflow, us/step:                       " +
          ", ".join(f"{v:.2f}" for v in r["pyflow_us"]))
    print(f"medians: seed code {r['seed_median_us']:.1f} us/step, pyflow "
          f"{r['pyflow_median_us']:.2f} us/step; ratio {r['ratio']:.1f}")
    return 0
