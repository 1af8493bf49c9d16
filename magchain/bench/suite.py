"""The fixed suite of load cases that ``magchain bench`` runs every (model, method) pair on.

Each :class:`BenchCase` is one robot under one load, solved cold from straight, plus a nearby load
for a warm (continuation) step from that solution:

- ``validation-psiXX``: the paper's validation chain (Sec. IV.A, as shipped in
  ``problems/validation_down.toml``: ten 3.175 mm N42 spheres, 0.5 mm Ecoflex skin, gravity) under
  the N52 cylinder magnet on its gimbal at ψ (warm step: ψ + 1°);
- ``chain-N``: N spheres of the design comparison (0.9 mm N52, 0.05 mm Ecoflex skin, Table I) in a
  uniform 40 mT field at 90° to the axis, no gravity (warm step: 91°);
- ``tip-magnet-rod``, ``particle-rod``: the comparison rods (20 mm, Table I) in the same field,
  when their models are registered.

The reference of a case is its ``reference`` rung (the exact field and all pairs for a ball chain;
160 segments for a rod) solved by IPOPT at a tight tolerance. Chains longer than
:data:`REFERENCE_MAX_SPHERES` have no all-pairs reference (its symbolic Hessian is dense and takes
minutes to build): their rows have no error, they are timed only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..models.base import pack_params
from ..robots import BallChain, ParticleRod, TipMagnetRod
from ..scene import Base, Environment, Gravity, Magnet, UniformField
from ..scenes.ladder import MagnetShape

__all__ = [
    "COMPILED_METHODS",
    "EXPENSIVE_METHODS",
    "REFERENCE_MAX_SPHERES",
    "BenchCase",
    "bench_suite",
    "chain_case",
    "validation_case",
]

REFERENCE_MAX_SPHERES = 40
"""Longest chain with an all-pairs reference in the suite."""
EXPENSIVE_METHODS = ("scipy-slsqp", "scipy-trust-constr", "ipopt-lbfgs")
"""Methods run only on a case's ``expensive`` rungs: each solve takes 0.1 s to a minute."""
COMPILED_METHODS = ("ipopt-codegen", "newton-codegen")
"""Methods run only on a case's ``compiled`` rungs: compiling a model's C code takes seconds
for 5 spheres and minutes for 10 (gcc -O1; cached on disk after that)."""

# the validation experiment (paper Sec. IV.A; problems/validation_down.toml)
V1, V2, V3 = 0.15, 0.20, 0.35
MAGNET = {"diameter": 76.2e-3, "length": 38.1e-3, "remanence": 1.48}


@dataclass(frozen=True)
class BenchCase:
    """One robot under one load.

    Attributes
    ----------
    name : str
    robot : a robot design
    params, warm_params : ndarray, shape (18,)
        The load, and the nearby load of the warm step.
    magnet : (diameter, length) or None
        The external magnet's size in m.
    models : tuple of str
        Rungs to run.
    reference : str or None
        The reference rung (None: no reference, rows are timed only).
    size : int
        Spheres (ball chain) or segments of the default rung (rods), for the length chart.
    expensive : tuple of str
        Rungs on which the slow methods (:data:`EXPENSIVE_METHODS`) run too.
    compiled : tuple of str
        Rungs on which the compiled methods (:data:`COMPILED_METHODS`) run too.
    methods : tuple of str or None
        Methods to run (None: every registered one).
    """

    name: str
    robot: Any
    params: NDArray[np.float64]
    warm_params: NDArray[np.float64]
    magnet: MagnetShape
    models: tuple[str, ...]
    reference: str | None
    size: int
    expensive: tuple[str, ...] = ()
    compiled: tuple[str, ...] = ()
    methods: tuple[str, ...] | None = None


def validation_robot() -> BallChain:
    """The validation chain as shipped (0.5 mm skin assumed; see the scene file)."""
    return BallChain.from_remanence(
        10,
        3.175e-3,
        1.32,
        sphere_mass=0.13e-3,
        skin_youngs_modulus=42.7e3,
        skin_thickness=0.5e-3,
    )


def validation_env(psi_deg: float, direction: float = 1.0) -> Environment:
    """The magnet on its gimbal at ψ (degrees), dipole along ``direction`` × e1, with gravity."""
    psi = math.radians(psi_deg)
    pos = (V3 - V1 * math.sin(psi), 0.0, V1 * math.cos(psi) - V2)
    mag = Magnet.from_remanence(
        MAGNET["diameter"], MAGNET["length"], MAGNET["remanence"], pos, (direction, 0.0, 0.0)
    )
    return Environment(magnet=mag, gravity=Gravity((0.0, 0.0, -9.81)))


def validation_case(psi_deg: float, models: tuple[str, ...], **kw: Any) -> BenchCase:
    """The validation chain at ψ (warm step: ψ + 1°)."""
    base = Base()
    return BenchCase(
        name=f"validation-psi{psi_deg:g}",
        robot=validation_robot(),
        params=pack_params(base, validation_env(psi_deg)),
        warm_params=pack_params(base, validation_env(psi_deg + 1.0)),
        magnet=(MAGNET["diameter"], MAGNET["length"]),
        models=models,
        reference="exact",
        size=10,
        **kw,
    )


def design_chain(spheres: int) -> BallChain:
    """A ball chain of the design comparison: 0.9 mm N52 spheres in a 0.05 mm Ecoflex skin."""
    return BallChain.from_remanence(
        spheres, 0.9e-3, 1.48, skin_youngs_modulus=42.7e3, skin_thickness=0.05e-3
    )


def field_env(angle_deg: float, strength: float = 0.04) -> Environment:
    """A uniform field at ``angle_deg`` from the +x robot axis, in the x-z plane."""
    a = math.radians(angle_deg)
    return Environment(field=UniformField(strength, (math.cos(a), 0.0, math.sin(a))))


def chain_case(spheres: int, models: tuple[str, ...], **kw: Any) -> BenchCase:
    """``spheres`` design-comparison spheres in 40 mT at 90° (warm step: 91°)."""
    base = Base()
    return BenchCase(
        name=f"chain-{spheres}",
        robot=design_chain(spheres),
        params=pack_params(base, field_env(90.0)),
        warm_params=pack_params(base, field_env(91.0)),
        magnet=None,
        models=models,
        reference="full" if spheres <= REFERENCE_MAX_SPHERES else None,
        size=spheres,
        **kw,
    )


def _rod_cases(quick: bool) -> list[BenchCase]:
    out: list[BenchCase] = []
    base = Base()
    p, pw = pack_params(base, field_env(90.0)), pack_params(base, field_env(91.0))
    rod: Any = TipMagnetRod.from_remanence(20e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, 1.48)
    models = ("s10", "s20") if quick else ("s10", "s20", "s40", "s80")
    out.append(BenchCase("tip-magnet-rod", rod, p, pw, None, models, "s160", 40, ("s10",)))
    rod = ParticleRod.from_remanence(20e-3, 1e-3, 128.2e3, 0.59)
    models = ("g10", "g20") if quick else ("g10", "g20", "g40", "g80")
    out.append(BenchCase("particle-rod", rod, p, pw, None, models, "g160", 40, ("g10",)))
    return out


def bench_suite(quick: bool = False) -> list[BenchCase]:
    """The suite: ``quick`` (under 2 minutes) or full (under 10 minutes on a quiet machine)."""
    if quick:
        cases = [
            validation_case(30.0, ("exact", "planar-exact", "full", "k4")),
            chain_case(5, ("full", "k2"), expensive=("full",), compiled=("full",)),
            chain_case(10, ("full", "planar", "k2")),
            chain_case(20, ("k2",)),
        ]
        return cases + _rod_cases(True)
    ladder = ("exact", "planar-exact", "full", "planar", "k2", "k4", "planar-k4", "gradient")
    ladder += ("uniform", "noskin", "nogravity")
    cases = [
        validation_case(30.0, ladder, expensive=("full", "planar")),
        validation_case(90.0, ("exact", "planar-exact", "full", "planar", "k4", "gradient")),
        chain_case(5, ("full", "planar", "k2"), expensive=("full", "planar"), compiled=("full",)),
        chain_case(10, ("full", "planar", "k2", "k4", "planar-k4"), expensive=("full",)),
        chain_case(20, ("full", "planar", "k2", "k4", "planar-k4")),
        chain_case(40, ("k4", "planar-k4", "k8"), methods=("ipopt", "newton")),
        chain_case(100, ("k4", "planar-k4"), methods=("ipopt", "newton")),
    ]
    return cases + _rod_cases(False)
