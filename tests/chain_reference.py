"""A ball chain in a plane, from first principles: the independent reference of the shape tests.

Link angles φₖ (pₖ₊₁ = pₖ + d(cos φₖ e₁ + sin φₖ e₂)) and dipole angles βₖ of spheres 2..n;
sphere 1 clamped at the origin with its dipole along e₁ = +x. The energy is the sum of the
dipole–dipole energy of every pair, −Σ mᵢ·B(pᵢ) (uniform field plus a magnet as a point
dipole), the skin's (EI/d)·θ·tan(θ/2) at spheres 1..n−1 (θ the angle between consecutive links,
the first against e₁) and the weight −Σ μ g·pᵢ; the constraints keep sphere 2 in front of the
base, every centre off the catheter (a cylinder of radius d along −e₁ behind the base) and
non-adjacent spheres apart. SLSQP with complex-step gradients minimizes it from several starts.
Nothing here uses magchain.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.constants import mu_0
from scipy.optimize import minimize

__all__ = ["TERMS", "PlanarChain"]

KM = mu_0 / (4.0 * math.pi)
TERMS = ("chain", "external", "skin", "gravity")


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(a * a, axis=-1))


def _complex_step(f, v: np.ndarray, h: float = 1e-30) -> np.ndarray:
    """Jacobian of the analytic function ``f`` at ``v`` (exact to rounding)."""
    cols = []
    for k in range(v.size):
        z = v.astype(complex)
        z[k] += 1j * h
        cols.append(np.imag(np.atleast_1d(f(z))) / h)
    return np.array(cols).T


class PlanarChain:
    """A ball chain in the plane of e₁ = +x and ``e2`` (module doc); SI units."""

    def __init__(self, n, d, br, *, mass=0.0, E=0.0, t=0.0, B=(0, 0, 0), magnet=None,
                 g=(0, 0, 0), e2=(0, 0, 1)):  # fmt: skip
        self.n, self.d = n, d
        self.m = br * math.pi * d**3 / 6.0 / mu_0  # |m| = Br V / μ0
        self.EI = E * math.pi * ((d + 2 * t) ** 4 - d**4) / 64.0  # a tube over the spheres
        self.mass, self.B, self.g, self.magnet = (
            mass,
            np.asarray(B, float),
            np.asarray(g, float),
            magnet,
        )
        self.e1, self.e2 = np.array([1.0, 0.0, 0.0]), np.asarray(e2, float)
        self.e0 = KM * self.m**2 / d**3
        self.i, self.j = np.triu_indices(n, 1)
        far = self.j - self.i >= 2
        self.fi, self.fj = self.i[far], self.j[far]

    def shape(self, v):
        phi, beta = v[: self.n - 1], v[self.n - 1 :]
        links = np.outer(np.cos(phi), self.e1) + np.outer(np.sin(phi), self.e2)
        p = np.vstack([np.zeros(3), self.d * np.cumsum(links, axis=0)])
        u = np.vstack([self.e1, np.outer(np.cos(beta), self.e1) + np.outer(np.sin(beta), self.e2)])
        return p, u

    def terms(self, v) -> dict:
        p, u = self.shape(v)
        m = self.m
        r = p[self.j] - p[self.i]
        rn = _norm(r)
        ui, uj = u[self.i], u[self.j]
        chain = np.sum(KM * m * m / rn**3 * (
            np.sum(ui * uj, 1) - 3.0 * np.sum(ui * r, 1) * np.sum(uj * r, 1) / rn**2))  # fmt: skip
        b = np.tile(self.B, (self.n, 1)).astype(v.dtype)
        if self.magnet is not None:
            c, me = self.magnet
            rr = p - c
            rrn = _norm(rr)[:, None]
            b = b + KM / rrn**3 * (3.0 * rr * (rr @ me)[:, None] / rrn**2 - me)
        external = -m * np.sum(u * b)
        theta = np.diff(np.concatenate([[0.0], v[: self.n - 1]]))  # in-plane bend angles
        skin = self.EI / self.d * np.sum(theta * np.tan(theta / 2.0))
        gravity = -self.mass * np.sum(p @ self.g)
        return dict(zip(TERMS, (chain, external, skin, gravity), strict=True))

    def energy(self, v):
        return sum(self.terms(v).values()) / self.e0

    def constraints(self, v):
        p, _ = self.shape(v)
        s = p[2:] @ self.e1
        behind = np.where(np.real(s) < 0.0, s, 0.0)
        catheter = (np.sum(p[2:] ** 2, 1) - behind**2) / self.d**2 - 1.0
        apart = np.sum((p[self.fi] - p[self.fj]) ** 2, 1) / self.d**2 - 1.0
        return np.concatenate([[p[1] @ self.e1 / self.d], catheter, apart])

    def minimize(self, starts):
        """The lowest feasible minimum from ``starts`` (vectors of 2(n − 1) angles)."""
        cons = [{"type": "ineq", "fun": lambda v: self.constraints(v).real,
                 "jac": lambda v: _complex_step(self.constraints, v)}]  # fmt: skip
        best = None
        for v0 in starts:
            res = minimize(
                lambda v: self.energy(v).real,
                np.asarray(v0, float),
                jac=lambda v: _complex_step(self.energy, v)[0],
                method="SLSQP",
                constraints=cons,
                options={"ftol": 1e-16, "maxiter": 1000},
            )
            if np.min(self.constraints(res.x).real) < -1e-9:
                continue
            if best is None or res.fun < best.fun:
                best = res
        assert best is not None, "no start reached a feasible minimum"
        return best
