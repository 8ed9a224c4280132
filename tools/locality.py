"""The step's cost with and without the storage re-sorted by cell
(pyflow.engine.order; docs/benchmarks_step.md, "Storage order"):

    python tools/locality.py N SORT_EVERY STEPS [RUNS]

SORT_EVERY: 0 (never), auto (the default for N: pyflow.engine.order.sort_every) or a
number of steps.  Relaxes the benchmark's state (seed 1, 2,000 steps), then prints the
median and best CPU time per step of RUNS (default 7) runs of STEPS steps sampled
every 100.  Run it alternately with each setting (or with two builds): this machine's
speed wanders by several percent from minute to minute.
"""
import pyflow._threads  # noqa: F401,I001  (first: one BLAS thread, before numpy)

import sys
import time

import numpy as np

from pyflow import Params
from pyflow.engine.numerics import Numerics
from pyflow.engine.simulation import Simulation


def main(argv) -> int:
    N, every, steps = int(argv[0]), argv[1], int(argv[2])
    runs = int(argv[3]) if len(argv) > 3 else 7
    sort_every = None if every == "auto" else int(every)
    sim = Simulation(Params(N=N), seed=1, numerics=Numerics(sort_every=sort_every))
    sim.run(2000)
    ts = []
    for _ in range(runs):
        t0 = time.process_time()
        sim.run(steps, sample_every=100)
        ts.append((time.process_time() - t0) / steps * 1e6)
    print(f"N = {N}, sort_every = {sim.sort_every}: median {np.median(ts):.2f} us/step, "
          f"best {min(ts):.2f}, {np.median(ts) * 1e3 / N:.2f} ns a particle-step")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
