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

__all__ = [
    "bend_angle",
    "bend_energy",
    "bend_energy_hessian_sym",
    "bend_energy_sym",
    "theta_over_sin",
]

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
    return _energy_of_h(1.0 - c)


def bend_energy_hessian_sym(a: ca.SX, b: ca.SX) -> ca.SX:
    """The Hessian (6, 6) of :func:`bend_energy_sym` in (a, b), written out.

    The energy is U(h) with h = 1 − c and c = (a·b)/(|a||b|), so its Hessian is
    U''(h) ∇c ∇cᵀ − U'(h) ∇²c; U' and U'' are CasADi's derivatives of the scalar U (both of its
    branches, a few dozen operations), and with ρ = 1/(|a||b|), α = 1/|a|², β = 1/|b|²:

    - ∇c = (ρ b − c α a, ρ a − c β b);
    - ∂²c/∂a² = −ρ α (a bᵀ + b aᵀ) + 3 c α² a aᵀ − c α I, and the same in b with β;
    - ∂²c/∂a∂b = ρ I − ρ β b bᵀ − ρ α a aᵀ + c α β a bᵀ.

    About a third of the operations of differentiating the expression twice (the same values,
    rounded differently); ``tests/test_physics.py`` checks it against CasADi's Hessian.
    """
    p, sa, sb = ca.dot(a, b), ca.dot(a, a), ca.dot(b, b)
    rho = 1.0 / ca.sqrt(sa * sb)
    alpha, beta = 1.0 / sa, 1.0 / sb
    c = p * rho
    h_sym = ca.SX.sym("h")
    u1, u2 = (ca.substitute(e, h_sym, 1.0 - c) for e in _derivatives(_energy_of_h(h_sym), h_sym))
    grad = ca.vertcat(rho * b - c * alpha * a, rho * a - c * beta * b)
    ra, rb, ca3, cb3 = rho * alpha, rho * beta, 3.0 * c * alpha * alpha, 3.0 * c * beta * beta
    cab = c * alpha * beta
    hc = ca.SX(6, 6)
    for i in range(3):
        for j in range(3):
            if j <= i:  # the two diagonal blocks, symmetric
                ab_sym = a[i] * b[j] + b[i] * a[j]
                hc[i, j] = -ra * ab_sym + ca3 * a[i] * a[j] - (c * alpha if i == j else 0.0)
                hc[3 + i, 3 + j] = -rb * ab_sym + cb3 * b[i] * b[j] - (c * beta if i == j else 0.0)
            cross = -rb * b[i] * b[j] - ra * a[i] * a[j] + cab * a[i] * b[j]
            hc[i, 3 + j] = cross + rho if i == j else cross
    out = ca.SX(6, 6)
    for i in range(6):
        for j in range(i + 1):
            lower = hc[i, j] if (i < 3) == (j < 3) else hc[j, i]  # the a-b block is stored above
            out[i, j] = u2 * grad[i] * grad[j] - u1 * lower
            out[j, i] = out[i, j]
    return out


def _derivatives(u: ca.SX, h: ca.SX) -> tuple[ca.SX, ca.SX]:
    """U'(h) and U''(h) of a scalar expression."""
    u1 = ca.jacobian(u, h)
    return u1, ca.jacobian(u1, h)


def _energy_of_h(h: ca.SX) -> ca.SX:
    """θ·tan(θ/2) = h·θ/sin θ in h = 1 − cos θ (CasADi), smooth at h = 0."""
    hs = ca.fmin(ca.fmax(h, -1.0), _H_SWITCH)
    poly, q = _series(hs)
    he = ca.fmin(ca.fmax(h, _H_SWITCH), _H_MAX)
    exact = ca.acos(1.0 - he) / ca.sqrt(he * (2.0 - he))
    return h * ca.if_else(h < _H_SWITCH, poly / ca.sqrt(q), exact)
