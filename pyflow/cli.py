"""The `pyflow` command: one entry point for every job.

    pyflow run [CONFIG.toml] [-o OUT.h5] ...   an ensemble (under mpirun for ranks)
    pyflow summary OUT.h5 ...                  the flow-fraction table and f_c lines
    pyflow tasks OUT.h5 ...                    every task with its parameters and status
    pyflow check OUT.h5 ...                    is every file of a store intact
    pyflow plot FIGURE OUT.h5 -o FIG.png ...   figures (--list), fields, movies
    pyflow export OUT.h5 TASK ...              extended XYZ for OVITO
    pyflow study NAME ...                      the studies (pyflow study --list)
    pyflow bench ...                           the engine's benchmarks
    pyflow config --example | --explain KEY | --keys
    pyflow --version

Each subcommand takes the options of the module it runs (`pyflow run --help`), and
every `python -m pyflow.X` command works as before."""
from __future__ import annotations

from . import _threads  # noqa: F401  (before numpy: one core per process)

import importlib
import sys

__all__ = ["main", "COMMANDS", "STUDIES"]

#: subcommand -> (module, argv prefix, one line)
COMMANDS = {
    "run": ("pyflow.ensemble.driver", [], "an ensemble: CONFIG.toml (default: the embedded "
            "small yield-drag scan) -> OUT.h5; mpirun -n P pyflow run ... for P ranks"),
    "summary": ("pyflow.ensemble.driver", ["summary"], "the flow-fraction table and f_c "
                "lines of a store (--at T: as it stood at time T)"),
    "tasks": ("pyflow.ensemble.driver", ["tasks"], "every task of a store with its "
              "parameters and status"),
    "check": ("pyflow.ensemble.driver", ["check"], "is every file of a store intact "
              "(checksums); --set-aside moves damaged ones away"),
    "plot": ("pyflow.plot.cli", [], "figures of a store (--list), the averaged fields, "
             "movies (plot movie STORE TASK -o flow.mp4)"),
    "export": ("pyflow.export", [], "a task's snapshots as extended XYZ (OVITO)"),
    "bench": ("pyflow.studies.bench", [], "the engine's benchmarks (--friction, --seed-code, "
              "--store, ...)"),
}

#: study name -> (module, one line)
STUDIES = {
    "results": ("pyflow.studies.results", "the comparison with the paper (docs/results.md)"),
    "accuracy": ("pyflow.studies.accuracy", "Euler against Heun over dt (docs/accuracy.md)"),
    "stability": ("pyflow.studies.stability", "the matrix of extremes (docs/stability.md)"),
    "convergence": ("pyflow.studies.convergence", "f_c against the numerics "
                    "(docs/convergence.md)"),
    "search-cost": ("pyflow.studies.search_cost", "what f_c costs, searched against a grid"),
    "yield-drag-scaling": ("pyflow.studies.yield_drag_scaling", "F_y against obstacle size, "
                           "channel width and phi"),
    "fields-comparison": ("pyflow.studies.fields_comparison", "the flow features against "
                          "f_ext, delta and b (the foam experiments)"),
    "bench-fields": ("pyflow.studies.bench_fields", "the cost of the averaged fields and movies"),
    "friction": ("pyflow.studies.friction", "arrest with and without bubble-bubble friction"),
    "friction-starts": ("pyflow.studies.friction_starts", "where the friction solve's "
                        "iterations go"),
    "contact-stability": ("pyflow.studies.contact_stability", "the contact warning against "
                          "measurement"),
    "fault-storm": ("pyflow.studies.fault_storm", "random faults against an uninterrupted run"),
}


def _usage() -> str:
    lines = [__doc__.split("\n\n")[0], "", "commands:"]
    for name, (_, _, doc) in COMMANDS.items():
        lines.append(f"  {name:10s} {doc}")
    lines.append(f"  {'study':10s} a study: {', '.join(STUDIES)}")
    lines.append(f"  {'config':10s} --example (the default config), --explain KEY, --keys")
    lines.append(f"  {'--version':10s} the version and the git commit of this installation")
    return "\n".join(lines)


def _version() -> str:
    """The version and the commit: git's answer where the package is a checkout (an
    editable install), else the commit recorded when it was built."""
    from . import __version__
    from .ensemble.provenance import git_commit
    commit = git_commit()
    if commit == "unknown":
        from . import _buildinfo
        commit = getattr(_buildinfo, "GIT_COMMIT", "unknown") + " at build"
    return f"pyflow {__version__} (git {commit})"


def _call(module: str, argv: list[str]) -> int:
    rc = importlib.import_module(module).main(argv)
    return int(rc or 0)


def _study(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help", "--list"):
        print("pyflow study NAME [options] (NAME --help for its options):")
        for name, (_, doc) in STUDIES.items():
            print(f"  {name:20s} {doc}")
        return 0 if argv else 2
    name = argv[0]
    if name not in STUDIES:
        print(f"pyflow study: unknown study {name!r}: one of {', '.join(STUDIES)}",
              file=sys.stderr)
        return 2
    return _call(STUDIES[name][0], argv[1:])


def _config(argv: list[str]) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="pyflow config", description="the ensemble config: "
                                 "an example, or what a key means")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--example", action="store_true", help="print the default config "
                   "(pyflow run without CONFIG runs it)")
    g.add_argument("--explain", metavar="KEY", help='what a key means: "phi", "t_max", '
                   '"run.t_max" or "[run] t_max"')
    g.add_argument("--keys", action="store_true", help="the table of every key (markdown)")
    a = ap.parse_args(argv)
    if a.example:
        from .ensemble.config import DEFAULT_CONFIG
        print(DEFAULT_CONFIG, end="")
        return 0
    from .ensemble import keys
    if a.keys:
        print(keys.key_table())
        return 0
    try:
        print(keys.explain(a.explain))
    except ValueError as exc:
        print(f"pyflow config: error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "--version":
        print(_version())
        return 0
    if cmd == "study":
        return _study(rest)
    if cmd == "config":
        return _config(rest)
    if cmd not in COMMANDS:
        print(f"pyflow: unknown command {cmd!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module, prefix, _ = COMMANDS[cmd]
    return _call(module, prefix + rest)


if __name__ == "__main__":
    sys.exit(main())
