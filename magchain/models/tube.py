"""A robot mounted on the distal end of a passive elastic tube, as one symbolic model.

The robot's own model (:mod:`magchain.models.ball_chain`, :mod:`magchain.models.rods`) is
clamped at a base pose given by the parameters ``base_pos`` and ``base_dir``. Here that base
pose becomes the tube's distal end: the tube is clamped at its proximal end instead (the
parameters ``base_pos``/``base_dir`` of the mounted model are the proximal clamp), and the
robot's model is re-used unchanged with its base pose substituted by the tube's end.

The tube is N straight segments of lengths hⱼ (the rods' discretization, paper eqs.
(theta)-(elastic)): unit tangents tⱼ and node offsets qⱼ = (pⱼ − p_clamp)/ℓ from the clamp in
units of the robot's model length ℓ, tied by |tⱼ|² = 1 and qⱼ − qⱼ₋₁ = (hⱼ/ℓ)·tⱼ. Its bending
energy is the discrete arc energy (E·I/cⱼ)·θⱼ·tan(θⱼ/2) at every joint, between the clamped
direction and the first segment (cell h₁/2) and between consecutive segments (cell
(hⱼ + hⱼ₊₁)/2), and at the distal end between the last segment and the tube's end direction
t_end (cell h_N/2), a unit vector of its own: the robot's base direction is t_end, and the
robot's first joint (a ball chain's skin at sphere 1, a rod's clamp) bends against it. The
half cells at both ends make the joint cells add up to the tube's length, so that under a
constant moment the tube bends through M·L/(E·I) to second order in h (a tube whose end
direction were its last tangent would lag by half a segment, a first-order error). The tube
carries no magnetic material and no weight.

The mounted model's energy term ``skin`` is the robot's skin (or rod) bending plus the tube's
bending; ``meta["tube_energy"]`` is the tube's part alone (same units), so that reports can
give them apart. ``positions`` are the robot's nodes (base first) followed by the tube's nodes
from the clamp to the distal end (the last equals the robot's base), ``dipoles`` the robot's
dipoles followed by the tube's directions (the clamp direction, the segments' tangents before
each interior node, the end direction t_end at the distal node), one row each.

Variables are the tube's (6N + 3: tangents, offsets, t_end) followed by the robot's;
constraints are the tube's equalities, the robot's equalities, then the robot's inequalities
(``n_eq`` counts both sets of equalities). Every block of x stays a 3-vector offset or
direction that turns with the robot about the clamp axis, so the reach box and the symmetry
test of :mod:`magchain.solve.forward` apply unchanged.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..physics.bending import bend_energy_sym
from .base import N_PARAMS, PARAM_SLICES, SymbolicModel, split_params

__all__ = ["TubeModel", "mount_on_tube", "tube_cells"]


def tube_cells(lengths: NDArray[np.float64]) -> NDArray[np.float64]:
    """The tube length each joint stands for, m: h₁/2 at the clamp, (hⱼ + hⱼ₊₁)/2 between
    segments, h_N/2 at the distal end (shape (N + 1,) for N segment lengths ``lengths``; they
    add up to the tube's length)."""
    h = np.asarray(lengths, dtype=float)
    return np.concatenate([[0.5 * h[0]], 0.5 * (h[:-1] + h[1:]), [0.5 * h[-1]]])


class TubeModel:
    """Index bookkeeping of a mounted model: which rows and variables are the robot's."""

    def __init__(self, n_robot: int, lengths: NDArray[np.float64], radius: float) -> None:
        self.n_robot = int(n_robot)
        """Rows of ``positions`` that are the robot's nodes."""
        self.lengths = np.asarray(lengths, dtype=float)
        """Segment lengths of the tube, m, from the clamp."""
        self.radius = float(radius)
        """Outer radius of the tube, m."""

    @property
    def segments(self) -> int:
        """Number of tube segments N."""
        return int(self.lengths.shape[0])

    @property
    def length(self) -> float:
        """Length of the modelled tube, m."""
        return float(self.lengths.sum())


def mount_on_tube(
    model: SymbolicModel, lengths: NDArray[np.float64], bending_stiffness: float, radius: float
) -> SymbolicModel:
    """The robot of ``model`` on a tube of segment lengths ``lengths`` (m, from the clamp).

    Parameters
    ----------
    model : SymbolicModel
        The robot alone, with no parameters beyond the 18 shared ones (no rung that needs
        extras: planar or sampled exact field).
    lengths : ndarray, shape (N,)
        Lengths of the tube's segments, m, from the proximal clamp to the robot.
    bending_stiffness : float
        The tube's E·I, N m².
    radius : float
        The tube's outer radius, m (kept in ``meta["tube"]`` for wall contact).

    Returns
    -------
    SymbolicModel
        Named like ``model`` (``rung`` with ``"+tube"``); its ``meta`` is the robot's plus
        ``"tube"`` (a :class:`TubeModel`), ``"tube_energy"`` (the tube's bending energy in units
        of ``energy_scale``, a function of ``x``) and ``"robot_nx"``.
    """
    if int(model.p.numel()) != N_PARAMS:
        raise InputError(
            "model.fidelity",
            f"rung {model.rung!r} takes extra parameters; a robot on a tube needs a rung without "
            "(no planar or exact field)",
        )
    h = np.asarray(lengths, dtype=float)
    if h.ndim != 1 or h.size < 1 or not np.all(h > 0.0):
        raise InputError("tube", "needs at least one segment of positive length")
    if not bending_stiffness > 0.0:
        raise InputError("tube.youngs_modulus", "the tube's bending stiffness must be > 0")
    n_seg = int(h.size)
    ell = model.length_scale
    e0 = model.energy_scale

    x_tube = ca.SX.sym("xt", 6 * n_seg + 3)
    x_rob = ca.SX.sym("xr", model.nx)
    p = ca.SX.sym("p", N_PARAMS)
    par = split_params(p)
    u0 = par["base_dir"]
    tangents = [x_tube[3 * j : 3 * j + 3] for j in range(n_seg)]
    offsets = [ca.SX.zeros(3)] + [
        x_tube[3 * (n_seg + j) : 3 * (n_seg + j) + 3] for j in range(n_seg)
    ]
    nodes = [par["base_pos"] + ell * q for q in offsets]
    t_end = x_tube[6 * n_seg : 6 * n_seg + 3]
    end_dir = t_end / ca.sqrt(ca.dot(t_end, t_end))

    # the robot's model with its base pose at the tube's end
    p_robot = ca.vertcat(nodes[-1], end_dir, p[PARAM_SLICES["base_dir"].stop :])
    exprs = [
        *(model.terms[k] for k in model.terms),
        model.g,
        model.positions,
        model.dipoles,
        model.tip,
    ]
    subst = ca.substitute(exprs, [model.x, model.p], [x_rob, p_robot])
    keys = list(model.terms)
    terms = dict(zip(keys, subst[: len(keys)], strict=True))
    g_rob, pos_rob, dip_rob, tip = subst[len(keys) :]

    cells = tube_cells(h)
    directions = [u0, *tangents, t_end]
    tube_energy = ca.SX(0)
    for j, c in enumerate(cells):
        tube_energy += (bending_stiffness / c / e0) * bend_energy_sym(
            directions[j], directions[j + 1]
        )
    terms["skin"] = terms["skin"] + tube_energy

    rel = h / ell
    eqs_tube = [ca.dot(t, t) - 1.0 for t in (*tangents, t_end)]
    eqs_tube += [offsets[j + 1] - offsets[j] - rel[j] * tangents[j] for j in range(n_seg)]
    n_eq_tube = (n_seg + 1) + 3 * n_seg
    n_eq_r = model.n_eq
    g = ca.vertcat(*eqs_tube, g_rob[:n_eq_r], g_rob[n_eq_r:])
    lbg = np.concatenate([np.zeros(n_eq_tube), model.lbg])
    ubg = np.concatenate([np.zeros(n_eq_tube), model.ubg])

    tube_dirs = [u0, *[t / ca.sqrt(ca.dot(t, t)) for t in tangents[:-1]], end_dir]
    positions = ca.vertcat(pos_rob, ca.horzcat(*nodes).T)
    dipoles = ca.vertcat(dip_rob, ca.horzcat(*tube_dirs).T)
    reach = np.cumsum(rel)
    robot_initial = model.initial

    def initial(pv: NDArray[np.float64]) -> NDArray[np.float64]:
        pv = np.asarray(pv, dtype=float)
        u = pv[PARAM_SLICES["base_dir"]]
        xt = np.concatenate([np.tile(u, n_seg), np.concatenate([r * u for r in reach]), u])
        return np.concatenate([xt, robot_initial(pv)])

    n_robot = int(model.positions.shape[0])
    meta = {k: v for k, v in model.meta.items() if k not in ("augment", "x_bound")}
    meta.update(
        {
            "tube": TubeModel(n_robot, h, radius),
            "tube_energy": tube_energy,
            "robot_nx": model.nx,
            "augment": None,
        }
    )
    return SymbolicModel(
        name=model.name,
        rung=f"{model.rung}+tube",
        x=ca.vertcat(x_tube, x_rob),
        p=p,
        terms=terms,
        g=g,
        lbg=lbg,
        ubg=ubg,
        n_eq=n_eq_tube + n_eq_r,
        positions=positions,
        dipoles=dipoles,
        tip=tip,
        energy_scale=e0,
        length_scale=ell,
        initial=initial,
        meta=meta,
    )
