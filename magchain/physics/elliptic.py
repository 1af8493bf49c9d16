"""Bulirsch's general complete elliptic integral, vectorized.

    cel(kc, p, c, s) = ∫₀^{π/2} (c cos²φ + s sin²φ) / ((cos²φ + p sin²φ) √(cos²φ + kc² sin²φ)) dφ

computed by Bulirsch's iteration (R. Bulirsch, Numer. Math. 13, 305–315, 1969), the form in
which the field of a cylinder magnet has its closed form (:mod:`magchain.physics.cylinder`).
K(k) = cel(k', 1, 1, 1) and E(k) = cel(k', 1, 1, k'²) with k' = √(1 − k²). The iteration is an
arithmetic-geometric mean: it converges quadratically, and stops when the last change is below
√ε relative, which leaves the result at round-off.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["CEL_TOL", "cel"]

CEL_TOL = float(np.sqrt(np.finfo(float).eps))
"""The iteration stops when its last change is below this, relative."""
_MAX_ITER = 60


def cel(kc: ArrayLike, p: ArrayLike, c: ArrayLike, s: ArrayLike) -> NDArray[np.float64]:
    """Bulirsch's cel(kc, p, c, s) (module doc), elementwise over the broadcast arguments.

    Parameters
    ----------
    kc : array-like
        Complementary modulus; cel diverges at kc = 0 (NaN there).
    p, c, s : array-like
        Dimensionless; p may be of either sign (p < 0 is the Cauchy principal value).

    Returns
    -------
    ndarray of float, the arguments' broadcast shape
    """
    kc, p, c, s = (np.array(v, dtype=float) for v in np.broadcast_arrays(kc, p, c, s))
    kc_zero = kc == 0.0
    neg = p <= 0.0
    if np.any(neg):  # p ≤ 0: Bulirsch's transformation to a positive p
        f = kc[neg] ** 2
        q = (1.0 - f) * (s[neg] - c[neg] * p[neg])
        g = 1.0 - p[neg]
        f = f - p[neg]
        pn = np.sqrt(f / g)
        cn = (c[neg] - s[neg]) / g
        s[neg] = -q / (g * g * pn) + cn * pn
        c[neg] = cn
        p[neg] = pn
        pos = ~neg
        p[pos] = np.sqrt(p[pos])
        s[pos] = s[pos] / p[pos]
    else:
        np.sqrt(p, out=p)
        s /= p
    em = np.ones_like(kc)
    qc = np.where(kc_zero, 1.0, np.abs(kc))
    kk = qc.copy()
    for _ in range(_MAX_ITER):
        g = kk / p
        c, s = c + s / p, 2.0 * (s + c * g)
        p = p + g
        g = em
        em = em + qc
        if np.all(np.abs(g - qc) <= g * CEL_TOL):
            break
        qc = 2.0 * np.sqrt(kk)
        kk = qc * em
    out = (0.5 * np.pi) * (s + c * em) / (em * (em + p))
    return np.where(kc_zero, np.nan, out)
