"""The arrays of a checkpoint (Simulation.get_state / set_state): their shapes and
dtypes, and the checks that refuse a bad one, naming the key, before anything reaches
the kernels (older checkpoints' layouts accepted)."""
from __future__ import annotations

import numpy as np

from .kernels import CONTACT_HASH_MOD, CTR, EST, WRAP_LOG2

__all__ = ["STATE", "check_state", "check_positions"]


#: the arrays of a checkpoint (Simulation.get_state): key -> (shape, dtype); "N" is the
#: particle count.  Older checkpoints may hold img as (N,) (x periods only), ctr and
#: est with fewer slots (the missing ones 0, but contact_hash -1: unknown) and no v
#: (zeros: made before friction existed, so b = 0 and v unused); check_state accepts
#: those.  A checkpoint of a re-sorted storage adds "order" (pyflow.engine.order: the
#: label of each storage slot; absent: the identity), which check_state returns as
#: None or int64.
STATE = {"x": (("N", 2), np.float64), "img": (("N", 2), np.int32),
         "xref": (("N", 2), np.float64), "xs": (("N", 2), np.float64),
         "ctr": ((CTR.size,), CTR.dtype), "est": ((EST.size,), EST.dtype),
         "diameters": (("N",), np.float64), "v": (("N", 2, 3), np.float64)}
#: the slots ctr had in older checkpoints: before friction, before the contacts'
#: fingerprint
_CTR_LEGACY = (5, 8)


def _array(state: dict, key: str, n: int) -> np.ndarray:
    shape, dtype = STATE[key]
    want = tuple(n if s == "N" else s for s in shape)
    if key == "v" and key not in state:
        return np.zeros((n, 2, 3))
    if key not in state:
        raise ValueError(f"state lacks {key!r}: expected an array of shape {want} "
                         f"({np.dtype(dtype).name})")
    a = np.asarray(state[key])
    target = np.dtype(dtype)
    ok_kind = a.dtype.kind in ("iu" if target.kind == "i" else "fiu")
    legacy = (key == "img" and a.shape == (n,)) or \
        (key == "est" and a.ndim == 1 and 1 <= a.shape[0] <= EST.size) or \
        (key == "ctr" and a.ndim == 1 and a.shape[0] in _CTR_LEGACY)
    if (a.shape != want and not legacy) or not ok_kind:
        raise ValueError(f"state[{key!r}] is a {a.dtype.name} array of shape {a.shape}: "
                         f"expected shape {want} ({target.name})")
    if target.kind == "i" and a.size:            # no silent wrap-around in the cast
        lim = 2**WRAP_LOG2 if key == "img" else np.iinfo(target).max
        far = np.abs(a.astype(np.float64)) >= lim
        if np.any(far):
            i = int(np.argwhere(far)[0, 0])
            raise ValueError(f"state[{key!r}] row {i} is {a[i]}: allowed range |value| < "
                             f"{lim}")
    return a.astype(target)


def check_state(state: dict, n: int) -> dict[str, np.ndarray]:
    """Validate a checkpoint for N = n disks; returns its arrays converted to the
    kernels' dtypes and shapes (img as (N, 2), est with all its slots).  Raises
    ValueError naming the key, what it is and what is expected."""
    out = {k: _array(state, k, n) for k in STATE}
    d = out["diameters"]
    if not np.all(np.isfinite(d) & (d > 0)):
        i = int(np.argmin(np.isfinite(d) & (d > 0)))
        raise ValueError(f"state['diameters'] must be finite and > 0: disk {i} has {d[i]}")
    if out["img"].ndim == 1:                      # x periods only
        out["img"] = np.column_stack([out["img"], np.zeros(n, np.int32)])
    est = np.zeros(EST.size)
    est[:len(out["est"])] = out["est"]
    out["est"] = est
    ctr = np.zeros(CTR.size, CTR.dtype)
    ctr[CTR.index["contact_hash"]] = -1
    ctr[:len(out["ctr"])] = out["ctr"]
    out["ctr"] = ctr
    ctr = dict(zip(CTR.names, out["ctr"].tolist()))
    if ctr["step"] < 0 or ctr["sampled"] < -1 or ctr["rebuild"] not in (0, 1) \
            or ctr["builds"] < 0 or ctr["pairs"] < 0 or ctr["cg"] < 0 \
            or not 0 <= ctr["cg_mark"] <= ctr["cg"] or ctr["vhist"] not in (0, 1, 2, 3) \
            or not -1 <= ctr["contact_hash"] < CONTACT_HASH_MOD \
            or ctr["contact_jump"] not in (0, 1):
        raise ValueError(f"state['ctr'] = {ctr} is invalid: allowed step >= 0, sampled "
                         ">= -1, rebuild 0 or 1, builds >= 0, pairs >= 0, "
                         "0 <= cg_mark <= cg, vhist 0 to 3, "
                         f"-1 <= contact_hash < {CONTACT_HASH_MOD}, contact_jump 0 or 1")
    if not np.all(np.isfinite(out["v"])):
        i = int(np.argwhere(~np.isfinite(out["v"]))[0, 0])
        raise ValueError(f"state['v'] must be finite: particle {i} is {out['v'][i]}")
    e = dict(zip(EST.names, est.tolist()))
    if not (np.isfinite(e["skin"]) and e["skin"] >= 0 and e["pending"] in (0.0, 1.0)
            and not np.isinf(e["energy"])):
        raise ValueError(f"state['est'] = {e} is invalid: allowed energy finite or NaN, "
                         "skin >= 0 (0: nominal), pending 0 or 1")
    out["order"] = _order(state, n)
    return out


def _order(state: dict, n: int) -> np.ndarray | None:
    """The optional storage order (pyflow.engine.order): None when absent (the
    identity: checkpoints made before any re-sort, or before re-sorts existed), else a
    permutation of 0..n-1 as int64."""
    if state.get("order") is None:
        return None
    a = np.asarray(state["order"])
    if a.shape != (n,) or a.dtype.kind not in "iu" or \
            not np.array_equal(np.sort(a), np.arange(n)):
        raise ValueError(f"state['order'] is a {a.dtype.name} array of shape {a.shape}: "
                         f"expected a permutation of 0..{n - 1} (shape ({n},), integer)")
    return a.astype(np.int64)


def check_positions(name: str, pos: np.ndarray, box) -> None:
    """Refuse (ValueError naming the particle) a non-finite coordinate or one 2^30 box
    lengths or more from the box, before any kernel sees it (the kernels' wrap would
    otherwise take floor() of it)."""
    bad = ~np.isfinite(pos)
    if np.any(bad):
        i = int(np.argwhere(bad)[0, 0])
        raise ValueError(f"{name} must be finite: particle {i} is {pos[i]}")
    far = np.abs(pos) >= 2.0**WRAP_LOG2 * np.asarray(box, dtype=np.float64)
    if np.any(far):
        i = int(np.argwhere(far)[0, 0])
        raise ValueError(f"{name} of particle {i} is {pos[i]}: allowed range |x| < "
                         f"2^{WRAP_LOG2} L_x and |y| < 2^{WRAP_LOG2} L_y, box {tuple(box)}")
