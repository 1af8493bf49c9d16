"""Independent references for the two rod designs in a uniform field (no gravity).

Both are planar: the rod is clamped at the origin along +x and the field B = |B|(cos ψ, sin ψ)
turns in the x-y plane. Neither uses the discretized models of :mod:`magchain.models.rods`.

- **Tip-magnet rod.** Only a couple acts on the flexible part (a uniform field exerts no force),
  so the bending moment is constant and the rod is a circular arc. Its tip angle θ solves
  θ = k·sin(ψ − θ) with k = m|B|L_r/(E·I); the rigid magnet continues straight.
  Written in α = ψ − θ, ψ = α + k sin α grows monotonically from α = 0 up to the fold at
  cos α = −1/k, which lies beyond ψ = π: the branch reached from ψ = 0 by turning the field is the
  root of ψ = α + k sin α with α in [0, α_fold), found by bracketing.
- **Particle rod.** A moment M per length along the tangent gives the torque density
  M|B| sin(ψ − θ), so E·I·θ'' + M|B|·sin(ψ − θ) = 0 with θ(0) = 0 and θ'(L) = 0,
  solved with :func:`scipy.integrate.solve_bvp` together with x' = cos θ, y' = sin θ, continued
  in ψ so that each solution starts from the previous one (and stays on its branch).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.integrate
import scipy.optimize
from numpy.typing import NDArray

from .errors import InputError, SolverError
from .robots import ParticleRod, TipMagnetRod
from .validate import finite, non_negative

__all__ = [
    "ArcSolution",
    "RodBVPSolution",
    "particle_rod_bvp",
    "tip_magnet_arc",
]


@dataclass(frozen=True)
class ArcSolution:
    """The circular-arc equilibrium of a tip-magnet rod.

    Attributes
    ----------
    angle : float
        Field angle ψ from the base direction in rad.
    tip_angle : float
        Angle θ of the magnet's axis (and of the rod's end tangent) in rad.
    curvature : float
        Curvature of the flexible part in 1/m (θ/L_r).
    tip : ndarray, shape (2,)
        Distal end of the magnet in m, in the bending plane.
    xy : ndarray, shape (k, 2)
        Points along the centerline (arc, then magnet) in m, base first.
    """

    angle: float
    tip_angle: float
    curvature: float
    tip: NDArray[np.float64]
    xy: NDArray[np.float64]


def _arc_point(rod_length: float, theta: float, s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points at arc length ``s`` on an arc of length ``rod_length`` turning through ``theta``."""
    kappa = theta / rod_length
    if abs(theta) < 1e-8:  # series of sin(κs)/κ and (1 − cos κs)/κ
        return np.stack([s - kappa**2 * s**3 / 6.0, 0.5 * kappa * s**2], axis=-1)
    return np.stack([np.sin(kappa * s) / kappa, (1.0 - np.cos(kappa * s)) / kappa], axis=-1)


def tip_magnet_arc(robot: TipMagnetRod, field_strength: float, angle: float) -> ArcSolution:
    """The equilibrium of ``robot`` in a uniform field reached by turning it from ψ = 0.

    Parameters
    ----------
    robot : TipMagnetRod
    field_strength : float
        |B| in T (>= 0).
    angle : float
        Field angle ψ from the base direction in rad, in [0, π].
    """
    b = non_negative("field_strength", field_strength)
    psi = finite("angle", angle)
    if not 0.0 <= psi <= math.pi + 1e-12:
        raise InputError("angle", f"must be in [0, pi] rad; instead received {angle!r}")
    psi = min(psi, math.pi)
    lr = robot.rod_length
    k = robot.magnet_moment * b * lr / robot.bending_stiffness
    if psi == 0.0 or k == 0.0:
        alpha = psi
    else:
        a_max = math.acos(-1.0 / k) if k > 1.0 else math.pi
        alpha = scipy.optimize.brentq(
            lambda a: a + k * math.sin(a) - psi, 0.0, a_max, xtol=1e-15, rtol=1e-15
        )
    theta = psi - alpha
    s = np.linspace(0.0, lr, 201)
    arc = _arc_point(lr, theta, s)
    end = arc[-1] + robot.magnet_length * np.array([math.cos(theta), math.sin(theta)])
    return ArcSolution(psi, theta, theta / lr, end, np.vstack([arc, end]))


@dataclass(frozen=True)
class RodBVPSolution:
    """One equilibrium of a particle rod from the boundary-value problem.

    Attributes
    ----------
    angle : float
        Field angle ψ in rad.
    s : ndarray, shape (k,)
        Arc length of the solver's mesh in m.
    theta : ndarray, shape (k,)
        Tangent angle θ(s) in rad.
    curvature : ndarray, shape (k,)
        θ'(s) in 1/m.
    xy : ndarray, shape (k, 2)
        Centerline in m.
    tip : ndarray, shape (2,)
        Free end in m.
    residual : float
        Largest relative residual reported by ``solve_bvp`` (dimensionless).
    """

    angle: float
    s: NDArray[np.float64]
    theta: NDArray[np.float64]
    curvature: NDArray[np.float64]
    xy: NDArray[np.float64]
    tip: NDArray[np.float64]
    residual: float


def particle_rod_bvp(
    robot: ParticleRod,
    field_strength: float,
    angles: Sequence[float],
    *,
    tol: float = 1e-8,
    max_step: float = math.radians(10.0),
) -> list[RodBVPSolution]:
    """Equilibria of ``robot`` as the field turns through ``angles``, by continuation.

    Parameters
    ----------
    robot : ParticleRod
    field_strength : float
        |B| in T (>= 0).
    angles : sequence of float
        Field angles ψ in rad, in the order the field turns (the first is reached from ψ = 0).
    tol : float
        ``solve_bvp`` tolerance on the dimensionless problem.
    max_step : float
        Largest angle step in rad between consecutive solves; longer steps are subdivided.

    Raises
    ------
    SolverError
        ``solve_bvp`` did not converge.
    """
    b = non_negative("field_strength", field_strength)
    length = robot.length
    lam = robot.moment_per_length * b * length**2 / robot.bending_stiffness
    # mesh graded toward the clamp, where a strong field bends the rod within ~1/sqrt(lam)
    sigma = np.linspace(0.0, 1.0, 301) ** 2

    def rhs(_s, y, psi):
        return np.vstack([y[1], -lam * np.sin(psi - y[0]), np.cos(y[0]), np.sin(y[0])])

    def bc(ya, yb):
        return np.array([ya[0], ya[2], ya[3], yb[1]])

    y = np.zeros((4, sigma.size))
    y[2] = sigma
    psi_prev = 0.0
    out: list[RodBVPSolution] = []
    for target in angles:
        psi_t = finite("angle", target)
        n_sub = max(1, math.ceil(abs(psi_t - psi_prev) / max_step))
        for psi in np.linspace(psi_prev, psi_t, n_sub + 1)[1:]:
            sol = scipy.integrate.solve_bvp(
                lambda s, yy, psi=psi: rhs(s, yy, psi),
                bc,
                sigma,
                y,
                tol=tol,
                max_nodes=200_000,
            )
            if not sol.success:
                raise SolverError(f"particle-rod BVP at psi = {psi!r} rad: {sol.message}")
            sigma, y = sol.x, sol.y
            residual = float(np.max(sol.rms_residuals))
        psi_prev = psi_t
        out.append(
            RodBVPSolution(
                angle=psi_t,
                s=length * sigma,
                theta=y[0].copy(),
                curvature=y[1] / length,
                xy=length * y[2:4].T,
                tip=length * y[2:4, -1],
                residual=residual,
            )
        )
    return out
