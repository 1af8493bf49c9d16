"""Point-dipole fields and energies (exact for uniformly magnetized spheres).

Every kernel exists twice: a vectorized NumPy version (``dipole_field``) and a CasADi version
(``dipole_field_sym``) used to build the NLP graphs. Both take ``r`` as the vector from the dipole
to the observer, in m, and a moment in A m².
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "KM",
    "MU_0",
    "cylinder_moment",
    "cylinder_remanence",
    "dipole_coupling",
    "dipole_coupling_hessian_sym",
    "dipole_coupling_sym",
    "dipole_energy",
    "dipole_field",
    "dipole_field_sym",
    "dipole_pair_energy",
    "dipole_pair_energy_sym",
    "sphere_moment",
]

MU_0 = 1.25663706127e-06
"""Vacuum permeability μ0 in T m/A (CODATA 2022, the value of ``scipy.constants.mu_0``; written
out because importing scipy.constants costs a sixth of a second)."""
KM = MU_0 / (4.0 * math.pi)
"""μ0/(4π) in T m/A."""


def sphere_moment(diameter: float, remanence: float) -> float:
    """Moment of a uniformly magnetized sphere, |m| = Br·(πd³/6)/μ0, in A m² (d in m, Br in T)."""
    return remanence * math.pi * diameter**3 / 6.0 / MU_0


def cylinder_moment(diameter: float, length: float, remanence: float) -> float:
    """Moment of a uniformly magnetized cylinder, |m| = Br·(πD²L/4)/μ0, in A m² (m, m, T)."""
    return remanence * math.pi * diameter**2 * length / 4.0 / MU_0


def cylinder_remanence(diameter: float, length: float, moment: float) -> float:
    """The remanence Br = μ0·|m|/V in T of a cylinder (m, m) with moment ``moment`` (A m²)."""
    return MU_0 * moment / (math.pi * diameter**2 * length / 4.0)


def dipole_field(r: ArrayLike, m: ArrayLike) -> NDArray[np.float64]:
    """Flux density of a point dipole, B = μ0/(4π|r|³)·(3 r̂ r̂ᵀ − I) m.

    Parameters
    ----------
    r : array-like, shape (..., 3)
        Vectors from the dipole to the observers, in m (non-zero).
    m : array-like, shape (3,) or (..., 3)
        Dipole moment in A m².

    Returns
    -------
    ndarray, shape (..., 3)
        Flux density in T.
    """
    r = np.asarray(r, dtype=float)
    m = np.asarray(m, dtype=float)
    dist = np.linalg.norm(r, axis=-1, keepdims=True)
    rhat = r / dist
    mr = np.sum(m * rhat, axis=-1, keepdims=True)
    return KM / dist**3 * (3.0 * mr * rhat - m)


def dipole_energy(m: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Potential energy U = −m·B of a dipole m (A m²) in a flux density B (T), in J."""
    return -np.sum(np.asarray(m, dtype=float) * np.asarray(b, dtype=float), axis=-1)


def dipole_coupling(r: ArrayLike, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """The pair energy without μ0/4π: (a·b − 3(a·r̂)(b·r̂))/|r|³, shapes (..., 3) -> (...).

    With ``r`` in units of a length d and unit dipoles ``a``, ``b`` this is the energy of the
    pair in units of (μ0/4π)·m²/d³ (the energy scale of the ball chain model).
    """
    r = np.asarray(r, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    r2 = np.sum(r * r, axis=-1)
    ar, br = np.sum(a * r, axis=-1), np.sum(b * r, axis=-1)
    return (np.sum(a * b, axis=-1) - 3.0 * ar * br / r2) / (r2 * np.sqrt(r2))


def dipole_pair_energy(r: ArrayLike, m1: ArrayLike, m2: ArrayLike) -> NDArray[np.float64]:
    """Interaction energy of two dipoles, −m2·B(r, m1), in J; ``r`` from dipole 1 to 2 in m."""
    return dipole_energy(m2, dipole_field(r, m1))


def dipole_field_sym(r: ca.SX, m: ca.SX) -> ca.SX:
    """CasADi version of :func:`dipole_field` for one 3-vector ``r`` (m) and moment ``m`` (A m²)."""
    r2 = ca.dot(r, r)
    return KM * (3.0 * ca.dot(m, r) * r / r2 - m) / (r2 * ca.sqrt(r2))


def dipole_coupling_sym(r: ca.SX, a: ca.SX, b: ca.SX) -> ca.SX:
    """CasADi version of :func:`dipole_coupling` for 3-vectors: (a·b − 3(a·r)(b·r)/r²)/|r|³."""
    r2 = ca.dot(r, r)
    return (ca.dot(a, b) - 3.0 * ca.dot(a, r) * ca.dot(b, r) / r2) / (r2 * ca.sqrt(r2))


def dipole_coupling_hessian_sym(r: ca.SX, a: ca.SX, b: ca.SX) -> ca.SX:
    """The Hessian (9, 9) of :func:`dipole_coupling_sym` in (r, a, b), written out.

    With s = r·r, q = s^(-1/2), A = a·b, B = a·r, C = b·r, the coupling is
    f = A q³ − 3 B C q⁵ and

    - ∂²f/∂a∂b = q³ I − 3 q⁵ r rᵀ (∂²f/∂a² = ∂²f/∂b² = 0);
    - ∂²f/∂a∂r = −3 q⁵ (b rᵀ + r bᵀ + C I) + 15 C q⁷ r rᵀ, and the same in b with a, B;
    - ∂²f/∂r² = 15 q⁷ (v rᵀ + r vᵀ) − 3 q⁵ (a bᵀ + b aᵀ) + (15 A q⁷ − 105 B C q⁹) r rᵀ
      + (15 B C q⁷ − 3 A q⁵) I, with v = C a + B b.

    Each block is symmetric in its two indices, so each of its entries is computed once, for
    i ≥ j (x·y = y·x and x + y = y + x exactly: the same bits as computing both): about 220
    operations, against the 410 of differentiating the expression twice (the same values,
    rounded differently); ``tests/test_physics.py`` checks it against CasADi's Hessian. The
    blocks a–a and b–b are structural zeros.
    """
    s = ca.dot(r, r)
    q = 1.0 / ca.sqrt(s)
    q2 = q * q
    q3 = q2 * q
    q5 = q3 * q2
    q7 = q5 * q2
    q9 = q7 * q2
    big_a, big_b, big_c = ca.dot(a, b), ca.dot(a, r), ca.dot(b, r)
    t5, c7, b7 = -3.0 * q5, 15.0 * big_c * q7, 15.0 * big_b * q7
    v = big_c * a + big_b * b
    k_rr = 15.0 * big_b * big_c * q7 - 3.0 * big_a * q5
    l_rr = 15.0 * big_a * q7 - 105.0 * big_b * big_c * q9
    h = ca.SX(9, 9)
    for i in range(3):
        for j in range(i + 1):  # every block is symmetric in (i, j): each entry once
            rr = r[i] * r[j]
            ab = q3 + t5 * rr if i == j else t5 * rr
            ar = t5 * (b[i] * r[j] + r[i] * b[j]) + c7 * rr
            br = t5 * (a[i] * r[j] + r[i] * a[j]) + b7 * rr
            vr = 15.0 * q7 * (v[i] * r[j] + r[i] * v[j])
            rr_ij = vr + t5 * (a[i] * b[j] + b[i] * a[j]) + l_rr * rr
            if i == j:
                ar = ar + t5 * big_c
                br = br + t5 * big_b
                rr_ij = rr_ij + k_rr
            for k, m in ((i, j), (j, i)):
                h[3 + k, 6 + m] = ab
                h[6 + m, 3 + k] = ab
                h[3 + k, m] = ar
                h[m, 3 + k] = ar
                h[6 + k, m] = br
                h[m, 6 + k] = br
                h[k, m] = rr_ij
    return h


def dipole_pair_energy_sym(r: ca.SX, m1: ca.SX, m2: ca.SX) -> ca.SX:
    """CasADi version of :func:`dipole_pair_energy`: (μ0/4π)(m1·m2 − 3(m1·r̂)(m2·r̂))/|r|³."""
    return KM * dipole_coupling_sym(r, m1, m2)
