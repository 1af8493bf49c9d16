"""Measuring the forward methods: build, cold solve, continuation step, accuracy.

Two families of load paths, both solved by every method of :data:`magchain.solve.methods.METHODS`
from the same start points:

- :func:`validation_path`: the chain of the validation scene (``problems/validation_down.toml``,
  passed by path; 10 spheres unless asked otherwise) with the N52 magnet moved along the gimbal
  path of the paper's Sec. IV.A,
  p_e = (v₃ − v₁ sin ψ, 0, v₁ cos ψ − v₂), ψ from 0 to 90°.
- :func:`uniform_path`: the same spheres, any number of them, in a uniform 10 mT field turned from
  the chain axis (+x) down to −z (ψ from 0 to 90°), with gravity: a load whose geometry does not
  depend on the chain length, for the cost against chain length.

:func:`measure` times one method on one path. Wall times, so a busy machine inflates them;
the medians are robust to a few interruptions, not to a machine that is busy throughout.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..models.base import SymbolicModel, pack_params
from ..results import Equilibrium
from ..robots import BallChain
from ..scene import Base, Environment, Gravity, UniformField
from ..scene_io import load_scene
from ..solve.continuation import ContinuationOptions, continue_to, solve_path
from ..solve.forward import ForwardSolver, SolverOptions
from ..solve.methods import make_method

__all__ = [
    "LoadPath",
    "SpeedRow",
    "measure",
    "reference_path",
    "uniform_path",
    "validation_path",
]

V1, V2, V3 = 0.15, 0.20, 0.35


@dataclass(frozen=True)
class LoadPath:
    """A robot and a sequence of loads ψ ↦ p.

    Attributes
    ----------
    name : str
        Family name, ``"validation"`` or ``"uniform"``.
    robot : BallChain
    params : callable
        ``params(psi_deg) -> p`` (shape (18,)).
    """

    name: str
    robot: BallChain
    params: Callable[[float], NDArray[np.float64]]

    @property
    def spheres(self) -> int:
        """Number of spheres."""
        return int(self.robot.spheres)


def validation_path(scene: str | Path, spheres: int = 10) -> LoadPath:
    """The validation chain (``spheres`` of its spheres) and the magnet's gimbal path.

    ``scene`` is the path of the validation scene (``problems/validation_down.toml`` in the
    repository): its robot, base and magnet.
    """
    sc = load_scene(scene)
    robot = replace(sc.robot, spheres=spheres)
    env0 = sc.steps[0]

    def params(psi_deg: float) -> NDArray[np.float64]:
        psi = math.radians(psi_deg)
        pos = (V3 - V1 * math.sin(psi), 0.0, V1 * math.cos(psi) - V2)
        return pack_params(sc.base, replace(env0, magnet=env0.magnet.moved(pos, (1.0, 0.0, 0.0))))

    return LoadPath("validation", robot, params)


def uniform_path(scene: str | Path, spheres: int, strength: float = 0.01) -> LoadPath:
    """The validation chain's spheres, ``spheres`` of them, in a uniform field of ``strength``
    T turned from +x toward −z, under gravity. ``scene``: the validation scene's path (its
    robot)."""
    robot = replace(load_scene(scene).robot, spheres=spheres)

    def params(psi_deg: float) -> NDArray[np.float64]:
        psi = math.radians(psi_deg)
        env = Environment(
            field=UniformField(strength, (math.cos(psi), 0.0, -math.sin(psi))),
            gravity=Gravity((0.0, 0.0, -9.81)),
        )
        return pack_params(Base(), env)

    return LoadPath("uniform", robot, params)


def reference_path(
    model: SymbolicModel, path: LoadPath, angles: Sequence[float]
) -> list[Equilibrium]:
    """IPOPT at a tight tolerance (1e-12) by continuation along ``angles`` (the first cold)."""
    ref = ForwardSolver(model, SolverOptions(tol=1e-12))
    return solve_path(ref, [path.params(a) for a in angles])


@dataclass(frozen=True)
class SpeedRow:
    """One method on one load path.

    Attributes
    ----------
    family, method : str
    spheres : int
    build_s : float
        Building the method's solvers for the (already built) model, s.
    cold_ms : float
        Median wall time of a solve from the straight chain (stability test included), ms.
    cold_iterations : float
        Median iterations of those solves (one per load).
    cold_solves : int
        How many cold solves were timed (loads × repeats).
    warm_ms : float
        Median wall time of a continuation step (1° in ψ, stability test included), ms; nan
        when not measured.
    warm_steps : int
        How many steps were timed.
    warm_solves : float
        Mean solves per step (more than 1 when continuation subdivided the step).
    fallbacks : int
        Steps a Newton method handed to IPOPT.
    error_m : float
        Largest sphere position error against the reference, over all solves timed, m.
    success : bool
        Every solve converged.
    stable : bool
        Every solve ended on a stable equilibrium.
    """

    family: str
    method: str
    spheres: int
    build_s: float
    cold_ms: float
    cold_iterations: float
    cold_solves: int
    warm_ms: float
    warm_steps: int
    warm_solves: float
    fallbacks: int
    error_m: float
    success: bool
    stable: bool


def _error(eq: Equilibrium, ref: Equilibrium) -> float:
    return float(np.max(np.linalg.norm(eq.positions - ref.positions, axis=1)))


def measure(
    method: str,
    model: SymbolicModel,
    path: LoadPath,
    reference: dict[float, Equilibrium],
    cold_angles: Sequence[float],
    warm_angles: Sequence[float],
    options: SolverOptions | None = None,
    repeats: int = 1,
    continuation: ContinuationOptions | None = None,
) -> SpeedRow:
    """Time ``method`` on ``path``: its build, cold solves at ``cold_angles`` (each ``repeats``
    times), and continuation steps along ``warm_angles`` (the first solved cold, untimed; with
    ``continuation``'s options).

    ``reference`` maps each angle used to the reference equilibrium (:func:`reference_path`).
    """
    t0 = time.perf_counter()
    solver = make_method(method, model, options)
    solver.prepare()  # IPOPT's solvers are otherwise built at their first use
    build = time.perf_counter() - t0
    errors, ok, stable = [0.0], True, True
    cold_t, cold_it = [], []
    if cold_angles:  # untimed: the first call of a solver instance allocates its memory
        solver.solve(path.params(cold_angles[0]))
    for a in cold_angles:
        p = path.params(a)
        for _ in range(max(repeats, 1)):
            t = time.perf_counter()
            eq = solver.solve(p)
            cold_t.append(time.perf_counter() - t)
        cold_it.append(eq.iterations)
        errors.append(_error(eq, reference[a]))
        ok, stable = ok and eq.success, stable and eq.stable
    warm_t, solves, fallbacks = [], [], 0
    if len(warm_angles) > 1:
        eq = solver.solve(path.params(warm_angles[0]))
        for a, b in itertools.pairwise(warm_angles):
            pa, pb = path.params(a), path.params(b)
            t = time.perf_counter()
            eq = continue_to(solver, pa, eq, pb, continuation)
            warm_t.append(time.perf_counter() - t)
            solves.append(eq.substeps)
            fallbacks += "fallback" in eq.extra
            errors.append(_error(eq, reference[b]))
            ok, stable = ok and eq.success, stable and eq.stable
    nan = float("nan")
    return SpeedRow(
        family=path.name,
        method=method,
        spheres=path.spheres,
        build_s=build,
        cold_ms=1e3 * float(np.median(cold_t)) if cold_t else nan,
        cold_iterations=float(np.median(cold_it)) if cold_it else nan,
        cold_solves=len(cold_t),
        warm_ms=1e3 * float(np.median(warm_t)) if warm_t else nan,
        warm_steps=len(warm_t),
        warm_solves=float(np.mean(solves)) if solves else nan,
        fallbacks=fallbacks,
        error_m=max(errors),
        success=ok,
        stable=stable,
    )
