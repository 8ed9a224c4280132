"""Config builders for the tests: a small channel study (SMALL, seconds on one core)
as tables, with the keys a test changes, written as TOML, so that a test says what
its study differs in instead of carrying a copy of the whole file.

>>> print(config(model={"N": 120, "f_ext": 1e-3}, arrest=None), end="")
[model]
N = 120
phi = 1.2
sigma_obs = 3.0
f_ext = 0.001
[run]
realizations = 3
t_max = 400.0
seed = 11
energy_every = 5.0
checkpoint_every = 100.0
"""
import copy

#: the small study: N = 80 disks past an obstacle of diameter 3, two drives (one
#: arrests, one flows), three realizations, to t = 400
SMALL = {"model": {"N": 80, "phi": 1.2, "sigma_obs": 3.0, "f_ext": [1e-4, 1e-2]},
         "run": {"realizations": 3, "t_max": 400.0, "seed": 11, "energy_every": 5.0,
                 "checkpoint_every": 100.0},
         "arrest": {"window": 50.0}}


def tables(base=None, **changes) -> dict:
    """base (SMALL) with each table's keys changed: model={"N": 120} sets N, a key set
    to None is removed, a table set to None is removed, a new table is added."""
    out = copy.deepcopy(SMALL if base is None else base)
    for name, keys in changes.items():
        if keys is None:
            out.pop(name, None)
            continue
        t = out.setdefault(name, {})
        for k, v in keys.items():
            if v is None:
                t.pop(k, None)
            else:
                t[k] = v
    return out


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)


def toml(t: dict) -> str:
    """The TOML text of tables {name: {key: value}}."""
    return "\n".join(f"[{name}]\n" + "".join(f"{k} = {_value(v)}\n" for k, v in body.items())
                     for name, body in t.items())


def config(base=None, **changes) -> str:
    """toml(tables(base, **changes))."""
    return toml(tables(base, **changes))
