"""Gravitational potential energy.

With ``g`` the gravitational acceleration (pointing down, e.g. (0, 0, −9.81) m/s²) the potential
energy is U = −Σ μᵢ g·pᵢ. The paper prints +Σ μᵢ gᵀpᵢ, which would make a chain float up.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

__all__ = ["gravity_energy", "gravity_energy_sym"]


def gravity_energy(masses: ArrayLike, g: ArrayLike, positions: ArrayLike) -> float:
    """U = −Σ μᵢ g·pᵢ in J; masses (n,) in kg, g (3,) in m/s², positions (n, 3) in m."""
    masses = np.asarray(masses, dtype=float)
    return float(-np.sum(masses * (np.asarray(positions, dtype=float) @ np.asarray(g, float))))


def gravity_energy_sym(mass: float, g: ca.SX, position: ca.SX) -> ca.SX:
    """CasADi version of :func:`gravity_energy` for one mass (kg) at ``position`` (3-vector, m)."""
    return -mass * ca.dot(g, position)
