"""The ball chain's statics (paper Sec. II) as a symbolic NLP, at any rung of the model ladder.

Decision variables, scaled by the sphere diameter d: the centres Xᵢ = (pᵢ − p_base)/d and the unit
dipole directions uᵢ of spheres 2..n — 6(n − 1) numbers with 2(n − 1) equalities, i.e. the paper's
4(n − 1) degrees of freedom. A sphere's spin about its dipole changes no energy, so orientation is
a unit vector, never a rotation. Sphere 1 sits at the base with its dipole along the base direction.

Energies are in units of E0 = (μ0/4π)·m²/d³, the scale of two touching spheres' interaction:

- ``chain``: all pairs (or the ``neighbours`` nearest along the chain), exact for spheres;
- ``external``: uniform field plus the external magnet (point dipole, exact cylinder, or the
  cylinder's field taken at the base: see the rungs below);
- ``skin``: (E·I/d)·θ·tan(θ/2) at each of spheres 1..n−1; sphere 1 bends against the clamped base
  direction (the catheter holds the skin), sphere n has no distal neighbour;
- ``gravity``: −Σ μ g·pᵢ (the paper's printed sign is wrong).

Constraints: contact |Xᵢ₊₁ − Xᵢ|² = 1, unit dipoles |uᵢ|² = 1, no interpenetration of non-adjacent
spheres |Xᵢ − Xⱼ|² >= 1, and the catheter: sphere centres stay outside the cylinder of radius d
behind the base (the catheter the chain is mounted on), so sphere 2 cannot roll behind sphere 1.

The model ladder
----------------
A rung is a name made of tokens joined by ``-``; ``full`` is the name of the rung with none:

============  ======================================================================================
token         meaning
============  ======================================================================================
``planar``    2-D model in the scene's plane of symmetry (field, magnet and gravity in a plane
              through the base axis): in-plane coordinates of the centres and dipoles, 4(n − 1)
              variables instead of 6(n − 1), the same constraints in the same order.
``kN``        sphere–sphere interactions only between spheres at most N places apart, and the
              non-interpenetration constraints only up to max(N, 2) places apart (checked for
              every pair after the solve): a banded problem instead of a dense one.
``exact``     the external magnet's exact cylinder field (a closed form): the dipole field plus,
              at each sphere, an affine correction c + G·p re-sampled from the exact field and
              gradient at the current shape until the shape stops moving (see
              :mod:`magchain.scenes.ladder`).
``dipole``    the magnet as a point dipole at its centre (the default, paper eq. (2)).
``uniform``   the magnet's exact field at the base, taken as uniform over the chain.
``gradient``  the magnet's exact field and gradient at the base: a field linear in position.
``noskin``    the skin's bending energy dropped.
``nogravity`` gravity dropped.
============  ======================================================================================

Names are canonical in that order, e.g. ``planar-k3-uniform-noskin``; any order is accepted.
Rungs that need numbers a scene's parameter vector does not hold (the plane, the sampled exact
field) take them as extra parameters after the 18 of :mod:`magchain.models.base`; the model's
``meta["augment"]`` computes them and :class:`magchain.scenes.ladder.RungSolver` supplies them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..physics.bending import bend_energy_hessian_sym, bend_energy_sym, theta_over_sin
from ..physics.cylinder import dipole_field_and_gradient
from ..physics.dipole import (
    KM,
    dipole_coupling,
    dipole_coupling_hessian_sym,
    dipole_coupling_sym,
    dipole_field_sym,
)
from ..physics.gravity import gravity_energy_sym
from ..robots import BallChain
from .assembly import (
    Family,
    constraint_jacobian,
    family_values,
    lagrangian_gradient_function,
    lagrangian_hessian,
    lagrangian_hessian_function,
    pull_back,
)
from .base import N_PARAMS, PARAM_SLICES, SymbolicModel, split_params

__all__ = [
    "FIELD_MODELS",
    "ChainRung",
    "ExactField",
    "build_ball_chain",
    "chain_state",
    "energy_gradients",
    "external_gradient",
    "symmetry_plane",
]

FIELD_MODELS = ("dipole", "exact", "uniform", "gradient")
"""Models of the external magnet's field, from the paper's dipole to the exact cylinder."""

KERNEL_JACOBIAN_MIN_ROWS = 300
"""Constraint rows from which ∂g/∂x is assembled from the constraint kernels instead of
differentiating g: the same entries either way, assembled faster from about 200 rows on
(``bench/build.md``, from ``scripts/bench_build.py``)."""

ExactField = Callable[
    [NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]
]
"""``exact(points (k, 3) m, p (18,)) -> (B (k, 3) T, G (k, 3, 3) T/m)``: the external magnet's
exact field and gradient (zero without a magnet), supplied by the solver layer."""

PLANE_TOL = 1e-9
"""Relative out-of-plane component below which a load counts as lying in a plane."""


@dataclass(frozen=True)
class ChainRung:
    """One rung of the ball chain's model ladder (module doc).

    Attributes
    ----------
    planar : bool
        2-D model in the scene's plane of symmetry.
    neighbours : int or None
        Interactions only up to this many places apart (None: all pairs).
    field : str
        One of :data:`FIELD_MODELS`.
    skin, gravity : bool
        Whether the skin's bending energy and gravity are kept.
    """

    planar: bool = False
    neighbours: int | None = None
    field: str = "dipole"
    skin: bool = True
    gravity: bool = True

    def __post_init__(self) -> None:
        if self.field not in FIELD_MODELS:
            raise InputError("model.fidelity", f"unknown field model {self.field!r}")
        if self.neighbours is not None and self.neighbours < 1:
            raise InputError("model.fidelity", "kN needs N >= 1")

    @property
    def name(self) -> str:
        """The canonical rung name (``"full"`` when every token is at its default)."""
        tokens = []
        if self.planar:
            tokens.append("planar")
        if self.neighbours is not None:
            tokens.append(f"k{self.neighbours}")
        if self.field != "dipole":
            tokens.append(self.field)
        if not self.skin:
            tokens.append("noskin")
        if not self.gravity:
            tokens.append("nogravity")
        return "-".join(tokens) or "full"

    @property
    def contact_window(self) -> int | None:
        """Largest separation along the chain whose non-interpenetration is a constraint."""
        return None if self.neighbours is None else max(self.neighbours, 2)

    def spatial(self) -> ChainRung:
        """The same rung in 3-D (what a planar solution is embedded in and tested with)."""
        return replace(self, planar=False)

    @classmethod
    def parse(cls, name: str) -> ChainRung:
        """The rung named ``name``; raises :class:`InputError` (key ``model.fidelity``)."""
        if not isinstance(name, str) or not name:
            raise InputError("model.fidelity", f"must be a rung name; instead received {name!r}")
        if name == "full":
            return cls()
        kw: dict[str, object] = {}
        for tok in name.split("-"):
            if tok == "planar" and "planar" not in kw:
                kw["planar"] = True
            elif tok in FIELD_MODELS and "field" not in kw:
                kw["field"] = tok
            elif tok == "noskin" and "skin" not in kw:
                kw["skin"] = False
            elif tok == "nogravity" and "gravity" not in kw:
                kw["gravity"] = False
            elif tok[:1] == "k" and tok[1:].isdigit() and int(tok[1:]) >= 1 and "nb" not in kw:
                kw["nb"] = int(tok[1:])
            else:
                raise InputError(
                    "model.fidelity",
                    f"unknown rung {name!r} for a ball chain: {tok!r} is not a token or is "
                    "repeated (tokens: planar, kN, exact, dipole, uniform, gradient, noskin, "
                    "nogravity; or full)",
                )
        nb = kw.pop("nb", None)
        return cls(neighbours=nb, **kw)  # type: ignore[arg-type]


# -- the plane of a planar scene -------------------------------------------------------------
def symmetry_plane(p: NDArray[np.float64], gravity: bool = True) -> NDArray[np.float64] | None:
    """The in-plane unit vector e2 ⟂ base direction of a plane of symmetry, or None.

    The loads are planar when the uniform field, the magnet's offset from the base and its
    moment, and gravity (when ``gravity``) all lie in one plane through the base axis. When they
    are all along the axis every such plane is one; a fixed perpendicular is returned.

    Parameters
    ----------
    p : ndarray, shape (18,)
        Parameter vector (:func:`magchain.models.base.pack_params`).
    """
    p = np.asarray(p, dtype=float)
    e1 = p[PARAM_SLICES["base_dir"]]
    vecs = [p[PARAM_SLICES["field"]]]
    mom = p[PARAM_SLICES["mag_mom"]]
    if np.linalg.norm(mom) > 0.0:
        vecs += [p[PARAM_SLICES["mag_pos"]] - p[PARAM_SLICES["base_pos"]], mom]
    if gravity:
        vecs.append(p[PARAM_SLICES["gravity"]])
    e2 = None
    for v in vecs:
        nv = float(np.linalg.norm(v))
        if nv == 0.0:
            continue
        perp = v - (v @ e1) * e1
        if np.linalg.norm(perp) <= PLANE_TOL * nv:
            continue
        if e2 is None:
            e2 = perp / np.linalg.norm(perp)
        elif abs(perp @ np.cross(e1, e2)) > PLANE_TOL * nv:
            return None
    if e2 is None:
        trial = np.eye(3)[int(np.argmin(np.abs(e1)))]
        e2 = trial - (trial @ e1) * e1
        e2 /= np.linalg.norm(e2)
    return e2


# -- the symbolic model ----------------------------------------------------------------------
def build_ball_chain(
    robot: BallChain,
    neighbours: int | None = None,
    rung: ChainRung | str | None = None,
    written_hessians: bool = True,
) -> SymbolicModel:
    """The symbolic model of ``robot`` at a rung of the model ladder.

    Parameters
    ----------
    robot : BallChain
    neighbours : int or None
        Shorthand for the rung ``kN`` (ignored when ``rung`` is given).
    rung : ChainRung or str or None
        The rung (module doc); None: all pairs, dipole magnet, every term (``"full"``).
    written_hessians : bool
        The Hessians of the pair and skin kernels as written out in
        :func:`~magchain.physics.dipole.dipole_coupling_hessian_sym` and
        :func:`~magchain.physics.bending.bend_energy_hessian_sym` (a KKT function of half the
        operations); False: CasADi differentiates the kernels twice, as magchain did before
        (the same values to about 1e-15 relative, rounded differently).

    Returns
    -------
    SymbolicModel
        Its ``meta`` holds ``spheres``, ``gravity`` (whether gravity is modelled),
        ``joint_cells`` (the length d each of spheres 1..n−1's skin arcs spans, in m), ``rung``
        (the :class:`ChainRung`), ``augment`` (None, or ``augment(p18, x3, exact) -> p``
        computing the extra parameters from the 3-D variables of the current shape, None:
        straight), and for a planar rung ``to_reduced(x3, p)`` and ``to_spatial(xr, p)``, the
        maps between its in-plane coordinates and the 3-D variables of the
        :meth:`ChainRung.spatial` rung.
    """
    if rung is None:
        rung = ChainRung(neighbours=neighbours)
    elif isinstance(rung, str):
        rung = ChainRung.parse(rung)
    n = robot.spheres
    d = robot.sphere_diameter
    m = robot.sphere_moment
    e0 = KM * m * m / d**3

    # parameters: the 18 shared ones, then the rung's extras
    nx = (4 if rung.planar else 6) * (n - 1)
    n_field = {"dipole": 0, "exact": 12 * n, "uniform": 3, "gradient": 12}[rung.field]
    n_extra = (3 if rung.planar else 0) + n_field
    p = ca.SX.sym("p", N_PARAMS + n_extra)
    par = split_params(p)
    u1 = par["base_dir"]
    extra = p[N_PARAMS:]
    if rung.planar:
        e2 = extra[0:3]
        x = ca.SX.sym("x", nx)
        off = 2 * (n - 1)
        pos = [ca.SX.zeros(3)] + [x[2 * k] * u1 + x[2 * k + 1] * e2 for k in range(n - 1)]
        dip = [u1] + [x[off + 2 * k] * u1 + x[off + 2 * k + 1] * e2 for k in range(n - 1)]
    else:
        x = ca.SX.sym("x", nx)
        pos = [ca.SX.zeros(3)] + [x[3 * k : 3 * k + 3] for k in range(n - 1)]
        off = 3 * (n - 1)
        dip = [u1] + [x[off + 3 * k : off + 3 * k + 3] for k in range(n - 1)]

    # every term is a family of one small kernel of the spheres' blocks z_k = (X_k, u_k)
    # (magchain.models.assembly); block n is a virtual sphere behind the base, X = -u1, so that
    # the first skin joint bends between X_1 - X_0 and the base direction X_0 - X_n = u1
    blocks = ca.horzcat(*[ca.vertcat(q, u) for q, u in zip(pos, dip, strict=True)])
    blocks = ca.horzcat(blocks, ca.vertcat(-u1, ca.SX.zeros(3)))
    fam = _families(robot, rung, p, n_field, written_hessians)
    vals = {k: family_values(f, blocks, p) for k, f in fam.items()}
    chain = ca.sum1(vals["chain"])
    external = ca.sum1(vals["external"])
    skin_scale = robot.skin_bending_stiffness / d / e0
    skin = skin_scale * ca.sum1(vals["skin"]) if fam["skin"].size else ca.SX(0)
    has_gravity = robot.sphere_mass > 0.0 and rung.gravity
    gravity = ca.sum1(vals["gravity"]) if has_gravity else ca.SX(0)

    # constraints: equalities first; the planar model has the same ones in the same order
    order = ("contact", "unit", "apart", "catheter_first", "catheter")
    g = ca.vertcat(*[vals[k] for k in order])
    n_eq = fam["contact"].size + fam["unit"].size
    lbg = np.zeros(g.numel())
    ubg = np.concatenate([np.zeros(n_eq), np.full(g.numel() - n_eq, np.inf)])

    def weighted_families(
        sigma: ca.SX, lam: ca.SX, factors: Any, linear: bool
    ) -> list[tuple[Family, ca.SX]]:
        """The families of σ·f + λᵀg with their weights (gravity, linear in the blocks, only
        where ``linear``: it has no Hessian)."""

        def scaled(term: str, w: ca.SX) -> ca.SX:
            return w * factors[term] if factors and term in factors else w

        weighted = [(fam["chain"], scaled("chain", sigma))]
        weighted.append((fam["external"], scaled("external", sigma)))
        weighted.append((fam["skin"], scaled("skin", sigma * skin_scale)))
        if linear and has_gravity:
            weighted.append((fam["gravity"], scaled("gravity", sigma)))
        start = 0
        for k in order:
            weighted.append((fam[k], lam[start : start + fam[k].size]))
            start += fam[k].size
        return weighted

    def hessian(
        sigma: ca.SX, lam: ca.SX, factors: Any = None, symbols: Any = None, compiler: Any = None
    ) -> Any:
        """Hessian in x of σ·f + λᵀg, assembled from the kernels (SymbolicModel doc)."""
        weighted = weighted_families(sigma, lam, factors, linear=False)
        if symbols is None:
            return lagrangian_hessian(weighted, blocks, p, x)
        return lagrangian_hessian_function(weighted, blocks, p, x, symbols, compiler)

    def gradient(lam: ca.SX, factors: Any, symbols: Any, compiler: Any) -> ca.Function | None:
        """Gradient in x of f + λᵀg from the compiled kernels (SymbolicModel doc)."""
        weighted = weighted_families(ca.SX(1.0), lam, factors, linear=True)
        return lagrangian_gradient_function(weighted, blocks, p, x, symbols, compiler)

    def jacobian() -> ca.SX | None:
        """∂g/∂x from the constraint kernels (SymbolicModel doc), for the chains whose rows
        make differentiating g slow (:data:`KERNEL_JACOBIAN_MIN_ROWS`)."""
        if g.numel() < KERNEL_JACOBIAN_MIN_ROWS:
            return None
        return constraint_jacobian([fam[k] for k in order], blocks, p, x)

    positions = ca.horzcat(*[par["base_pos"] + d * q for q in pos]).T
    dipoles = ca.horzcat(*dip).T
    last = pos[-1] - pos[-2]
    tip = par["base_pos"] + d * (pos[-1] + 0.5 * last / ca.sqrt(ca.dot(last, last)))

    def initial(pv: NDArray[np.float64]) -> NDArray[np.float64]:
        if rung.planar:
            return np.concatenate(
                [np.ravel([(k, 0.0) for k in range(1, n)]), np.tile((1.0, 0.0), n - 1)]
            )
        return _straight(n, pv[PARAM_SLICES["base_dir"]])

    meta: dict[str, object] = {
        "spheres": n,
        "gravity": has_gravity,
        "joint_cells": np.full(n - 1, d),
        "rung": rung,
        "augment": None if n_extra == 0 else _augmenter(robot, rung),
    }
    if rung.planar:
        meta["to_reduced"] = _to_reduced
        meta["to_spatial"] = _to_spatial
        # the reach box of magchain.solve.forward for 2-vector blocks
        meta["x_bound"] = np.concatenate(
            [np.repeat(np.arange(1, n) + 0.5, 2), np.full(2 * (n - 1), 1.5)]
        )
    return SymbolicModel(
        lagrangian_hessian=hessian,
        lagrangian_gradient=gradient,
        kernel_jacobian=jacobian,
        hessian_rows=int(g.numel()),
        name="ball_chain",
        rung=rung.name,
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
        meta=meta,
    )


_PAIR_MAP = np.zeros((9, 12))
"""(X_b − X_a, u_a, u_b) = T·(z_a, z_b) for the blocks z = (X, u) of a pair."""
_PAIR_MAP[0:3, 0:3], _PAIR_MAP[0:3, 6:9] = -np.eye(3), np.eye(3)
_PAIR_MAP[3:6, 3:6], _PAIR_MAP[6:9, 9:12] = np.eye(3), np.eye(3)

_BEND_MAP = np.zeros((6, 18))
"""(X_b − X_a, X_c − X_b) = T·(z_a, z_b, z_c) for the blocks of a joint."""
_BEND_MAP[0:3, 0:3], _BEND_MAP[0:3, 6:9] = -np.eye(3), np.eye(3)
_BEND_MAP[3:6, 6:9], _BEND_MAP[3:6, 12:15] = -np.eye(3), np.eye(3)


def _families(
    robot: BallChain, rung: ChainRung, p: ca.SX, n_field: int, written: bool = True
) -> dict[str, Family]:
    """The ball chain's energy and constraint families (kernels of the blocks z = (X, u), the
    scaled centre and unit dipole; block n is the virtual sphere behind the base), in E0 units;
    with the pair and skin kernels' Hessians written out where ``written``.
    """
    n = robot.spheres
    d, m = robot.sphere_diameter, robot.sphere_moment
    e0 = KM * m * m / d**3
    par = split_params(p)
    lead = 3 if rung.planar else 0
    za, zb, zc = (ca.SX.sym(name, 6) for name in ("za", "zb", "zc"))
    none = ca.SX.sym("none", 0)

    def kernel(name: str, zs: list[ca.SX], value: ca.SX, inst: ca.SX = none) -> ca.Function:
        return ca.Function(name, [*zs, inst, p], [value])

    def rows(pairs: list[tuple[int, ...]], k: int) -> NDArray[np.intp]:
        return np.asarray(pairs, dtype=np.intp).reshape(-1, k)

    reach = n if rung.neighbours is None else rung.neighbours
    pairs = [(i, j) for i in range(n) for j in range(i + 1, min(n, i + reach + 1))]
    # sphere-sphere: the dipole coupling of unit dipoles at scaled distance, in units of E0
    chain = kernel("pair", [za, zb], dipole_coupling_sym(zb[:3] - za[:3], za[3:], zb[3:]))
    # its Hessian written out in (X_b − X_a, u_a, u_b), pulled back to the two blocks
    chain_hessian = (
        kernel(
            "pair_hessian",
            [za, zb],
            pull_back(dipole_coupling_hessian_sym(zb[:3] - za[:3], za[3:], zb[3:]), _PAIR_MAP),
        )
        if written
        else None
    )

    # external: -m u.(B + B_magnet(p)) in units of E0 (sphere 1's term is a constant, kept so
    # that the reported energy is the model's)
    p_world = par["base_pos"] + d * za[:3]
    b = par["field"]
    field_extra = p[N_PARAMS + lead : N_PARAMS + lead + n_field]
    inst = none
    if rung.field in ("dipole", "exact"):
        b = b + dipole_field_sym(p_world - par["mag_pos"], par["mag_mom"])
    if rung.field == "exact":
        inst = ca.SX.sym("c", 12)
        b = b + inst[0:3] + ca.reshape(inst[3:12], 3, 3).T @ p_world
    elif rung.field == "uniform":
        b = b + field_extra[0:3]
    elif rung.field == "gradient":
        grad = ca.reshape(field_extra[3:12], 3, 3).T
        b = b + field_extra[0:3] + grad @ (p_world - par["base_pos"])
    external = kernel("external", [za], -(m / e0) * ca.dot(za[3:], b), inst)
    per_sphere = ca.reshape(field_extra, 12, n) if rung.field == "exact" else None

    # skin: the bend between the links X_b - X_a and X_c - X_b at sphere b (1..n-1)
    skin = kernel("bend", [za, zb, zc], bend_energy_sym(zb[:3] - za[:3], zc[:3] - zb[:3]))
    joints = [(n, 0, 1)] + [(k - 1, k, k + 1) for k in range(1, n - 1)]
    with_skin = robot.skin_bending_stiffness > 0.0 and rung.skin
    skin_hessian = (
        kernel(
            "bend_hessian",
            [za, zb, zc],
            pull_back(bend_energy_hessian_sym(zb[:3] - za[:3], zc[:3] - zb[:3]), _BEND_MAP),
        )
        if written and with_skin
        else None
    )
    with_gravity = robot.sphere_mass > 0.0 and rung.gravity
    gravity = kernel(
        "gravity", [za], gravity_energy_sym(robot.sphere_mass / e0, par["gravity"], p_world)
    )

    # constraints: contact and no interpenetration |X_b - X_a|^2 >= 1, unit dipoles, catheter
    # (sphere 2 in front of the base plane; the others outside a radius-d cylinder)
    r = zb[:3] - za[:3]
    apart = kernel("apart", [za, zb], ca.dot(r, r) - 1.0)
    unit = kernel("unit", [za], ca.dot(za[3:], za[3:]) - 1.0)
    u1 = par["base_dir"]
    first = kernel("catheter_first", [za], ca.dot(za[:3], u1))
    s = ca.dot(za[:3], u1)
    catheter = kernel("catheter", [za], ca.dot(za[:3], za[:3]) - ca.fmin(s, 0.0) ** 2 - 1.0)
    window = n if rung.contact_window is None else rung.contact_window
    far = [(i, j) for i in range(n) for j in range(i + 2, min(n, i + window + 1))]
    return {
        "chain": Family(chain, rows(pairs, 2), hessian=chain_hessian),
        "external": Family(external, rows([(i,) for i in range(n)], 1), per_sphere),
        "skin": Family(skin, rows(joints if with_skin else [], 3), hessian=skin_hessian),
        "gravity": Family(gravity, rows([(i,) for i in range(n)] if with_gravity else [], 1)),
        "contact": Family(apart, rows([(k, k + 1) for k in range(n - 1)], 2)),
        "unit": Family(unit, rows([(k,) for k in range(1, n)], 1)),
        "apart": Family(apart, rows(far, 2)),
        "catheter_first": Family(first, rows([(1,)], 1)),
        "catheter": Family(catheter, rows([(i,) for i in range(2, n)], 1)),
    }


def _straight(n: int, direction: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 3-D variables of the straight chain of ``n`` spheres along the base ``direction``."""
    u = np.asarray(direction, dtype=float)
    return np.concatenate([np.concatenate([k * u for k in range(1, n)]), np.tile(u, n - 1)])


# -- numbers the rungs need ------------------------------------------------------------------
def _augmenter(
    robot: BallChain, rung: ChainRung
) -> Callable[[NDArray[np.float64], NDArray[np.float64] | None, ExactField], NDArray[np.float64]]:
    n = robot.spheres

    def augment(
        p18: NDArray[np.float64], x3: NDArray[np.float64] | None, exact: ExactField
    ) -> NDArray[np.float64]:
        """The full parameter vector for ``p18`` at the shape of the 3-D variables ``x3``."""
        p18 = np.asarray(p18, dtype=float)[:N_PARAMS]
        if x3 is None:
            x3 = _straight(n, p18[PARAM_SLICES["base_dir"]])
        st = chain_state(robot, x3, p18)
        parts = [p18]
        if rung.planar:
            e2 = symmetry_plane(p18, robot.sphere_mass > 0.0 and rung.gravity)
            if e2 is None:
                raise InputError(
                    "model.fidelity",
                    f"rung {rung.name!r} needs loads (field, magnet, gravity) in one plane "
                    "through the base axis",
                )
            parts.append(e2)
        base = p18[PARAM_SLICES["base_pos"]]
        if rung.field == "exact":
            pts = st.positions
            b_ex, g_ex = exact(pts, p18)
            b_dp, g_dp = dipole_field_and_gradient(
                pts, p18[PARAM_SLICES["mag_pos"]], p18[PARAM_SLICES["mag_mom"]]
            )
            db, dg = b_ex - b_dp, g_ex - g_dp
            c = db - np.einsum("kab,kb->ka", dg, pts)
            parts.append(np.concatenate([c, dg.reshape(-1, 9)], axis=1).ravel())
        elif rung.field in ("uniform", "gradient"):
            b0, g0 = exact(base[None, :], p18)
            parts.append(b0[0])
            if rung.field == "gradient":
                parts.append(g0[0].ravel())
        return np.concatenate(parts)

    return augment


def _plane(p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.asarray(p[PARAM_SLICES["base_dir"]], float), np.asarray(p[N_PARAMS : N_PARAMS + 3])


def _to_reduced(x3: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """The in-plane coordinates (e1 = base direction, e2 = p[18:21]) of a 3-D x."""
    e1, e2 = _plane(p)
    blocks = np.asarray(x3, dtype=float).reshape(-1, 3)
    return np.column_stack([blocks @ e1, blocks @ e2]).ravel()


def _to_spatial(xr: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 3-D x (centres and dipoles, see the module doc) of in-plane coordinates ``xr``."""
    e1, e2 = _plane(p)
    blocks = np.asarray(xr, dtype=float).reshape(-1, 2)
    return (blocks[:, :1] * e1 + blocks[:, 1:] * e2).ravel()


# -- energy gradients in NumPy, for error estimates ------------------------------------------
@dataclass(frozen=True)
class ChainState:
    """A 3-D ball chain configuration in the model's scaled variables.

    Attributes
    ----------
    centres : ndarray, shape (n, 3)
        Xᵢ = (pᵢ − p_base)/d, sphere 1 first (at the origin).
    dipoles : ndarray, shape (n, 3)
        Unit dipoles, sphere 1's along the base direction.
    positions : ndarray, shape (n, 3)
        Centres in m (world frame).
    """

    centres: NDArray[np.float64]
    dipoles: NDArray[np.float64]
    positions: NDArray[np.float64]


def chain_state(robot: BallChain, x3: NDArray[np.float64], p: NDArray[np.float64]) -> ChainState:
    """The configuration of 3-D variables ``x3`` (shape (6(n − 1),)) under parameters ``p``."""
    n = robot.spheres
    x3 = np.asarray(x3, dtype=float)
    centres, dipoles = np.zeros((n, 3)), np.empty((n, 3))
    centres[1:] = x3[: 3 * (n - 1)].reshape(n - 1, 3)
    dipoles[0], dipoles[1:] = p[PARAM_SLICES["base_dir"]], x3[3 * (n - 1) :].reshape(n - 1, 3)
    positions = p[PARAM_SLICES["base_pos"]] + robot.sphere_diameter * centres
    return ChainState(centres, dipoles, positions)


def _pack(d_centres: NDArray[np.float64], d_dipoles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Gradients per sphere (shape (n, 3) each) to a gradient in x (sphere 1 is fixed)."""
    return np.concatenate([d_centres[1:].ravel(), d_dipoles[1:].ravel()])


def _pair_terms(st: ChainState, s: int) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """Energy (E0) of all pairs ``s`` places apart and its gradients by centre and dipole."""
    X, U = st.centres, st.dipoles
    n = X.shape[0]
    a, b = U[:-s], U[s:]
    r = X[s:] - X[:-s]
    r2 = np.sum(r * r, axis=1)
    r1 = np.sqrt(r2)
    ar, br, ab = np.sum(a * r, 1), np.sum(b * r, 1), np.sum(a * b, 1)
    inv3, inv5 = 1.0 / (r2 * r1), 1.0 / (r2 * r2 * r1)
    energy = float(np.sum(dipole_coupling(r, a, b)))
    d_a = b * inv3[:, None] - 3.0 * (br * inv5)[:, None] * r
    d_b = a * inv3[:, None] - 3.0 * (ar * inv5)[:, None] * r
    d_r = (-3.0 * ab * inv5 + 15.0 * ar * br * inv5 / r2)[:, None] * r - 3.0 * inv5[:, None] * (
        br[:, None] * a + ar[:, None] * b
    )
    dc = np.zeros((n, 3))
    du = np.zeros((n, 3))
    dc[s:] += d_r
    dc[:-s] -= d_r
    du[:-s] += d_a
    du[s:] += d_b
    return energy, dc, du


def energy_gradients(
    robot: BallChain, x3: NDArray[np.float64], p: NDArray[np.float64]
) -> dict[str, NDArray[np.float64]]:
    """Gradients with respect to the 3-D variables x of the energy pieces a rung can drop.

    Parameters
    ----------
    robot : BallChain
    x3 : ndarray, shape (6(n − 1),)
        3-D variables (module doc).
    p : ndarray, shape (>= 18,)
        Parameters (only the first 18 are used).

    Returns
    -------
    dict
        In units of E0 per scaled variable: ``"pairs"``, shape (n − 1, 6(n − 1)), row s − 1 the
        gradient of all sphere pairs s places apart; ``"skin"`` and ``"gravity"``, shape
        (6(n − 1),), the gradients of the skin's bending energy and of gravity.
    """
    n = robot.spheres
    st = chain_state(robot, x3, p)
    nx = 6 * (n - 1)
    pairs = np.zeros((n - 1, nx))
    for s in range(1, n):
        _, dc, du = _pair_terms(st, s)
        pairs[s - 1] = _pack(dc, du)
    X, U = st.centres, st.dipoles

    d = robot.sphere_diameter
    e0 = KM * robot.sphere_moment**2 / d**3
    skin = np.zeros(nx)
    ei = robot.skin_bending_stiffness
    if ei > 0.0:
        links = np.vstack([U[0], np.diff(X, axis=0)])
        la, lb = links[:-1], links[1:]
        na, nb = np.linalg.norm(la, axis=1), np.linalg.norm(lb, axis=1)
        c = np.clip(np.sum(la * lb, 1) / (na * nb), -1.0 + 1e-15, 1.0)
        dfdc = -(1.0 + theta_over_sin(1.0 - c)) / (1.0 + c)
        dca = lb / (na * nb)[:, None] - (c / na**2)[:, None] * la
        dcb = la / (na * nb)[:, None] - (c / nb**2)[:, None] * lb
        dlinks = np.zeros_like(links)
        dlinks[:-1] += dfdc[:, None] * dca
        dlinks[1:] += dfdc[:, None] * dcb
        dc = np.zeros((n, 3))
        # link k (k >= 1) is X_k - X_{k-1}; link 0 is the fixed base direction
        dc[1:] += dlinks[1:]
        dc[:-1] -= dlinks[1:]
        skin = (ei / d / e0) * _pack(dc, np.zeros((n, 3)))
    gravity = np.zeros(nx)
    if robot.sphere_mass > 0.0:
        gvec = np.asarray(p[PARAM_SLICES["gravity"]], dtype=float)
        dc = np.tile(-(robot.sphere_mass * d / e0) * gvec, (n, 1))
        gravity = _pack(dc, np.zeros((n, 3)))
    return {"pairs": pairs, "skin": skin, "gravity": gravity}


def external_gradient(
    robot: BallChain,
    x3: NDArray[np.float64],
    p: NDArray[np.float64],
    field: NDArray[np.float64],
    gradient: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Gradient in x (E0 per scaled variable) of −Σ m uᵢ·B(pᵢ) for a field given per sphere.

    Parameters
    ----------
    field : ndarray, shape (n, 3)
        B at each sphere centre in T (sphere 1's row is ignored: it is clamped).
    gradient : ndarray, shape (n, 3, 3)
        ∂B_a/∂x_b at each centre in T/m.
    """
    st = chain_state(robot, x3, p)
    d, m = robot.sphere_diameter, robot.sphere_moment
    e0 = KM * m * m / d**3
    du = -(m / e0) * np.asarray(field, dtype=float)
    dc = -(m * d / e0) * np.einsum("kab,ka->kb", np.asarray(gradient, dtype=float), st.dipoles)
    return _pack(dc, du)
