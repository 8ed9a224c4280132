"""The matrix of extremes: ``python -m pyflow.stability [--quick]``.

Runs one cell per extreme parameter (and the combinations that make a factor
meaningful) and records whether it ran clean or stopped with a clear error
(docs/stability.md).  The bound on dt itself is pyflow.engine.stability.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..engine.params import Params

__all__ = ["matrix_cells", "run_cell", "stability_matrix", "main"]


# ---- the test matrix of the extremes: python -m pyflow.stability ----------------------

def _base(quick: bool) -> dict:
    return dict(N=300, sigma_obs=6.0) if quick else dict(N=900)


def matrix_cells(quick: bool = False) -> list[tuple[str, dict, dict]]:
    """(label, Params overrides, options) for every cell: one factor at a time around the
    paper's case, plus the combinations that make a factor meaningful."""
    b = _base(quick)
    big_n = 20_000 if quick else 100_000
    cells = []
    for phi in (0.3, 0.9, 1.3, 1.6):
        cells.append((f"phi = {phi}", {**b, "phi": phi}, {}))
    for delta in (0.0, 0.001, 0.3, 0.5):
        cells.append((f"delta = {delta}", {**b, "delta": delta}, {}))
    for f in (0.0, 1e-7, 1.0, 10.0):
        cells.append((f"f_ext = {f:g}", {**b, "f_ext": f}, {}))
    for n in (1, 2, 3, big_n):
        cells.append((f"N = {n}", {**b, "N": n}, {}))
        if n <= 3:
            cells.append((f"N = {n}, sigma_obs = 0", {**b, "N": n, "sigma_obs": 0.0},
                          {}))
            cells.append((f"N = {n}, sigma_obs = 0, delta = 0", {**b, "N": n,
                          "sigma_obs": 0.0, "delta": 0.0}, {}))
    cells.append(("sigma_obs = 0", {**b, "sigma_obs": 0.0}, {}))
    for fac in (0.9, 1.1):
        cells.append((f"dt = {fac} x wall bound (2 zeta/K)", {**b, "dt": fac * 0.2}, {}))
    for fac in (0.9, 1.1):
        cells.append((f"dt = {fac} x contact estimate", {**b}, {"dt_contact_factor": fac}))
    cells.append(("start: disks deep in the bottom wall", {**b}, {"start": "wall"}))
    cells.append(("start: disks deep in the obstacle", {**b}, {"start": "obstacle"}))
    cells.append(("K = 1e4 (dt = 0.1)", {**b, "K": 1e4}, {}))
    cells.append(("K = 1e4, dt = 1e-4", {**b, "K": 1e4, "dt": 1e-4}, {}))
    cells.append(("K = 1e-3", {**b, "K": 1e-3}, {}))
    cells.append(("K = 0 (no walls, no obstacle force)", {**b, "K": 0.0}, {}))
    return cells


def run_cell(over: dict, opts: dict, steps: int = 600) -> dict:
    """Build and run one cell; the outcome is 'ok' (finite state, every disk within the
    walls' outer faces) or the clear error that stopped it."""
    import warnings
    from ..engine.simulation import Simulation, SimulationError
    t0 = time.perf_counter()
    out = {"outcome": "", "detail": "", "warnings": []}
    try:
        with warnings.catch_warnings(record=True) as wlist:
            warnings.simplefilter("always")
            p = Params(**over)
            if "dt_contact_factor" in opts:
                probe = Simulation(p, seed=1, stability="off")
                p = p.replace(dt=opts["dt_contact_factor"] * probe.stability["dt_contact"])
            sim = Simulation(p, seed=1)
            out["warnings"] = [str(w.message).split(";")[0] for w in wlist]
        if opts.get("start"):
            pos = sim.positions
            L_x, L_y = sim.box
            k = max(1, p.N // 20)
            if opts["start"] == "wall":
                pos[:k, 1] = 0.05                        # 0.45 deep in a 0.5 wall
            else:
                ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
                pos[:k] = np.column_stack([L_x / 2 + 0.5 * np.cos(ang),
                                           L_y / 2 + 0.5 * np.sin(ang)])
            sim.positions = pos
        s = sim.run(steps, sample_every=50)
        pos = sim.positions
        finite = np.all(np.isfinite(pos)) and np.all(np.isfinite(s.energy))
        if not finite:
            out.update(outcome="SILENT NaN", detail="non-finite state without an error")
        else:
            out.update(outcome="ok", detail=f"E/N = {s.energy[-1] / p.N:.3g}, "
                       f"<v_x> = {np.mean(s.v_x):.3g}, dt = {p.dt:.3g}")
    except ValueError as exc:
        out.update(outcome="refused", detail=str(exc))
    except SimulationError as exc:
        out.update(outcome="stopped", detail=str(exc))
    out["seconds"] = time.perf_counter() - t0
    return out


def stability_matrix(quick: bool = False) -> list[dict]:
    rows = []
    for label, over, opts in matrix_cells(quick):
        r = run_cell(over, opts)
        r["cell"] = label
        rows.append(r)
    return rows


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m pyflow.stability",
                                 description="Run the matrix of extremes (docs/stability.md).")
    ap.add_argument("--quick", action="store_true", help="N = 300 base, N = 2e4 large cell")
    ap.add_argument("-o", "--output", help="write the table as markdown here")
    a = ap.parse_args(argv)
    rows = stability_matrix(a.quick)
    base = _base(a.quick)
    lines = [f"Base: the paper's parameters with {base}; 600 steps, samples every 50, "
             "default monitors. Command: `python -m pyflow.stability"
             f"{' --quick' if a.quick else ''}`.", "",
             "| cell | outcome | detail | warnings | s |", "| --- | --- | --- | --- | --- |"]
    for r in rows:
        det = r["detail"].replace("|", "/")
        wr = "; ".join(r["warnings"]).replace("|", "/")
        lines.append(f"| {r['cell']} | {r['outcome']} | {det} | {wr} | {r['seconds']:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if a.output:
        Path(a.output).write_text(text)
    return 1 if any(r["outcome"] == "SILENT NaN" for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
