"""What every key of CONFIG.toml means: `pyflow config --explain KEY` and the key
table of docs/ensemble.md read it.  [model] keys take their defaults from Params and
their allowed ranges from Params' own rules (pyflow/engine/params.py); the other
tables' defaults from the parser (pyflow/ensemble/config.py).  A test checks that
this table and the parser know the same keys."""
from __future__ import annotations

from dataclasses import dataclass, fields

from ..engine.params import ALLOWED, Params

__all__ = ["Key", "KEYS", "explain", "find", "key_table"]


@dataclass(frozen=True)
class Key:
    table: str
    name: str
    kind: str            # int, float, bool, str, list
    default: str         # as written in TOML ("required", "-" when absent by default)
    allowed: str
    unit: str
    doc: str
    scannable: bool = False

    @property
    def full(self) -> str:
        return f"[{self.table}] {self.name}"


_MODEL_DOCS = {
    "N": ("", "number of disks"),
    "phi": ("", "packing fraction: the disks' area over the area open to centres (the "
                "channel minus the walls' layers and the obstacle); sets L_y"),
    "delta": ("sigma-bar", "polydispersity: the standard deviation of the diameters (mean 1)"),
    "gamma": ("", "aspect ratio L_x / L_y of the channel"),
    "w": ("sigma-bar", "thickness of the walls' harmonic layers at the top and bottom"),
    "sigma_obs": ("sigma-bar", "diameter of the circular obstacle at the centre"),
    "K": ("eps / sigma-bar^2", "stiffness of the harmonic walls and obstacle"),
    "alpha": ("", "exponent of the pair potential (eps/alpha)(1 - r/s_ij)^alpha: 2.5 Hertz, "
                  "2 harmonic"),
    "f_ext": ("eps / sigma-bar", "the constant drive along x on every disk (replaced by "
                                 "[search] f_ext in a drive search)"),
    "dt": ("t0", "the Euler step"),
    "zeta": ("t0 eps / sigma-bar^2", "the drag coefficient of zeta dr/dt = F"),
    "eps": ("eps", "the pair potential's energy scale"),
    "walls": ("", "true: the channel; false: a bulk box periodic in y (no walls)"),
    "sigma_obs_force": ("sigma-bar", "seed-code scene: the obstacle diameter in the force "
                                     "(sigma_obs still sizes the box)"),
    "pair_image_y": ("", "seed-code scene: pairs interact through the y boundary"),
    "boundary_substep": ("", "seed-code scene: walls and obstacle as an Euler sub-step"),
    "b": ("zeta", "bubble-bubble viscous friction: b sum_j (v_i - v_j) over the contacts"),
    "cg_tol": ("", "relative residual of the friction solve (b > 0)"),
}


def _toml(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if not isinstance(v, str) else f'"{v}"'


def _model_keys() -> list[Key]:
    out = []
    for f in fields(Params):
        unit, doc = _MODEL_DOCS[f.name]
        kind = {"int": "int", "bool": "bool"}.get(str(f.type), "float")
        out.append(Key("model", f.name, kind, _toml(f.default), ALLOWED[f.name], unit, doc,
                       scannable=True))
    out.append(Key("model", "scene", "str", "-", '"paper" or "seed_code" (or a list)', "",
                   "sets the three seed-code switches at once (docs/model.md)", True))
    return out


_OTHER = [
    ("run", "realizations", "int", "required", ">= 1", "", "realizations per parameter cell "
     "(not with [search]: a probe runs [search] runs)"),
    ("run", "t_max", "float", "required", "> 0, whole steps of dt", "t0", "the runs' length"),
    ("run", "seed", "int", "required", ">= 0", "", "with each task's identity, seeds its "
     "realization"),
    ("run", "energy_every", "float", "required", "> 0, whole steps", "t0",
     "sampling interval of the traces (energy, drag, velocity, ...)"),
    ("run", "snapshot_times", "list", "[]", "increasing times in [0, t_max], whole steps", "t0",
     "positions stored at these times (give this or snapshot_every)"),
    ("run", "snapshot_every", "float", "-", "> 0, whole steps", "t0",
     "positions stored every this much time"),
    ("run", "checkpoint_every", "float", "required", "> 0, whole steps", "t0",
     "a running task's state is saved this often (resume after a kill)"),
    ("run", "skin", "float", "0.3", "> 0", "sigma-bar", "Verlet skin (numerics only)"),
    ("run", "method", "str", '"euler"', '"euler" or "heun" (or a list: a scan)', "",
     "the integrator (the paper's: euler)"),
    ("run", "stability", "str", '"error"', '"error", "warn" or "off"', "",
     "what a dt above the stability bound does (docs/stability.md)"),
    ("run", "cg_maxiter", "int", "1000", ">= 1", "", "the friction solve's iteration bound"),
    ("arrest", "window", "float", "1000.0", "> 0, whole energy samples", "t0",
     "the arrest rule's window W (docs/arrest.md)"),
    ("arrest", "energy_rtol", "float", "1e-10", "> 0", "", "max E - min E over the window "
     "below this times |mean E|"),
    ("arrest", "disp_tol", "float", "1e-7", "> 0", "sigma-bar", "the summed largest "
     "displacement over the window below this"),
    ("arrest", "flow_vfrac", "float", "0.05", "> 0", "", "a run not arrested at t_max is "
     "flowing when its mean v_x >= this times |f_ext| / zeta, else undecided"),
    ("monitor", "wall_tol", "float", "0.25", "> 0", "sigma-bar", "run-time monitor: the "
     "deepest allowed penetration of a wall's layer"),
    ("monitor", "obstacle_tol", "float", "1.0", "> 0, below sigma_obs / 2", "sigma-bar",
     "run-time monitor: the deepest allowed penetration of the obstacle"),
    ("monitor", "energy_jump", "float", "1.0", "> 0", "", "run-time monitor: the largest "
     "relative energy jump between samples"),
    ("search", "f_ext", "list", "-", "[low, high], 0 < low < high", "eps / sigma-bar",
     "the drive search's bracket (replaces [model] f_ext)"),
    ("search", "rel_width", "float", "0.1", "0 < rel_width < 1", "", "stop when f_c's 95% "
     "interval lies within f_c (1 +- rel_width)"),
    ("search", "runs", "int", "12", ">= 1", "", "realizations at each probed drive"),
    ("search", "max_drives", "int", "12", ">= 2", "", "the budget of probes per search"),
    ("search", "screen", "int", "-", "1 to runs", "", "a new drive gets this many runs "
     "first; the rest only near f_c or on mixed verdicts"),
    ("scan", "together", "list", "-", "[model] list keys of one length (or a list of "
     "such groups)", "", "step those lists as one instead of crossing them"),
]

#: every key of CONFIG.toml
KEYS: tuple[Key, ...] = tuple(_model_keys() + [Key(*k) for k in _OTHER])


def find(query: str) -> list[Key]:
    """The keys a query names: "phi", "t_max", "run.t_max", "[run] t_max"."""
    q = query.strip().replace("[", "").replace("]", " ").replace(".", " ").split()
    if len(q) == 2:
        return [k for k in KEYS if (k.table, k.name) == (q[0], q[1])]
    if len(q) == 1:
        return [k for k in KEYS if k.name == q[0]]
    return []


def explain(query: str) -> str:
    """The text `pyflow config --explain` prints; ValueError naming the known keys.

    >>> print(explain("run.t_max"))
    [run] t_max  (float)
      the runs' length
      allowed: > 0, whole steps of dt
      default: required    unit: t0
    """
    hits = find(query)
    if not hits:
        names = ", ".join(sorted({k.name for k in KEYS}))
        raise ValueError(f"no config key {query!r}; the keys: {names}")
    blocks = []
    for k in hits:
        blocks.append("\n".join([
            f"{k.full}  ({k.kind}{', scannable: a list is a scan' if k.scannable else ''})",
            f"  {k.doc}",
            f"  allowed: {k.allowed}",
            f"  default: {k.default}" + (f"    unit: {k.unit}" if k.unit else "")]))
    return "\n\n".join(blocks)


def key_table() -> str:
    """The markdown table of every key (docs/ensemble.md carries it)."""
    rows = ["| key | type | default | allowed | unit | meaning |",
            "| --- | --- | --- | --- | --- | --- |"]
    for k in KEYS:
        rows.append(f"| `{k.full}` | {k.kind} | {k.default} | {k.allowed} | {k.unit} | "
                    f"{k.doc} |")
    return "\n".join(rows)
