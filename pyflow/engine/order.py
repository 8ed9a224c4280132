"""The disks' storage order: where in the kernels' arrays each disk sits, apart from
its label (the index users see).  Numerics only: no force, position or observable
depends on it beyond the order of the kernels' sums (rounding).

Why: the pair pass reads the positions of both disks of every listed pair and adds
into both force rows.  The Poisson start numbers the disks column by column, but the
relaxation and the flow scramble that order, so at large N a pair's two rows lie far
apart in memory and most of the pass waits on the caches (docs/benchmarks_step.md,
"Storage order").  Re-sorting the storage by columns of the list's cell size, y
within, keeps the two rows of a pair within a few columns of each other.

Simulation keeps ``order``: order[s] is the label of the disk stored in slot s (None:
the identity, as before any re-sort).  An array by label L and the same by storage S
are related by S = L[order] (to_storage) and L[order] = S (to_labels).

>>> import numpy as np
>>> x = np.array([[2.0, 0.5], [0.1, 0.9], [0.2, 0.1]])
>>> o = cell_order(x, lx=3.0, ly=1.0)
>>> o.tolist()                      # column 0 (y ascending), then column 1
[2, 1, 0]
>>> bool(np.array_equal(to_labels(to_storage(x, o), o), x))
True
"""
from __future__ import annotations

import numpy as np

__all__ = ["SORT_MIN_N", "SORT_EVERY", "SORT_COLUMN", "sort_every", "cell_order",
           "to_storage", "to_labels", "compose"]

#: from this N on, the storage is re-sorted by default: measured gain at N = 57,600
#: and none at N = 900 (docs/benchmarks_step.md), where the bits stay as they were
SORT_MIN_N = 10_000
#: default steps between re-sorts: at N = 57,600, f_ext = 1e-3, the disks move 0.1
#: mean diameters on average in 2,000 steps (a column is 1.5 wide), and a re-sort with
#: the list build it forces costs about 10 ms there, against about 1.5 s of steps
SORT_EVERY = 2000
#: the columns' width, in mean diameters: about the list's cell (cutoff + skin)
SORT_COLUMN = 1.5


def sort_every(requested: int | None, n: int) -> int:
    """Steps between re-sorts for N = n: the request, or with None the default
    (SORT_EVERY from SORT_MIN_N disks on, else 0: never)."""
    if requested is not None:
        return int(requested)
    return SORT_EVERY if n >= SORT_MIN_N else 0


def cell_order(x: np.ndarray, lx: float, ly: float, column: float = SORT_COLUMN
               ) -> np.ndarray:
    """Storage slots in column order: the permutation p (int64) such that x[p] runs
    column by column in x (columns of width `column` across [0, lx)), y ascending
    within a column, ties in the current order (a stable sort: an ordered array gives
    the identity).  One key, column (ly + 1) + y, sorted stably: a storage nearly in
    order (the usual case, the last re-sort's) sorts in about 1 ms at N = 57,600, a
    third of a two-key lexsort's time."""
    cx = np.floor(np.mod(x[:, 0], lx) / column)
    return np.argsort(cx * (ly + 1.0) + x[:, 1], kind="stable")


def to_storage(a: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """The array a (by label, first axis) in storage order (a copy)."""
    return np.array(a) if order is None else np.asarray(a)[order]


def to_labels(a: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """The array a (by storage slot, first axis) by label (a copy)."""
    if order is None:
        return np.array(a)
    out = np.empty_like(np.asarray(a))
    out[order] = a
    return out


def compose(order: np.ndarray | None, p: np.ndarray) -> np.ndarray:
    """The order after re-sorting the storage by p (new slot s holds old slot p[s])."""
    return p.astype(np.int64) if order is None else order[p]
