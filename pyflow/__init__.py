"""pyflow: overdamped soft disks driven past an obstacle in a channel.

Reproduces and extends the model of the seed study (see docs/model.md):
Fortran kernels (linked cells, forces, Euler steps) under a Python API.
"""
from .params import Params
from .simulation import Samples, Simulation, SimulationError

__version__ = "0.1.0"
__all__ = ["Params", "Simulation", "Samples", "SimulationError", "__version__"]
