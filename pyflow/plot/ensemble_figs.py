"""Figures of whole ensembles: flow fraction, drag, drag against velocity (one or
several stores), and A-bar against delta (one store).  Every number drawn comes from
pyflow.analysis.ensemble, the same functions the summary table and pyflow.results
use; these functions only draw (each takes an optional matplotlib Axes)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..analysis import ensemble as red
from ..analysis.flow import fc_text
from ..store import StoreError
from .draw import line_label, new_axes, tidy_ticks
from .errors import PlotError

__all__ = ["store_lines", "estimators", "fig_flow_fraction", "fig_drag", "fig_drag_velocity",
           "fig_anisotropy"]


def _pooled_cells(enss, select) -> list:
    """CellSummaries over several stores of one model: a cell (parameters and method)
    present in several stores pools their runs."""
    groups: dict = {}
    chosen = []
    for ens in enss:
        try:
            chosen.append((ens, ens.select(**select) if select else list(ens)))
        except StoreError as exc:
            raise PlotError(f"--{exc}") from None
    why = red.duplicate_realization([(str(e.path), recs) for e, recs in chosen])
    if why is not None:
        raise PlotError(f"--pool: {why}")
    for ens, recs in chosen:
        for rec in recs:
            key = red.cell_key(rec.params, rec.method)
            groups.setdefault(key, (rec.params, rec.method, []))[2].append((ens, rec.task_id))
    return [red.cell_summary(p, (e[t] for e, t in refs), m) for p, m, refs in groups.values()]


def _select(ens, select):
    try:
        return red.cells_of(ens, select)
    except StoreError as exc:                 # an unknown --select key
        raise PlotError(f"--{exc}") from None


def store_lines(enss, opt) -> list[tuple[str, dict]]:
    """[(label prefix, {line key: [CellSummary by f_ext]})] per store (one entry when
    pooled); the key always names phi, then whatever else varies."""
    if opt.labels is not None and len(opt.labels) != (1 if opt.pool else len(enss)):
        raise PlotError(f"--labels gives {len(opt.labels)} label(s) for {len(enss)} store(s)")
    if opt.pool:
        sets = [(opt.labels[0] if opt.labels else "", _pooled_cells(enss, opt.select), "the stores")]
    else:
        sets = [(opt.labels[i] if opt.labels else (Path(e.path).stem if len(enss) > 1 else ""),
                 _select(e, opt.select), str(e.path)) for i, e in enumerate(enss)]
    out = []
    for pre, cells, where in sets:
        if not cells:
            raise PlotError(f"{where} hold(s) no finished task (after --select)")
        by_line = {}
        for key, cs in red.lines(cells, "f_ext").items():
            if "phi" not in dict(key):
                key = (("phi", cs[0].params.phi),) + key
            by_line[key] = cs
        out.append((pre + ": " if pre else "", by_line))
    return out


def estimators(enss, opt) -> list[str]:
    """The f_c estimator of each entry of store_lines: a drive search's store reads f_c
    as its search does ('likelihood'); a fixed scan's, and a pool that holds one, by
    interpolation (pyflow.analysis.ensemble.line_critical_force)."""
    kinds = ["likelihood" if e.searches is not None else "interpolation" for e in enss]
    if opt.pool:
        return ["likelihood" if all(k == "likelihood" for k in kinds) else "interpolation"]
    return kinds


def fig_flow_fraction(enss, opt, ax=None):
    """Flow fraction against f_ext (log axis) per phi, Wilson intervals, f_c."""
    fig, ax = new_axes(ax, wide=False)
    for (pre, by_line), est in zip(store_lines(enss, opt), estimators(enss, opt)):
        for key, cs in sorted(by_line.items(), key=lambda kv: str(kv[0])):
            if any(c.params.f_ext <= 0 for c in cs):
                raise PlotError(f"{line_label(key, tex=False)}: the flow-fraction figure needs "
                                "f_ext > 0 (log axis)")
            cs = [c for c in cs if c.decided > 0]
            f = np.array([c.params.f_ext for c in cs])
            frac = np.array([c.flow_fraction for c in cs])
            lo = np.array([c.ff_low for c in cs])
            hi = np.array([c.ff_high for c in cs])
            lab = pre + line_label(key)
            fc = red.line_critical_force(cs, estimator=est) if cs else {"f_c": math.nan}
            if cs and (math.isfinite(fc["f_c"]) or fc.get("below_range")):
                lab += ", $f_c$ " + (fc_text(fc, digits=2, scan="drives")
                                     if math.isfinite(fc["f_c"]) else
                                     f"< {min(c.params.f_ext for c in cs):.2g}")
            ax.errorbar(f, frac, yerr=[frac - lo, hi - frac], marker="o", capsize=3,
                        label=lab)
    ax.set_xscale("log")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel(r"$f^{\rm ext}$ [$\epsilon/\bar\sigma$]")
    ax.set_ylabel("flow fraction (95% Wilson)")
    tidy_ticks(ax)
    ax.legend(fontsize=7)
    ax.set_title(opt.title or "fraction of flowing runs", fontsize=9)
    return fig


def fig_drag(enss, opt, ax=None):
    """Mean drag on the obstacle against f_ext per phi (per-run means of
    pyflow.analysis.ensemble.run_means; error over runs)."""
    fig, ax = new_axes(ax, wide=False)
    ns, frs = set(), set()
    for pre, by_line in store_lines(enss, opt):
        for key, cs in sorted(by_line.items(), key=lambda kv: str(kv[0])):
            cs = [c for c in cs if c.runs]
            if not cs:
                continue
            ns |= {c.params.N for c in cs}
            frs |= {c.params.f_ext for c in cs}
            f = np.array([c.params.f_ext for c in cs])
            m = np.array([c.drag[0] for c in cs])
            e = np.nan_to_num(np.array([c.drag[1] for c in cs]))   # one run: no error bar
            ax.errorbar(f, m, yerr=e, marker="o", capsize=3, label=pre + line_label(key))
    if not ns:
        raise PlotError(f"no task in {', '.join(str(e.path) for e in enss)} has drag samples")
    fr = np.array(sorted(frs))
    for n in sorted(ns):
        ax.plot(fr, n * fr, "k:", lw=0.8, label=rf"$N f^{{\rm ext}}$ (N = {n})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$f^{\rm ext}$ [$\epsilon/\bar\sigma$]")
    ax.set_ylabel(r"drag $F_x$ [$\epsilon/\bar\sigma$]")
    tidy_ticks(ax)
    ax.legend(fontsize=7)
    ax.set_title(opt.title or "force of the particles on the obstacle", fontsize=9)
    return fig


def fig_drag_velocity(enss, opt, ax=None):
    """Drag against mean velocity per phi: flowing runs, arrested ones at v = 0; the
    line joins the cells where every run moves."""
    fig, ax = new_axes(ax, wide=False)
    drawn = 0
    for si, (pre, by_line) in enumerate(store_lines(enss, opt)):
        for li, (key, cs) in enumerate(sorted(by_line.items(), key=lambda kv: str(kv[0]))):
            color = f"C{(si * 4 + li) % 10}"
            pts, held = [], []
            for c in cs:
                flow = [(m.v_x, m.drag_x) for m in c.runs if m.status in red.FLOWING]
                held += [m.drag_x for m in c.runs if m.status == "arrested"]
                if flow:
                    v, d = np.array(flow).T
                    ax.plot(v, d, ".", color=color, alpha=0.3, ms=3)
                if c.all_flowing and c.runs:
                    pts.append((c.velocity[0], c.drag[0]))
                drawn += len(c.runs)
            if pts:
                v, d = np.array(pts).T
                ax.plot(v, d, "o-", color=color, label=pre + line_label(key))
            if held:
                ax.plot(np.zeros(len(held)), held, "x", color=color, ms=5,
                        label=pre + line_label(key) + " arrested (v = 0)")
    if not drawn:
        raise PlotError(f"no task in {', '.join(str(e.path) for e in enss)} has drag samples")
    ax.set_xlim(left=-2e-4)
    ax.set_ylim(bottom=0)
    ax.set_xlabel(r"mean velocity $\langle v_x \rangle$ [$\bar\sigma/t_0$]")
    ax.set_ylabel(r"drag $F_x$ [$\epsilon/\bar\sigma$]")
    tidy_ticks(ax, n_linear=4)
    ax.legend(fontsize=7)
    ax.set_title(opt.title or "drag against velocity (per-run means)", fontsize=9)
    return fig


def anisotropy_data(ens, lags, select=None, local_bins=None) -> dict:
    """pyflow.analysis.ensemble.abar_lines of a store (after select): one A-bar table
    per combination of the other parameters it varies (key () when only delta
    varies)."""
    recs = ens.select(**select) if select else list(ens)
    try:
        return red.abar_lines(recs, lags, "delta", local_bins)
    except ValueError as exc:                 # irregular snapshots: the message says
        raise PlotError(str(exc)) from None


def fig_anisotropy(ens, opt, ax=None):
    """A-bar against delta for several lags (an anisotropy ensemble)."""
    with_snaps = [r for r in ens if len(r.snapshot_times) >= 2]
    if not with_snaps:
        raise PlotError(f"no task in {ens.path} has snapshots; A-bar needs snapshot series "
                        "(set [run] snapshot_every)")
    t = with_snaps[0].snapshot_times
    lags, note = opt.lags, ""
    if lags is None:
        lags, fallback = red.default_lags(t)
        note = f" (lags of the snapshots: the paper's {red.PAPER_LAGS} do not fit)" \
            if fallback else ""
    lines = anisotropy_data(ens, lags, opt.select)
    if not any(lag in per for table in lines.values() for per in table.values()
               for lag in lags):
        raise PlotError(f"no snapshot pair at lags {lags} inside the steady windows of "
                        f"{ens.path}")
    fig, ax = new_axes(ax, wide=False)
    styles = ("-", "--", ":", "-.")
    markers = ("o", "s", "^", "D", "v", "P")
    for n, (combo, table) in enumerate(lines.items()):
        pre = line_label(combo) + ", " if combo else ""
        for i, lag in enumerate(lags):
            pts = [(dl, *table[dl][lag][:2]) for dl in sorted(table) if lag in table[dl]]
            if pts:
                x, y, e = np.array(pts).T
                ax.errorbar(x, y, yerr=np.nan_to_num(e), marker=markers[i % len(markers)],
                            capsize=3,
                            color=f"C{n}" if combo else None,
                            ls=styles[i % len(styles)] if combo else "-",
                            label=pre + rf"$\Delta t$ = {lag:g}")
    ax.set_xlabel(r"polydispersity $\delta$")
    ax.set_ylabel(r"$\overline{A}$")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title(opt.title or r"anisotropy of non-affine displacements" + note, fontsize=9)
    return fig
