"""The ensemble layer: configs (config), one task run in chunks (task), the arrest rule
(arrest), the MPI driver (driver) and its command line (``python -m pyflow.ensemble``).
"""
from .config import ConfigError, EnsembleConfig, load_config, parse_config
from .driver import critical_forces, format_table, main, mpi_world, run_ensemble, summary_table

__all__ = ["ConfigError", "EnsembleConfig", "load_config", "parse_config", "run_ensemble",
           "summary_table", "critical_forces", "format_table", "main", "mpi_world"]
