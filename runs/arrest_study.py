"""Analyse runs/arrest_study.toml: per run, the quiet-window statistics behind the
arrest rule (docs/arrest.md).

    python runs/arrest_study.py arrest_study.h5 [--window 1000]

D(t): sum over the window [t - W, t] of the largest per-interval particle
displacement (the rule's displacement bound); S(t): (max E - min E) / |mean E| over
the window.  For each tolerance pair it prints when the rule would first declare the
run arrested and the largest D after that moment (a false arrest would show D > tol).
"""
import argparse

import h5py
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

TOLS = [(1e-6, 1e-9), (1e-7, 1e-10), (1e-9, 1e-12)]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("store")
    ap.add_argument("--window", type=float, default=1000.0)
    a = ap.parse_args()
    with h5py.File(a.store) as fh:
        for name, g in sorted(fh["tasks"].items()):
            tr = g["traces"]
            t = tr["t"][()]
            e = tr["e_pair"][()] + tr["e_wall"][()] + tr["e_obs"][()]
            d = tr["max_disp"][()]
            m = int(round(a.window / (t[1] - t[0])))
            D = sliding_window_view(d[1:], m).sum(axis=1)       # direct sums: no cancellation
            W = sliding_window_view(e, m + 1)
            S = (W.max(axis=1) - W.min(axis=1)) / np.abs(W.mean(axis=1))
            tk = t[m:]
            f = g.attrs["param_f_ext"]
            v = tr["v_x"][-m:].mean() / f
            cols = [f"{name} phi={g.attrs['param_phi']:.3g} f={f:.0e} v/f={v:+.1e}",
                    f"floor D={np.median(D[-50:]):.0e} S={np.median(S[-50:]):.0e}"]
            for dt_, et in TOLS:
                ok = (D <= dt_) & (S <= et)
                if ok.any():
                    k = int(np.argmax(ok))
                    cols.append(f"[{dt_:.0e}] t_arrest={tk[k] - a.window:.0f} "
                                f"D_after<={D[k:].max():.0e}")
                else:
                    cols.append(f"[{dt_:.0e}] never (min D {D.min():.0e})")
            print(" | ".join(cols))


if __name__ == "__main__":
    main()
