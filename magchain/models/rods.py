"""The statics of the two comparison designs (paper Sec. III) as symbolic NLPs.

Both rods are clamped at the base and discretized into N straight flexible segments (the paper's
"equally-spaced points along their length"; rung ``gN`` grades them toward the base instead),
followed for the tip-magnet rod by one rigid segment, the magnet. The decision variables are the
segments' unit tangents tⱼ and the nodes' offsets from the base qⱼ = (pⱼ − p_base)/D in units of
the rod diameter D: 3-vectors that turn with the robot about its base axis (the convention of
:mod:`magchain.models.base`), tied by the equalities |tⱼ|² = 1 and qⱼ − qⱼ₋₁ = (ℓⱼ/D)·tⱼ. The
bending and magnetic energies are written in the tangents, so they stay well scaled however
short the graded segments near the clamp are (a bend angle from differences of node positions
loses digits there), and every term stays local: the problem is sparse. Energies are in units
of E0 = E·I/L_r (L_r the flexible length); the model length of the continuation is D, as the
sphere diameter is a ball chain's, so that it does not depend on N.

- ``skin`` (rod bending): at every joint j, between two segments or, for the first one, between
  the clamped base direction and the first segment, the energy of a circular arc,
  (E·I/cⱼ)·θⱼ·tan(θⱼ/2) → E·I·θⱼ²/(2cⱼ): the paper's eqs. (theta)-(elastic), evaluated with the
  smooth :func:`magchain.physics.bending.bend_energy_sym`. cⱼ is the length of rod the joint
  stands for, half of each flexible segment next to it: ℓ between two equal segments, ℓ/2 at
  the clamp and at the joint with the rigid magnet. The half cell at the ends makes the scheme
  second order in ℓ; a full cell there would make it first order, because every segment's
  angle would then lag the continuous tangent by half a segment.
- ``external``: the tip magnet's dipole along its own axis, at its centre; for the particle rod
  a moment M·ℓⱼ along each segment, at its midpoint (uniform field plus the external magnet as
  a point dipole).
- ``gravity``: −Σ μ g·p, the segment (and magnet) masses at their midpoints.
- ``chain`` is zero: the model has no interaction between a rod's own magnetic material (the
  paper, after Wang 2021 and Lum 2016, neglects it for the particle rod).

The shape is returned as ``positions`` = the centerline nodes, base first, and ``dipoles`` =
the clamped base direction followed by the unit direction of each segment (the magnetization
direction of a particle-rod segment; the tip magnet's dipole last), one row per node. The rod's
self-contact is not modelled.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..physics.bending import bend_energy_sym
from ..physics.dipole import dipole_field_sym
from ..physics.gravity import gravity_energy_sym
from ..robots import ParticleRod, TipMagnetRod
from .base import N_PARAMS, PARAM_SLICES, SymbolicModel, split_params

__all__ = [
    "DEFAULT_RUNGS",
    "GRADING",
    "build_rod",
    "joint_cells",
    "rod_rung",
    "segment_lengths",
]

GRADING = 30.0
"""Grading of a ``"gN"`` rod mesh: the local segment length at the free end over that at the
clamp (:func:`segment_lengths`)."""

DEFAULT_RUNGS = {"tip_magnet_rod": "s40", "particle_rod": "g40"}
"""The rung ``"full"`` stands for, per design, chosen by ``scripts/convergence_study.py``: the
tip-magnet rod is a constant-curvature arc (equal segments suit it); the particle rod bends
most at its clamp, within ~(E·I/(M|B|))^½ of it in a strong field (segments graded toward it)."""


def rod_rung(robot: Any, rung: str) -> tuple[int, float]:
    """Segments and grading of model rung ``rung``: ``"full"`` (the design's default),
    ``"sN"`` (N equal segments) or ``"gN"`` (N segments graded toward the base, ratio
    :data:`GRADING`)."""
    name = DEFAULT_RUNGS[robot.design] if rung == "full" else rung
    if name[:1] in ("s", "g") and name[1:].isdigit() and int(name[1:]) >= 1:
        return int(name[1:]), (1.0 if name[0] == "s" else GRADING)
    raise InputError(
        "model.fidelity",
        f"unknown rung {rung!r} for a {robot.design} (known: full, sN for N equal segments, "
        "gN for N segments graded toward the base)",
    )


def segment_lengths(length: float, segments: int, grading: float = 1.0) -> NDArray[np.float64]:
    """Lengths in m of ``segments`` segments covering ``length`` m, graded toward the base.

    Node j sits at s = length·f(j/N) with f(ξ) = (e^{aξ} − 1)/(e^a − 1), a = ln(grading):
    f'(1)/f'(0) = ``grading`` (1: equal segments), so the last segment is grading^((N−1)/N)
    times as long as the first. The map is smooth and does not depend on N, so the scheme keeps
    its order in N.
    """
    if grading == 1.0:
        return np.full(segments, length / segments)
    a = np.log(grading)
    xi = np.linspace(0.0, 1.0, segments + 1)
    s = length * np.expm1(a * xi) / np.expm1(a)
    return np.diff(s)


def build_rod(
    robot: TipMagnetRod | ParticleRod,
    segments: int,
    grading: float = 1.0,
    length_parameter: bool = False,
) -> SymbolicModel:
    """The symbolic model of a rod design.

    Parameters
    ----------
    robot : TipMagnetRod or ParticleRod
    segments : int
        Number N of flexible segments (>= 1); a tip magnet adds one rigid segment.
    grading : float
        Local segment length at the free end over that at the clamp (>= 1; 1: equal
        segments), see :func:`segment_lengths`.
    length_parameter : bool
        Make the flexible length L (m) a parameter, appended to p (shape (N_PARAMS + 1,)):
        one model for the rod at every length, as the workspace study needs (a model per
        length costs a symbolic Hessian each). The segments stay the same fractions of L, the
        tip magnet keeps its length, and energies stay in units of E0 = E·I/L_r with L_r the
        flexible length of ``robot``; ``meta["joint_cells"]`` are the cells at L_r (at L they
        scale by L/L_r, :func:`joint_cells`).
    """
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 1:
        raise InputError("segments", f"must be an integer >= 1; instead received {segments!r}")
    if not grading >= 1.0 or not np.isfinite(grading):
        raise InputError("grading", f"must be a finite number >= 1; instead received {grading!r}")
    tip_magnet = isinstance(robot, TipMagnetRod)
    n_flex = segments
    flex_length = robot.rod_length
    magnet = [robot.magnet_length] if tip_magnet else []
    ell = ca.SX.sym("rod_length") if length_parameter else None

    def lengths_at(value: Any) -> list[Any]:
        """Segment lengths (m) at flexible length ``value`` (None: the robot's own)."""
        if value is None:
            return [float(v) for v in segment_lengths(flex_length, n_flex, grading)] + magnet
        return [value * float(f) for f in segment_lengths(1.0, n_flex, grading)] + magnet

    lengths = lengths_at(ell)
    n_seg = len(lengths)
    ei = robot.bending_stiffness
    e0 = ei / flex_length

    # x: the unit tangent of every segment, then every node's offset from the base in units of
    # the rod diameter, tied together by q_j - q_(j-1) = (l_j/D) t_j (sparse, well scaled)
    scale = robot.outer_diameter
    x = ca.SX.sym("x", 6 * n_seg)
    p = ca.SX.sym("p", N_PARAMS)
    par = split_params(p)
    u0 = par["base_dir"]
    tangents = [x[3 * j : 3 * j + 3] for j in range(n_seg)]
    offsets = [ca.SX.zeros(3)] + [x[3 * (n_seg + j) : 3 * (n_seg + j) + 3] for j in range(n_seg)]
    nodes = [par["base_pos"] + scale * q for q in offsets]
    mids = [0.5 * (nodes[j] + nodes[j + 1]) for j in range(n_seg)]

    # bending: joint j (0..n_flex-1 for a particle rod; 0..n_flex for a tip magnet rod)
    def cells_of(ls: list[Any]) -> list[Any]:
        out = []
        for j in range(n_flex + (1 if tip_magnet else 0)):
            before = 0.5 * ls[j - 1] if j >= 1 else 0.0
            after = 0.5 * ls[j] if j < n_flex else 0.0
            out.append(before + after)
        return out

    cells = cells_of(lengths)
    skin = ca.SX(0)
    directions = [u0, *tangents]
    for j, c in enumerate(cells):
        skin += (flex_length / c) * bend_energy_sym(directions[j], directions[j + 1])

    def field_at(point: ca.SX) -> ca.SX:
        return par["field"] + dipole_field_sym(point - par["mag_pos"], par["mag_mom"])

    external = ca.SX(0)
    if tip_magnet:
        external = -(robot.magnet_moment / e0) * ca.dot(tangents[-1], field_at(mids[-1]))
    else:
        for j in range(n_seg):
            mj = robot.moment_per_length * lengths[j]
            external += -(mj / e0) * ca.dot(tangents[j], field_at(mids[j]))

    masses = [robot.mass_per_length * lj for lj in lengths[:n_flex]]
    heavy = [robot.mass_per_length > 0.0] * n_flex
    if tip_magnet:
        masses.append(robot.magnet_mass)
        heavy.append(robot.magnet_mass > 0.0)
    has_mass = any(heavy)
    gravity = ca.SX(0)
    if has_mass:
        for j, mu in enumerate(masses):
            if heavy[j]:
                gravity += gravity_energy_sym(mu / e0, par["gravity"], mids[j])

    rel = [lj / scale for lj in lengths]
    links = [offsets[j + 1] - offsets[j] - rel[j] * tangents[j] for j in range(n_seg)]
    g = ca.vertcat(*[ca.dot(t, t) - 1.0 for t in tangents], *links)
    positions = ca.horzcat(*nodes).T
    dipoles = ca.horzcat(u0, *[t / ca.sqrt(ca.dot(t, t)) for t in tangents]).T

    def initial(pv: NDArray[np.float64]) -> NDArray[np.float64]:
        u = np.asarray(pv[PARAM_SLICES["base_dir"]], dtype=float)
        at = None if ell is None else float(pv[N_PARAMS])
        reach = np.cumsum([lj / scale for lj in lengths_at(at)])
        return np.concatenate([np.tile(u, n_seg), np.concatenate([r * u for r in reach])])

    return SymbolicModel(
        name=robot.design,
        rung=f"{'s' if grading == 1.0 else 'g'}{n_flex}",
        x=x,
        p=p if ell is None else ca.vertcat(p, ell),
        terms={"chain": ca.SX(0), "external": external, "skin": skin, "gravity": gravity},
        g=g,
        lbg=np.zeros(g.numel()),
        ubg=np.zeros(g.numel()),
        n_eq=int(g.numel()),
        positions=positions,
        dipoles=dipoles,
        tip=nodes[-1],
        energy_scale=e0,
        length_scale=robot.outer_diameter,
        initial=initial,
        meta={
            "gravity": has_mass,
            "joint_cells": np.asarray(cells_of(lengths_at(None)), dtype=float),
            "length_parameter": ell is not None,
            "reference_length": flex_length,
        },
    )


def joint_cells(model: SymbolicModel, p: NDArray[np.float64]) -> NDArray[np.float64]:
    """The length of rod in m each joint of a rod ``model`` stands for, at parameters ``p``
    (a model with the length as parameter: its cells scaled to the length in ``p``)."""
    cells = np.asarray(model.meta["joint_cells"], dtype=float)
    if not model.meta.get("length_parameter", False):
        return cells
    return cells * (float(p[N_PARAMS]) / float(model.meta["reference_length"]))
