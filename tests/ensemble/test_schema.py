"""The config schema (pyflow.schema, pyflow.ensemble.tables): every key's rule is
enforced by the parser and named in its error, every documented default is the
parser's, the resume check's canonical form is the stored one, and Simulation and
the config check dt with one function."""
import json
import math
import warnings

import numpy as np
import pytest

import pyflow
from pyflow.engine.numerics import Monitor, Numerics
from pyflow.engine.params import Params
from pyflow.ensemble import keys
from pyflow.ensemble.config import CG_MAXITER, DEFAULT_CONFIG, ConfigError, parse_config
from pyflow.ensemble.provenance import canonical
from pyflow.ensemble.tables import TABLES
from pyflow.schema import InvalidValue, Rule, check_value, rule, rules

from configs import toml as _text

SEARCH = {"f_ext": [1e-5, 1e-3]}


def _base(table: str) -> dict:
    """A valid config as tables, with [search] when the key is one of its own."""
    t = {"model": {"N": 300, "phi": 1.2, "sigma_obs": 4.0, "f_ext": 1e-3},
         "run": {"realizations": 2, "t_max": 1000.0, "seed": 1, "energy_every": 10.0,
                 "checkpoint_every": 500.0},
         "arrest": {"window": 100.0}}
    if table == "search":
        del t["model"]["f_ext"], t["run"]["realizations"]
        t["search"] = dict(SEARCH)
    return t


def _bad_values(r: Rule):
    """Values outside the rule: past each bound, a wrong type."""
    out = []
    if r.kind in ("int", "float"):
        step = 1 if r.kind == "int" else 0.5
        if r.lo is not None:
            out.append(r.lo if r.lo_open else r.lo - step)
        if r.hi is not None:
            out.append(r.hi if r.hi_open else r.hi + step)
        out.append("x")
        if r.kind == "float":
            out.append(True)
    elif r.kind in ("choice", "choices", "str"):
        out += ["bogus", 3]
    elif r.kind == "bool":
        out.append(1)
    elif r.kind == "floats":
        out.append("x")
    elif r.kind == "names":
        out.append(3)
    return out


CASES = [(table, f.name, bad) for table, cls in TABLES.items() for f, r in rules(cls)
         for bad in _bad_values(r)]


@pytest.mark.parametrize("table,name,bad", CASES)
def test_every_rule_is_enforced_by_the_parser_naming_its_key(table, name, bad):
    t = _base(table)
    t.setdefault(table, {})[name] = bad
    with pytest.raises(ConfigError) as exc:
        parse_config(_text(t))
    assert (exc.value.table, exc.value.key) == (table, name), str(exc.value)
    assert str(exc.value).startswith(f"[{table}] {name}")


def test_every_required_key_is_required():
    required = [(t, f.name) for t, cls in TABLES.items() for f, _ in rules(cls)
                if f.default is pyflow.schema.REQUIRED]
    assert ("run", "t_max") in required and ("search", "f_ext") in required
    for table, name in required:
        t = _base(table)
        del t[table][name]
        with pytest.raises(ConfigError, match=rf"^\[{table}\] {name}: missing") as exc:
            parse_config(_text(t))
        assert exc.value.key == name


def test_every_documented_default_is_the_parsers():
    """Writing a key at its documented default (the key table's text, read back as
    TOML) means the same config as leaving it out."""
    import tomllib
    for k in keys.KEYS:
        if k.default in ("-", "required") or (k.table, k.name) == ("model", "f_ext"):
            continue
        base = _base(k.table)
        if k.table == "model":                     # the paper's system, every default
            base["model"] = {"f_ext": 1e-3}
        base.get(k.table, {}).pop(k.name, None)
        plain = _meaning(parse_config(_text(base)))
        value = tomllib.loads(f"v = {k.default}")["v"]
        base.setdefault(k.table, {})[k.name] = value
        assert _meaning(parse_config(_text(base))) == plain, k.full


def _meaning(cfg):
    """The canonical form, the monitors as the record the runs get (canonical keeps the
    [monitor] keys as written, as stores hold them)."""
    out = json.loads(canonical(cfg))
    del out["monitor"]
    return out, cfg.numerics()


def test_canonical_is_the_format_stores_hold():
    """The resume check compares canonical strings with those in existing stores: the
    form written out by hand (as stores made before the schema hold it)."""
    for text in (DEFAULT_CONFIG, _text(_base("search")),
                 _text({**_base("run"), "run": {**_base("run")["run"], "cg_maxiter": 50,
                                               "method": ["euler", "heun"],
                                               "snapshot_every": 250.0},
                        "monitor": {"wall_tol": 0.5}})):
        cfg = parse_config(text)
        want = {"cells": [p.identity() for p in cfg.cells], "realizations": cfg.realizations,
                "t_max": cfg.t_max, "seed": cfg.seed, "energy_every": cfg.energy_every,
                "snapshot_times": list(cfg.snapshot_times),
                "checkpoint_every": cfg.checkpoint_every, "skin": cfg.skin,
                "arrest": vars(cfg.arrest),
                "method": list(cfg.methods) if cfg.method_scan else cfg.method,
                "stability": cfg.stability, "monitor": cfg.monitor}
        if cfg.cg_maxiter != CG_MAXITER:
            want["cg_maxiter"] = cfg.cg_maxiter
        if cfg.search is not None:
            want["search"] = vars(cfg.search)
        assert canonical(cfg) == json.dumps(want, sort_keys=True)
    assert '"snapshot_times": [250.0, 500.0, 750.0, 1000.0]' in canonical(cfg)
    assert '"monitor": {"wall_tol": 0.5}' in canonical(cfg)


@pytest.mark.parametrize("value,kind,want", [
    (3, "float", 3.0), (3.0, "int", 3), (True, "bool", True), ([1, 2], "floats", [1.0, 2.0]),
    ("heun", "choices", "heun"), (["euler", "heun"], "choices", ["euler", "heun"]),
])
def test_check_value_coerces(value, kind, want):
    r = Rule(kind, choices=("euler", "heun") if "choice" in kind else ())
    got = check_value("t", "k", value, r)
    assert got == want and type(got) is type(want)


@pytest.mark.parametrize("value,r", [
    (2.5, Rule("int")), (True, Rule("int")), (math.nan, Rule("float")),
    (math.inf, Rule("float")), (0.0, Rule("float", lo=0.0, lo_open=True)),
    (1.0, Rule("float", hi=1.0, hi_open=True)), (1.5, Rule("float", hi=1.0)),
    (1, Rule("bool")), (["euler", "euler"], Rule("choices", choices=("euler",))),
    ([], Rule("choices", choices=("euler",))), (None, Rule("float")),
])
def test_check_value_refuses_naming_the_key(value, r):
    with pytest.raises(InvalidValue, match=r"^\[t\] k = .* is invalid: allowed range") as exc:
        check_value("t", "k", value, r)
    assert (exc.value.table, exc.value.key) == ("t", "k")


def test_params_errors_carry_the_key():
    with pytest.raises(InvalidValue) as exc:
        Params(cg_tol=1.0)
    assert exc.value.key == "cg_tol" and exc.value.table == ""
    assert isinstance(exc.value, ValueError)       # callers catching ValueError still do


def test_simulation_takes_one_numerics_record():
    p = Params(N=120, sigma_obs=3.0)
    num = Numerics(skin=0.5, method="heun", cg_maxiter=7, monitor={"wall_tol": 0.1})
    sim = pyflow.Simulation(p, seed=1, numerics=num)
    assert (sim.skin, sim.method, sim.cg_maxiter) == (0.5, "heun", 7)
    assert sim.monitor == {**Monitor().as_dict(), "wall_tol": 0.1}
    assert sim.numerics == num
    # the options one by one replace the record's fields
    sim = pyflow.Simulation(p, seed=1, numerics=num, skin=0.4, monitor={"energy_jump": 2.0})
    assert sim.skin == 0.4 and sim.method == "heun"
    assert sim.monitor == {"wall_tol": 0.1, "obstacle_tol": 1.0, "energy_jump": 2.0}
    # the same record, given to the ensemble: a config's tasks build it
    cfg = parse_config(_text({**_base("run"), "run": {**_base("run")["run"], "skin": 0.5,
                                                       "method": "heun", "cg_maxiter": 7},
                              "monitor": {"wall_tol": 0.1}}))
    assert cfg.numerics() == num
    for bad, key in ((dict(skin=-1.0), "skin"), (dict(method="rk4"), "method"),
                     (dict(monitor={"wall_tl": 0.1}), "wall_tl")):
        with pytest.raises(InvalidValue) as exc:
            pyflow.Simulation(p, seed=1, **bad)
        assert exc.value.key == key


def test_config_and_simulation_refuse_dt_with_one_check():
    """The config's refusal of an unstable dt is Simulation's, with the config's hint."""
    p = Params(N=300, sigma_obs=4.0, dt=0.25)           # 2 zeta / K = 0.2
    with pytest.raises(InvalidValue) as sim_exc:
        pyflow.Simulation(p, seed=0)
    t = _base("model")
    t["model"]["dt"] = 0.25
    t["run"].update(t_max=1000.0, energy_every=10.0, checkpoint_every=500.0)
    with pytest.raises(ConfigError) as cfg_exc:
        parse_config(_text(t))
    assert cfg_exc.value.key == sim_exc.value.key == "dt"
    assert str(cfg_exc.value) == (f"[model] {sim_exc.value} ([run] stability = 'off' to run "
                                  "anyway)")
    # a drive step above 0.5 mean diameters: the same
    fast = Params(N=300, sigma_obs=4.0, f_ext=6.0)
    with pytest.raises(InvalidValue, match="mean diameters per step") as sim_exc:
        pyflow.Simulation(fast, seed=0)
    t["model"].update(dt=0.1, f_ext=6.0)
    with pytest.raises(ConfigError) as cfg_exc:
        parse_config(_text(t))
    assert str(sim_exc.value) in str(cfg_exc.value)
    with warnings.catch_warnings(record=True) as w:     # 'warn': warned, not refused
        warnings.simplefilter("always")
        pyflow.Simulation(fast, seed=0, stability="warn")
    assert any("mean diameters per step" in str(x.message) for x in w)


def test_every_field_has_a_documented_rule():
    for table, cls in TABLES.items():
        for f, r in rules(cls):
            assert r.doc, f"[{table}] {f.name} has no doc"
            assert r.range_text(f.name), f"[{table}] {f.name} has no range"
    assert rule(next(f for f in __import__("dataclasses").fields(Numerics)
                     if f.name == "skin")).unit == "sigma-bar"
    assert np.isfinite(Numerics().skin)
