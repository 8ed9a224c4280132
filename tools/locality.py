"""The step's cost with the disks re-sorted by cell after the start's relaxation
(docs/benchmarks_step.md, "Tried and not kept"):

    python tools/locality.py N sort|none STEPS [COLUMN_WIDTH]

Relaxes the benchmark's state (seed 1, 2,000 steps), optionally renumbers the disks
column by column (columns of COLUMN_WIDTH, default 1.5; y within), then prints the
median and best CPU time per step of five runs of STEPS steps sampled every 100.
"""
import sys
import time

import numpy as np

from pyflow import Params
from pyflow.engine.simulation import Simulation


def main(argv) -> int:
    N, mode, steps = int(argv[0]), argv[1], int(argv[2])
    width = float(argv[3]) if len(argv) > 3 else 1.5
    sim = Simulation(Params(N=N), seed=1)
    sim.run(2000)
    if mode == "sort":
        st = sim.get_state()
        x = st["x"]
        order = np.lexsort((x[:, 1], np.floor(x[:, 0] / width)))
        sim.set_state({k: (v if k in ("ctr", "est") else np.asfortranarray(v[order]))
                       for k, v in st.items()})
        sim.run(10)
    ts = []
    for _ in range(5):
        t0 = time.process_time()
        sim.run(steps, sample_every=100)
        ts.append((time.process_time() - t0) / steps * 1e6)
    print(f"{mode} N = {N}: median {np.median(ts):.2f} us/step, best {min(ts):.2f}, "
          f"{np.median(ts) * 1e3 / N:.2f} ns a particle-step")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
