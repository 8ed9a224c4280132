"""Where the friction solve's iterations go, and what other starts would give:
``python -m pyflow.studies.friction_starts [--quick] [--N 900|14400] [--steps K]``
(docs/benchmarks.md).

Along the friction benchmark's trajectory (pyflow.studies.bench_friction's case: phi =
1.2, delta = 0.15, f_ext = 1e-3, Euler at dt = 0.1, b = zeta, cg_tol = 1e-8; N = 900,
relaxed 20,000 steps without friction and 2,000 with), step by step:

- the kernel's own iterations (the samples' cg_iters of that step);
- the same preconditioned conjugate gradients written here in numpy: symmetric
  Gauss-Seidel in the kernel's strided sweep order (stride 16), on the matrix of
  pyflow.engine.stability.friction_matrix, stopped on the true residual
  ||F - A v|| <= cg_tol ||F||, from the kernel's start (pyflow_friction extrapolate of
  the state's history, the quadratic through its three levels, which the kernel
  shifts where the contacts change: pyflow_friction level_shift; its count must be
  the kernel's) and from alternatives built on the last solutions themselves: the
  quadratic through three (the kernel's start before the shift), the cubic through
  four, the least-squares quadratic through four, and the quadratic limited per disk
  where the history jumps (the newest level, or the linear through the two newest).

The alternatives are read on the kernel's trajectory, its last solutions, whose errors
(each level a solution to cg_tol) depend on the start that made it: a kernel using an
alternative would not take the count it shows here. Measured: on the quadratic's history
the cubic shows 9% fewer iterations at N = 900, but a kernel started from a (limited)
cubic took 11% more; so a start is judged by a kernel's own count on the same trajectory
(docs/benchmarks.md), and this study shows where the iterations go.

The solutions are the kernel's: the velocities of each step (Simulation.velocities at
the step's state, the solve the step itself makes).  Steps are classed by the steps
since the contact graph last changed: 0 to 3 (a formed contact switches b on at once,
so the velocities jump, and the jump enters the next starts), 4 to 20 (the relaxation
that follows), and the rest.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core)

import argparse
import json

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve_triangular

from ..engine.kernels import friction
from ..engine.params import Params
from ..engine.simulation import Simulation
from ..engine.stability import friction_matrix
from .bench_friction import PLAN

__all__ = ["KERNEL", "QUADRATIC", "LIMITED", "STARTS", "STRIDE", "sweep_order",
           "sweep_system", "pcg_iterations", "starts", "limited_quadratic",
           "start_study", "report", "main"]

#: N: (frictionless relaxation, friction settling) steps: the friction benchmark's
BENCH_RELAX = {n: plan[1:] for n, plan in PLAN.items()}
#: the kernel's sweep order (fortran/friction.f90 sgs_stride)
STRIDE = 16
#: the kernel's own start (pyflow_friction extrapolate of the state's history: the
#: quadratic through its three levels, shifted at contact changes)
KERNEL = "the kernel's (quadratic, history shifted at contact changes)"
#: the quadratic through the last three solutions as they are (the start before the shift)
QUADRATIC = "quadratic through the last three solutions"
LIMITED = "quadratic, limited per disk"
#: weights of the history levels (newest first) of the other fixed-weight starts
STARTS = {"cubic": (4.0, -6.0, 4.0, -1.0),
          "least-squares quadratic (4 levels)": (2.25, -0.75, -1.25, 0.75)}


def sweep_order(n: int) -> np.ndarray:
    """The disks in the kernel's sweep order: 0, 16, 32, ..., then 1, 17, ... (0-based)."""
    return np.concatenate([np.arange(k, n, STRIDE) for k in range(STRIDE)])


def sweep_system(A: sp.csr_matrix) -> tuple:
    """(order, A in the sweep order, its lower and upper triangles with the diagonal,
    the diagonal) of A (2N x 2N, components interleaved): what pcg_iterations needs,
    made once per matrix for all the starts tried on it."""
    n = A.shape[0] // 2
    order = np.repeat(2 * sweep_order(n), 2) + np.tile([0, 1], n)
    Ap = A[order][:, order].tocsr()
    return order, Ap, sp.tril(Ap, format="csr"), sp.triu(Ap, format="csr"), Ap.diagonal()


def pcg_iterations(A: sp.csr_matrix, F: np.ndarray, v0: np.ndarray, tol: float,
                   maxit: int = 1000, system: tuple | None = None) -> int:
    """Iterations of conjugate gradients on A v = F (A: 2N x 2N, components interleaved)
    preconditioned by symmetric Gauss-Seidel, M = (D + E) D^-1 (D + E^T), in the
    kernel's sweep order, from v0, to ||F - A v|| <= tol ||F|| (the true residual,
    measured every iteration).  system: sweep_system(A), if already made."""
    order, Ap, lower, upper, diag = sweep_system(A) if system is None else system
    f = F.reshape(-1)[order]
    x = v0.reshape(-1)[order].copy()
    target = tol * np.linalg.norm(f)
    r = f - Ap @ x
    if np.linalg.norm(r) <= target:
        return 0

    def precondition(res):
        return spsolve_triangular(upper, diag * spsolve_triangular(lower, res, lower=True),
                                  lower=False)

    z = precondition(r)
    p, rz = z.copy(), float(r @ z)
    for it in range(1, maxit + 1):
        q = Ap @ p
        al = rz / float(p @ q)
        x += al * p
        r -= al * q
        if np.linalg.norm(f - Ap @ x) <= target:
            return it
        z = precondition(r)
        rz, rz_old = float(r @ z), rz
        p = z + (rz / rz_old) * p
    raise RuntimeError(f"pcg_iterations: not converged in maxit = {maxit} iterations")


def starts(hist: list, kernel: np.ndarray | None = None) -> dict:
    """{name: (N, 2) start} from the last solutions (newest first, at least 4), and
    the kernel's own start (Simulation.friction_start) under KERNEL when given."""
    levels = np.asfortranarray(np.stack(hist[:3], axis=2))
    out = {} if kernel is None else {KERNEL: kernel}
    out[QUADRATIC] = friction.extrapolate(hist=levels, h=3)
    out.update({k: sum(w * h for w, h in zip(ws, hist)) for k, ws in STARTS.items()})
    out[LIMITED] = limited_quadratic(hist)
    return out


def limited_quadratic(hist: list) -> np.ndarray:
    """The quadratic through the three newest levels, limited disk by disk: where the
    second difference exceeds half the smaller first difference (a jump: a contact
    formed or broke), the newest level if the jump is in the newest interval (the
    larger first difference), else the linear through the two newest."""
    h1, h2, h3 = hist[:3]
    d1 = np.linalg.norm(h1 - h2, axis=1)
    d2 = np.linalg.norm(h2 - h3, axis=1)
    rough = 2.0 * np.linalg.norm(h1 - 2.0 * h2 + h3, axis=1) > np.minimum(d1, d2)
    out = 3.0 * (h1 - h2) + h3
    newest = rough & (d1 >= d2)
    out[newest] = h1[newest]
    older = rough & (d1 < d2)
    out[older] = (2.0 * h1 - h2)[older]
    return out


def _contact_set(A: sp.csr_matrix) -> set:
    c = sp.triu(A, k=1).tocoo()
    keep = (c.row % 2 == 0) & (c.col % 2 == 0)
    return set(zip((c.row[keep] // 2).tolist(), (c.col[keep] // 2).tolist()))


def start_study(N: int = 900, steps: int = 600, relax: int = 20000, settle: int = 2000,
                b_over_zeta: float = 1.0, cg_tol: float = 1e-8, seed: int = 1,
                sigma_obs: float = 10.0) -> dict:
    """Per step: the kernel's iterations, the numpy iterations from each start, and
    the steps since the contact graph last changed (0: in this step; module docstring)."""
    base = Params(N=N, sigma_obs=sigma_obs)
    sim = Simulation(base, seed=seed)
    sim.run(relax)
    fr = Simulation(base.replace(b=b_over_zeta * base.zeta, cg_tol=cg_tol), seed=seed)
    fr.set_state(sim.get_state())
    fr.run(settle)
    hist, kernel, numpy_its, since = [], [], {}, []
    last_change, prev = -10**9, None
    for step in range(steps + 4):
        F = fr.forces()
        v = fr.velocities()
        A = friction_matrix(fr)
        cs = _contact_set(A)
        if prev is not None and cs != prev:
            last_change = step
        prev = cs
        if len(hist) >= 4:
            system = sweep_system(A)
            for name, g in starts(hist, fr.friction_start()).items():
                numpy_its.setdefault(name, []).append(
                    pcg_iterations(A, F, g, cg_tol, system=system))
            since.append(step - last_change)
        s = fr.run(1, sample_every=1)
        if len(hist) >= 4:
            kernel.append(int(round(s.cg_iters[-1])))
        hist.insert(0, v)
        del hist[4:]
    return {"N": N, "steps": steps, "b_over_zeta": b_over_zeta, "cg_tol": cg_tol,
            "kernel": kernel, "numpy": numpy_its, "since_change": since}


#: the classes of steps by the steps since the last contact change
WINDOWS = (("0 to 3", 0, 3), ("4 to 20", 4, 20), ("over 20", 21, 2**62))


def report(rec: dict) -> str:
    since = np.array(rec["since_change"])
    k = np.array(rec["kernel"])
    q = np.array(rec["numpy"][KERNEL])
    cls = [(name, (since >= lo) & (since <= hi)) for name, lo, hi in WINDOWS]
    lines = [f"N = {rec['N']}, b / zeta = {rec['b_over_zeta']:g}, cg_tol = "
             f"{rec['cg_tol']:g}, {rec['steps']} steps, by the steps since the contact graph "
             "last changed: " + ", ".join(f"{name}: {m.mean():.0%}" for name, m in cls)
             + f" (a change in {np.sum(since == 0)} of the {since.size} steps)",
             f"kernel: {k.mean():.2f} iterations per step; the numpy solve from the same "
             f"start: {q.mean():.2f} (the same count in {np.mean(k == q):.0%} of the steps)",
             "| start | iterations per step | " + " | ".join(
                 f"steps {name} after a change: per step (share)" for name, _ in cls) + " |",
             "| --- | --- |" + " --- |" * len(cls)]
    for name, its in rec["numpy"].items():
        a = np.array(its)
        cells = [f"{a[m].mean() if m.any() else 0:.2f} ({a[m].sum() / max(a.sum(), 1):.0%})"
                 for _, m in cls]
        lines.append(f"| {name} | {a.mean():.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.friction_starts",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="N = 300 (sigma_obs = 5), 100 steps: a check")
    ap.add_argument("--steps", type=int, default=600, help="steps studied (default 600)")
    ap.add_argument("--N", type=int, default=900,
                    help="one of the friction benchmark's sizes, relaxed as it does: " +
                         ", ".join(f"{n} ({r} + {s} steps)" for n, (r, s) in BENCH_RELAX.items()))
    ap.add_argument("--json", action="store_true", help="print the record as JSON too")
    a = ap.parse_args(argv)
    if a.steps < 1:
        ap.error(f"--steps {a.steps}: allowed range --steps >= 1")
    if a.N not in BENCH_RELAX:
        ap.error(f"--N {a.N}: allowed values {', '.join(map(str, BENCH_RELAX))}")
    rec = (start_study(N=300, steps=100, relax=3000, settle=300, sigma_obs=5.0) if a.quick
           else start_study(N=a.N, steps=a.steps, relax=BENCH_RELAX[a.N][0],
                            settle=BENCH_RELAX[a.N][1]))
    print(report(rec))
    if a.json:
        print(json.dumps(rec))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
