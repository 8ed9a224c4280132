"""pyflow: overdamped soft disks driven past an obstacle in a channel.

Reproduces and extends the model of the seed study (see docs/model.md):
Fortran kernels (linked cells, forces, Euler steps) under a Python API.

The names below are imported on first use, so that the command-line entry points
(python -m pyflow.ensemble, pyflow.bench) can pin BLAS threads before numpy loads.
"""
__version__ = "0.1.0"
__all__ = ["Params", "Numerics", "Monitor", "Simulation", "Samples", "SimulationError",
           "__version__"]

_LAZY = {"Params": "engine.params", "Simulation": "engine.simulation",
         "Numerics": "engine.numerics", "Monitor": "engine.numerics",
         "Samples": "engine.simulation",
         "SimulationError": "engine.simulation"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'pyflow' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
