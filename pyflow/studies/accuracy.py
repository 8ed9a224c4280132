"""Speed against accuracy: ``python -m pyflow.accuracy [--quick] [--friction]
[-o docs/accuracy]``.

From one steady-state configuration of each scene, the same physical time is run with
every (integrator, dt); the reference is the finest Heun run. Reported per run: the
wall-clock cost per unit of physical time, the error of the positions after a short
time (before chaos decorrelates the trajectories), the errors of the time-averaged
energy, mean velocity and obstacle drag, and the observed order of convergence. A
second part runs realizations near the yield threshold to the arrest verdict with each
(integrator, dt) and counts how often the verdict agrees with the finest run's.

Writes OUT.md (tables) and OUT.png (error against cost); docs/accuracy.md is made by
the full study. Runs above the wall stability bound (K dt >= 2 zeta) are run anyway
(stability checks off) to show what happens; a run the monitors stop is reported as
unstable with its cause.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core)

import argparse
import math
import time
from pathlib import Path

import numpy as np

from ..ensemble.arrest import ArrestRule, final_status, first_arrest
from ..engine.params import Params
from ..engine.simulation import Simulation, SimulationError

__all__ = ["SCENES", "compare", "run_study", "main"]

SCENES = {
    "paper": dict(phi=1.2, f_ext=1e-3),            # the paper's case
    "dense-fast": dict(phi=1.3, f_ext=1e-2),
}
FULL_DTS = (0.4, 0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625)
QUICK_DTS = (0.2, 0.1, 0.05, 0.025)
KEEP = "## Recommendation"   # a section of OUT.md that a rerun keeps
SAMPLE = 0.8            # sampling interval: a whole number of steps of every dt above
T_SHORT = 3.2           # position error after this time
RELAX_SEED = 1          # the relaxed state's seed; every (method, dt) run is built with it
REFERENCE_METHOD = "heun"   # the reference: this method at the smallest dt


def _steady_state(p: Params, t_relax: float, seed: int = RELAX_SEED) -> Simulation:
    sim = Simulation(p, seed=seed)
    sim.run(int(round(t_relax / p.dt)))
    return sim


def _start(base: Simulation, seed: int, method: str, dt: float) -> Simulation:
    """A (method, dt) run that starts from base's relaxed state of the SAME system: built
    with base's seed (so the same diameters and box), then given base's positions. A
    system with other diameters would start with a fresh overlap transient."""
    sim = Simulation(base.params.replace(dt=dt), seed=seed, method=method, stability="off")
    if not (np.array_equal(sim.diameters, base.diameters) and sim.box == base.box):
        raise RuntimeError(f"seed {seed} does not rebuild the relaxed system (other "
                           "diameters): pass the seed the relaxed state was built with")
    sim.positions = base.positions
    return sim


def _run(base: Simulation, seed: int, method: str, dt: float, t_avg: float) -> dict:
    p = base.params
    sim = _start(base, seed, method, dt)
    k = int(round(SAMPLE / dt))
    out = {"method": method, "dt": dt, "status": "ok", "error": ""}
    t0 = time.perf_counter()
    try:
        s0 = sim.run(int(round(T_SHORT / dt)), sample_every=k)
        out["e_start"] = float(s0.energy[0]) / p.N      # the start state (no transient)
        out["pos_short"] = sim.unwrapped_positions
        s = sim.run(int(round((t_avg - T_SHORT) / dt)), sample_every=k)
    except SimulationError as exc:
        out.update(status="unstable", error=f"{exc.cause} at t = {exc.step * dt:g}")
        return out
    out["cost"] = (time.perf_counter() - t0) / t_avg
    keep = s.t >= T_SHORT + 0.1 * t_avg         # average after a short settling
    out["energy"] = float(np.mean(s.energy[keep])) / p.N
    out["v_x"] = float(np.mean(s.v_x[keep]))
    out["drag"] = float(np.mean(s.drag_x[keep]))
    return out


def _order(dts, errs) -> float:
    """Slope of log(error) against log(dt) by least squares over the finite errors."""
    x = np.log(np.asarray(dts, float))
    y = np.log(np.asarray(errs, float))
    ok = np.isfinite(y)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(x[ok], y[ok], 1)[0])


def compare(runs: list[dict], ref_key: tuple[str, float]) -> dict:
    """Errors of every stable run against the run whose (method, dt) is ref_key, found
    by that key (not by its place in the list); marks it with reference = True, drops
    the stored positions, and returns it."""
    refs = [r for r in runs if (r["method"], r["dt"]) == ref_key]
    if len(refs) != 1:
        raise ValueError(f"reference {ref_key}: {len(refs)} runs have it, need exactly one")
    ref = refs[0]
    if ref["status"] != "ok":
        raise ValueError(f"reference {ref_key} is {ref['status']} ({ref['error']}): "
                         "choose a smaller dt for the reference")
    ref_pos = ref["pos_short"]
    for r in runs:
        r["reference"] = r is ref
        if r["status"] != "ok" or r is ref:
            r.pop("pos_short", None)
            continue
        d = r.pop("pos_short") - ref_pos
        r["err_pos"] = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
        r["err_pos_max"] = float(np.max(np.hypot(d[:, 0], d[:, 1])))
        for k in ("energy", "v_x", "drag"):
            r["err_" + k] = abs(r[k] - ref[k]) / abs(ref[k])
    return ref


def accuracy_table(scene: str, dts, t_relax: float, t_avg: float, N: int = 900,
                   sigma_obs: float = 10.0) -> list[dict]:
    p = Params(N=N, sigma_obs=sigma_obs, **SCENES[scene])
    base = _steady_state(p, t_relax, RELAX_SEED)
    e_relaxed = base.energy() / p.N
    runs = [_run(base, RELAX_SEED, m, dt, t_avg) for m in ("euler", "heun") for dt in dts]
    compare(runs, (REFERENCE_METHOD, min(dts)))
    for r in runs:
        r["scene"] = scene
        r["e_relaxed"] = e_relaxed
    return runs


def verdict_table(dts, methods, realizations: int, f_values, t_max: float,
                  N: int = 900, sigma_obs: float = 10.0) -> list[dict]:
    """Arrest verdicts per (f_ext, method, dt) and their agreement with the finest."""
    rule = ArrestRule()
    rows = []
    for f in f_values:
        verdicts = {}
        for m in methods:
            for dt in dts:
                p = Params(N=N, phi=1.2, f_ext=f, dt=dt, sigma_obs=sigma_obs)
                vs, cost = [], 0.0
                for r in range(realizations):
                    sim = Simulation(p, seed=np.random.SeedSequence(77, spawn_key=(r,)),
                                     method=m, stability="off")
                    k = int(round(10.0 / dt))
                    mwin = int(round(rule.window / 10.0))
                    t0 = time.perf_counter()
                    tr_e, tr_d, tr_v = [], [], []
                    verdict = "undecided"
                    try:
                        while sim.time < t_max - 1e-9:
                            s = sim.run(int(round(min(1000.0, t_max - sim.time) / dt)),
                                        sample_every=k)
                            tr_e.append(s.energy)
                            tr_d.append(s.max_disp)
                            tr_v.append(s.v_x)
                            if first_arrest(np.concatenate(tr_e), np.concatenate(tr_d),
                                            mwin, rule) is not None:
                                verdict = "arrested"
                                break
                        else:
                            verdict = final_status(np.concatenate(tr_v), mwin, f, 1.0, rule)
                    except SimulationError as exc:
                        verdict = f"unstable ({exc.cause})"
                    cost += time.perf_counter() - t0
                    vs.append(verdict)
                verdicts[(m, dt)] = vs
                rows.append({"f_ext": f, "method": m, "dt": dt, "verdicts": vs,
                             "cost_s": cost})
        ref = verdicts[("heun" if "heun" in methods else methods[0], min(dts))]
        for row in rows:
            if row["f_ext"] == f:
                agree = sum(a == b for a, b in zip(row["verdicts"], ref))
                row["agreement"] = agree / len(ref)
    return rows


def _plot(runs, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    scenes = sorted({r["scene"] for r in runs})
    fig, axes = plt.subplots(len(scenes), 4, figsize=(13, 3.2 * len(scenes)), dpi=130,
                             squeeze=False)
    for row, scene in zip(axes, scenes):
        for ax, (key, lab) in zip(row, [("err_pos", "rms position error at t = 3.2"),
                                        ("err_energy", "rel. error of <E>"),
                                        ("err_v_x", "rel. error of <v_x>"),
                                        ("err_drag", "rel. error of <drag>")]):
            for m, mk in (("euler", "o-"), ("heun", "s--")):
                pts = [(r["cost"] * 1e3, r[key], r["dt"]) for r in runs
                       if r["scene"] == scene and r["method"] == m and r["status"] == "ok"
                       and r.get(key, 0) > 0]
                if pts:
                    c, e, dts = np.array(pts).T
                    ax.loglog(c, e, mk, label=m)
                    for ci, ei, di in zip(c, e, dts):
                        ax.annotate(f"{di:g}", (ci, ei), fontsize=6, alpha=0.7)
            ax.set_xlabel("cost [ms per t0]")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_title(f"{scene}: {lab}", fontsize=8)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def _settings(quick: bool) -> tuple[tuple, float, float]:
    """(dts, t_relax, t_avg) of the quick or the full study."""
    return (QUICK_DTS, 500.0, 80.0) if quick else (FULL_DTS, 2000.0, 400.0)


def _intro(runs, args, elapsed) -> list[str]:
    """How the page was made: command, date, settings, and the start-state check."""
    dts, t_relax, t_avg = _settings(args.quick)
    dt_relax = Params(N=args.N).dt
    ok = [r for r in runs if "e_start" in r]
    jump = max(abs(r["e_start"] - r["e_relaxed"]) / abs(r["e_relaxed"]) for r in ok)
    same = "exactly" if jump == 0 else f"to a relative {jump:.1e} at most"
    return ["# Speed against accuracy: integrator and dt", "",
            f"Made by `python -m pyflow.accuracy{' --quick' if args.quick else ''} -o "
            f"{args.output}` on {time.strftime('%Y-%m-%d')} in {elapsed / 60:.1f} min (this "
            "machine, one core; `--quick` is the CI-sized version and runs in the test suite "
            f"at N = 300). Each scene is relaxed once (seed {RELAX_SEED}, Euler at dt = "
            f"{dt_relax:g} from a Poisson start to t = {t_relax:g}, i.e. into steady flow); "
            "every (integrator, dt) run starts from that relaxed state of the same system "
            f"(built with seed {RELAX_SEED}: the same diameters and box, the relaxed "
            "positions), so there is no start transient: the energy at each run's first "
            f"sample equals the relaxed energy {same}. All runs "
            f"cover the same physical time t_avg = {t_avg:g}; the reference is "
            f"{REFERENCE_METHOD.capitalize()} at dt = {min(dts):g}. Position errors are at "
            f"t = {T_SHORT} (before chaos decorrelates the runs); the averages are over "
            f"t = {T_SHORT + 0.1 * t_avg:g} to {t_avg:g}. Costs include sampling every "
            f"{SAMPLE} t0; they are single runs on a machine whose speed wanders by tens of "
            "percent (docs/benchmarks.md), so compare them within a row block (`python -m "
            "pyflow.bench --scenes` gives the interleaved per-step ratio). dt >= 2 "
            "zeta/K (0.2 here) is refused by default and was run with the checks off. The "
            "plot (error against cost, dt labelled) is the PNG of the same name.", ""]


def _md(runs, orders, verdicts, args, elapsed) -> str:
    lines = _intro(runs, args, elapsed)
    for scene in sorted({r["scene"] for r in runs}):
        p = SCENES[scene]
        lines += [f"### Scene {scene}: phi = {p['phi']}, f_ext = {p['f_ext']}, N = {args.N}",
                  "", "| method | dt | status | cost [ms/t0] | rms pos. err (t=3.2) | max pos. "
                  "err | rel. err <E> | rel. err <v_x> | rel. err <drag> |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in runs:
            if r["scene"] != scene:
                continue
            if r["status"] != "ok":
                lines.append(f"| {r['method']} | {r['dt']:g} | {r['status']}: {r['error']} "
                             "| | | | | | |")
                continue
            if r["reference"]:
                lines.append(f"| {r['method']} | {r['dt']:g} | reference | "
                             f"{1e3 * r['cost']:.2f} | | | | | |")
                continue
            lines.append(f"| {r['method']} | {r['dt']:g} | ok | {1e3 * r['cost']:.2f} | "
                         f"{r['err_pos']:.2e} | {r['err_pos_max']:.2e} | "
                         f"{r['err_energy']:.2e} | {r['err_v_x']:.2e} | {r['err_drag']:.2e} |")
        o = orders[scene]
        lines += ["", "Observed order (slope of log error against log dt, positions, over "
                  "the stable runs with dt <= 0.1 but the reference): Euler "
                  f"{o['euler']:.2f}, Heun {o['heun']:.2f}.", ""]
    if verdicts:
        lines += ["### Arrest verdicts near the threshold (phi = 1.2)", "",
                  "| f_ext | method | dt | verdicts | agreement with the finest | cost [s] |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for v in verdicts:
            lines.append(f"| {v['f_ext']:g} | {v['method']} | {v['dt']:g} | "
                         f"{', '.join(v['verdicts'])} | {100 * v['agreement']:.0f}% | "
                         f"{v['cost_s']:.1f} |")
    return "\n".join(lines) + "\n"


def run_study(args) -> tuple[list, dict, list]:
    dts, t_relax, t_avg = _settings(args.quick)
    runs, orders = [], {}
    for scene in SCENES:
        rs = accuracy_table(scene, dts, t_relax, t_avg, N=args.N, sigma_obs=args.sigma_obs)
        runs += rs
        orders[scene] = {}
        for m in ("euler", "heun"):
            pts = [(r["dt"], r["err_pos"]) for r in rs if r["method"] == m and
                   r["status"] == "ok" and not r["reference"] and r.get("err_pos", 0) > 0
                   and r["dt"] <= 0.1]
            orders[scene][m] = _order(*zip(*pts)) if len(pts) >= 2 else float("nan")
    if args.quick:
        verdicts = verdict_table((0.1, 0.05), ("euler",), 2, (5e-4,), 3000.0, N=args.N,
                                 sigma_obs=args.sigma_obs)
    else:
        verdicts = verdict_table((0.1, 0.05, 0.025), ("euler", "heun"), args.realizations,
                                 (1e-4, 5e-4), 30000.0, N=args.N, sigma_obs=args.sigma_obs)
    return runs, orders, verdicts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.accuracy", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a CI-sized study (< 2 minutes)")
    ap.add_argument("-o", "--output", default="accuracy", help="OUT: writes OUT.md, OUT.png")
    ap.add_argument("--N", type=int, default=900)
    ap.add_argument("--sigma-obs", type=float, default=10.0, dest="sigma_obs")
    ap.add_argument("--realizations", type=int, default=4,
                    help="realizations per verdict cell (full study)")
    ap.add_argument("--friction", action="store_true",
                    help="the friction solve against cg_tol instead (pyflow.studies."
                         "accuracy_friction; writes OUT.md only)")
    args = ap.parse_args(argv)
    if args.friction:
        from .accuracy_friction import main as friction_main
        return friction_main(quick=args.quick, out=args.output)
    t0 = time.perf_counter()
    runs, orders, verdicts = run_study(args)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    md = _md(runs, orders, verdicts, args, time.perf_counter() - t0)
    old = out.with_suffix(".md")
    if old.exists() and KEEP in old.read_text():        # keep the hand-written part
        md += "\n" + old.read_text()[old.read_text().index(KEEP):]
    out.with_suffix(".md").write_text(md)
    _plot(runs, out.with_suffix(".png"))
    print(md)
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
