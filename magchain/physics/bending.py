"""Bending energy of a skin or rod segment between two link directions.

The paper writes the bend angle as tan θ = (a×b)/(a·b), which is a vector in 3-D; we use the angle
between consecutive links, θ = atan2(|a×b|, a·b). The segment of a circular arc whose chord
endpoints sit at the contact points has radius ρ = (d/2)cot(θ/2), so its strain energy is

    U = E·I·θ/(2ρ) = (E·I/d)·θ·tan(θ/2) = (E·I/d)·(θ/sin θ)·(1 − cos θ).

Written in h = 1 − cos θ, ``θ/sin θ = acos(1 − h)/√(h(2 − h))`` is analytic at h = 0 (the straight
segment, where every solve starts) although acos and √ are not: near h = 0 we use its series, and
both branches are evaluated at safe arguments so that neither poisons CasADi's derivatives.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["bend_angle", "bend_energy", "bend_energy_sym", "theta_over_sin"]

_H_SWITCH = 1e-2  # below: 5-term series, truncation error < 1e-13
_H_MAX = 2.0 - 1e-12  # θ = π (a fully folded segment) has infinite energy


def _series(h):  # acos(1-h)/sqrt(h(2-h)) = (Σ) / sqrt(1 - h/2)
    poly = 1.0 + h * (1.0 / 12 + h * (3.0 / 160 + h * (5.0 / 896 + h * 35.0 / 18432)))
    return poly, 1.0 - 0.5 * h


def theta_over_sin(h: ArrayLike) -> NDArray[np.float64]:
    """θ/sin θ as a function of h = 1 − cos θ (NumPy), smooth at h = 0."""
    h = np.asarray(h, dtype=float)
    hs = np.clip(h, -1.0, _H_SWITCH)
    poly, q = _series(hs)
    he = np.clip(h, _H_SWITCH, _H_MAX)
    exact = np.arccos(1.0 - he) / np.sqrt(he * (2.0 - he))
    return np.where(h < _H_SWITCH, poly / np.sqrt(q), exact)


def bend_angle(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Angle between link vectors ``a`` and ``b`` (shape (..., 3)), in rad, in [0, π]."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def bend_energy(a: ArrayLike, b: ArrayLike, stiffness: float, length: float) -> NDArray[np.float64]:
    """Strain energy (E·I/ℓ)·θ·tan(θ/2) of a bent segment, in J.

    Parameters
    ----------
    a, b : array-like, shape (..., 3)
        Consecutive link vectors (any length, non-zero).
    stiffness : float
        Bending stiffness E·I in N m².
    length : float
        Chord length ℓ between the segment's ends in m (the sphere diameter for a ball chain).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c = np.sum(a * b, axis=-1) / np.sqrt(np.sum(a * a, axis=-1) * np.sum(b * b, axis=-1))
    h = 1.0 - c
    return stiffness / length * h * theta_over_sin(h)


def bend_energy_sym(a: ca.SX, b: ca.SX) -> ca.SX:
    """CasADi version of :func:`bend_energy` per unit E·I/ℓ: θ·tan(θ/2) for links ``a``, ``b``."""
    c = ca.dot(a, b) / ca.sqrt(ca.dot(a, a) * ca.dot(b, b))
    h = 1.0 - c
    hs = ca.fmin(ca.fmax(h, -1.0), _H_SWITCH)
    poly, q = _series(hs)
    he = ca.fmin(ca.fmax(h, _H_SWITCH), _H_MAX)
    exact = ca.acos(1.0 - he) / ca.sqrt(he * (2.0 - he))
    return h * ca.if_else(h < _H_SWITCH, poly / ca.sqrt(q), exact)
