"""The side-by-side benchmark's harness (pyflow.studies.bench_seed): its twister
stand-in is MT19937 (checked against numpy's legacy generator, an independent
implementation seeded the same way), a program is built against it and timed by the
difference of two run lengths, and a missing source is an error naming the flag.
The seed authors' program itself is not in the tree: docs/benchmarks.md has its
measured figures.  g++ comes with tools/install.sh."""
import subprocess

import numpy as np
import pytest

from pyflow.studies.bench_seed import (PAPER_CASE, TWISTER_CPP, TWISTER_H,
                                       build_seed_code, seed_code_step)

# a stand-in program with the seed code's interface: reads its flags, draws its start
# from the twister, and does O(N) work per step (so the step time is positive)
FAKE = r"""
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include "twister.h"
int main(int argc, char **argv) {
  long N = 0, steps = 0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "-N")) N = atol(argv[++i]);
    else if (!strcmp(argv[i], "-total_step")) steps = atol(argv[++i]);
  }
  init_genrand(1234ul);
  double *x = (double *) malloc(N * sizeof(double)), s = 0.0;
  for (long i = 0; i < N; i++) x[i] = genrand_real3();
  for (long t = 0; t < steps; t++)
    for (long i = 0; i < N; i++) { x[i] = x[i] * 0.999 + 1e-3; s += x[i]; }
  printf("N=%ld first=%.17g sum=%g\n", N, genrand_real3(), s);
  return 0;
}
"""


def test_the_twister_stand_in_is_mt19937(tmp_path):
    """genrand_real3 after init_genrand(1234) is (k + 0.5) / 2^32 of the 32-bit outputs
    k of numpy's RandomState(1234), whose integer seeding is init_genrand's."""
    (tmp_path / "twister.h").write_text(TWISTER_H)
    (tmp_path / "twister.cpp").write_text(TWISTER_CPP)
    (tmp_path / "main.cpp").write_text(
        '#include <cstdio>\n#include "twister.h"\nint main(){ init_genrand(1234ul); '
        'for (int i = 0; i < 5; i++) printf("%.17g\\n", genrand_real3()); }\n')
    subprocess.run(["g++", "-O2", "-o", "m", "main.cpp", "twister.cpp"], cwd=tmp_path,
                   check=True)
    got = [float(v) for v in subprocess.run([str(tmp_path / "m")], capture_output=True,
                                            text=True, check=True).stdout.split()]
    bg = np.random.RandomState(1234)._bit_generator
    want = [(bg.random_raw() + 0.5) / 2**32 for _ in range(5)]
    assert got == want


def test_a_program_is_built_and_timed_per_step(tmp_path):
    src = tmp_path / "fake.cpp"
    src.write_text(FAKE)
    work = tmp_path / "work"
    work.mkdir()
    exe = build_seed_code(src, work)
    out = subprocess.run([str(exe), *PAPER_CASE, "-total_step", "3"], cwd=work,
                         capture_output=True, text=True, check=True).stdout
    assert out.startswith("N=900 first=")          # the paper's case reached the program
    assert seed_code_step(exe, work, 20000) > 0


def test_a_missing_source_or_a_failed_build_is_reported(tmp_path):
    with pytest.raises(ValueError, match=r"--seed-code .*nothere.cpp: no such file"):
        build_seed_code(tmp_path / "nothere.cpp", tmp_path)
    bad = tmp_path / "bad.cpp"
    bad.write_text("int main( {\n")
    with pytest.raises(RuntimeError, match="building .*bad.cpp failed"):
        build_seed_code(bad, tmp_path)
