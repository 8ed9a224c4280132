"""Plasticity analysis of stored snapshots (paper, anisotropy section and appendices).

Positions are (N, 2) float64 arrays as stored, x periodic with L_x, y not periodic;
box = (L_x, L_y).  Everything is vectorised (scipy.spatial for neighbour pairs).
"""
from .d2min import d2min
from .displacement import anisotropy, anisotropy_tensor, displacements, mean_anisotropy, nonaffine
from .flow import critical_force, flow_curve, wilson_interval
from .neighbors import neighbor_change
from .rdf import first_minimum, rdf
from .steady import steady_window

__all__ = ["displacements", "rdf", "first_minimum", "d2min", "neighbor_change", "nonaffine",
           "anisotropy", "anisotropy_tensor", "mean_anisotropy", "steady_window",
           "critical_force", "flow_curve", "wilson_interval"]
