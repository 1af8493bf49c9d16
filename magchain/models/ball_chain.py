"""The ball chain's statics (paper Sec. II) as a symbolic NLP.

Decision variables, scaled by the sphere diameter d: the centres Xᵢ = (pᵢ − p_base)/d and the unit
dipole directions uᵢ of spheres 2..n — 6(n − 1) numbers with 2(n − 1) equalities, i.e. the paper's
4(n − 1) degrees of freedom. A sphere's spin about its dipole changes no energy, so orientation is
a unit vector, never a rotation. Sphere 1 sits at the base with its dipole along the base direction.

Energies are in units of E0 = (μ0/4π)·m²/d³, the scale of two touching spheres' interaction:

- ``chain``: all pairs (or the ``neighbours`` nearest along the chain), exact for spheres;
- ``external``: uniform field plus the external magnet as a point dipole;
- ``skin``: (E·I/d)·θ·tan(θ/2) at each of spheres 1..n−1; sphere 1 bends against the clamped base
  direction (the catheter holds the skin), sphere n has no distal neighbour;
- ``gravity``: −Σ μ g·pᵢ (the paper's printed sign is wrong).

Constraints: contact |Xᵢ₊₁ − Xᵢ|² = 1, unit dipoles |uᵢ|² = 1, no interpenetration of non-adjacent
spheres |Xᵢ − Xⱼ|² >= 1, and the catheter: sphere centres stay outside the cylinder of radius d
behind the base (the catheter the chain is mounted on), so sphere 2 cannot roll behind sphere 1.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..physics.bending import bend_energy_sym
from ..physics.dipole import KM, dipole_field_sym
from ..robots import BallChain
from .base import N_PARAMS, PARAM_SLICES, SymbolicModel, split_params

__all__ = ["build_ball_chain"]


def build_ball_chain(robot: BallChain, neighbours: int | None = None) -> SymbolicModel:
    """The symbolic model of ``robot``.

    Parameters
    ----------
    robot : BallChain
    neighbours : int or None
        Sphere-sphere interactions over all pairs (None) or only between spheres at most this
        many places apart along the chain (a cheaper model rung).
    """
    n = robot.spheres
    d = robot.sphere_diameter
    m = robot.sphere_moment
    e0 = KM * m * m / d**3

    x = ca.SX.sym("x", 6 * (n - 1))
    p = ca.SX.sym("p", N_PARAMS)
    par = split_params(p)
    u1 = par["base_dir"]

    pos = [ca.SX.zeros(3)] + [x[3 * k : 3 * k + 3] for k in range(n - 1)]
    off = 3 * (n - 1)
    dip = [u1] + [x[off + 3 * k : off + 3 * k + 3] for k in range(n - 1)]

    # sphere-sphere: (u_i.u_j - 3 (u_i.r)(u_j.r)/r^2)/r^3 in units of E0
    chain = ca.SX(0)
    reach = n if neighbours is None else neighbours
    for i in range(n):
        for j in range(i + 1, min(n, i + reach + 1)):
            r = pos[j] - pos[i]
            r2 = ca.dot(r, r)
            chain += (ca.dot(dip[i], dip[j]) - 3.0 * ca.dot(dip[i], r) * ca.dot(dip[j], r) / r2) / (
                r2 * ca.sqrt(r2)
            )

    # external: -m u_i.(B + B_magnet(p_i)) in units of E0
    external = ca.SX(0)
    for i in range(n):
        p_world = par["base_pos"] + d * pos[i]
        b = par["field"] + dipole_field_sym(p_world - par["mag_pos"], par["mag_mom"])
        external += -(m / e0) * ca.dot(dip[i], b)

    # skin: sphere 1 bends against the base direction, spheres 2..n-1 between their links
    skin = ca.SX(0)
    ei = robot.skin_bending_stiffness
    if ei > 0.0:
        links = [u1] + [pos[k + 1] - pos[k] for k in range(n - 1)]
        for k in range(n - 1):
            skin += bend_energy_sym(links[k], links[k + 1])
        skin = (ei / d / e0) * skin

    gravity = ca.SX(0)
    if robot.sphere_mass > 0.0:
        for i in range(n):
            p_world = par["base_pos"] + d * pos[i]
            gravity += -(robot.sphere_mass / e0) * ca.dot(par["gravity"], p_world)

    # constraints: equalities first
    eqs = [ca.dot(pos[k + 1] - pos[k], pos[k + 1] - pos[k]) - 1.0 for k in range(n - 1)]
    eqs += [ca.dot(dip[k], dip[k]) - 1.0 for k in range(1, n)]
    ineqs = []
    for i in range(n):
        for j in range(i + 2, n):
            r = pos[j] - pos[i]
            ineqs.append(ca.dot(r, r) - 1.0)
    # catheter: sphere 2 in front of the base plane; the others outside a radius-d cylinder
    ineqs.append(ca.dot(pos[1], u1))
    for i in range(2, n):
        s = ca.dot(pos[i], u1)
        ineqs.append(ca.dot(pos[i], pos[i]) - ca.fmin(s, 0.0) ** 2 - 1.0)
    g = ca.vertcat(*eqs, *ineqs)
    n_eq = len(eqs)
    lbg = np.zeros(g.numel())
    ubg = np.concatenate([np.zeros(n_eq), np.full(len(ineqs), np.inf)])

    positions = ca.horzcat(*[par["base_pos"] + d * q for q in pos]).T
    dipoles = ca.horzcat(*dip).T
    last = pos[-1] - pos[-2]
    tip = par["base_pos"] + d * (pos[-1] + 0.5 * last / ca.sqrt(ca.dot(last, last)))

    def initial(pv: NDArray[np.float64]) -> NDArray[np.float64]:
        u = np.asarray(pv[PARAM_SLICES["base_dir"]], dtype=float)
        xs = np.concatenate([k * u for k in range(1, n)])
        return np.concatenate([xs, np.tile(u, n - 1)])

    return SymbolicModel(
        name="ball_chain",
        rung="full" if neighbours is None else f"k{neighbours}",
        x=x,
        p=p,
        terms={"chain": chain, "external": external, "skin": skin, "gravity": gravity},
        g=g,
        lbg=lbg,
        ubg=ubg,
        n_eq=n_eq,
        positions=positions,
        dipoles=dipoles,
        tip=tip,
        energy_scale=e0,
        length_scale=d,
        initial=initial,
        meta={"spheres": n, "gravity": robot.sphere_mass > 0.0},
    )
