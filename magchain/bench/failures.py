"""Where methods fail: hard scenes, method × scene, and the table ``magchain bench`` writes.

Each :class:`HardCase` is a sequence of loads solved in order by continuation (the first cold
from straight), like ``magchain solve``, with every method of the ladder, and compared with a
reference (IPOPT at a tight tolerance on the same continuation). Verdicts, per (method, scene):

- ``failed``: a step did not converge;
- ``saddle``: every step converged but one ended on an unstable stationary point;
- ``wrong branch``: converged and stable, but some step's shape is farther than the case's
  ``branch_tol`` from the reference;
- ``right branch``: converged, stable and within ``branch_tol`` of the reference at every step;
- ``converged``: converged and stable where the reference itself failed (nothing to compare).

Shapes are compared modulo the rotation about the base axis when the loads are symmetric about it
(the anti-parallel field has a circle of equal minima). The table also says whether a snap was
reported, whether the forward and backward sweeps of the hysteresis scene ended on different
branches, whether a contact constraint was active, and whether the dipole model warned.

The scenes:

=====================  ===========================================================================
name                   what is hard
=====================  ===========================================================================
saddle-antiparallel    11 design spheres, 40 mT exactly anti-parallel to the axis: the straight
                       chain is a stationary saddle; a method must leave it
hysteresis             the same chain, the field turned 150° → 180° → 210° → 180° → 150°: it snaps
                       through between 180° and 210° and back between 180° and 150°; at 180° the
                       forward and backward shapes are mirror images (two branches)
curl-contact           0.2 T at 175°: the chain curls back until sphere 2 presses on the catheter
                       face (an active inequality)
weak-field             10 µT at 90°: a 0.1 mm deflection, energies 4000× below the default scale
strong-field           1 T at 90°: energies 25× above it, a nearly singular skin term
magnet-near            the validation chain pulled down by the N52 magnet to 0.9 D of its centre:
                       the dipole model is off by 19 % there (it warns); ``magnet-near-exact``
                       solves the same with the exact field
long-chain             100 design spheres (rung ``k4``), 40 mT at 90°, then 91°
=====================  ===========================================================================

The scipy baselines and the limited-memory IPOPT are skipped on the continuation-heavy scenes
(hysteresis, long chain), where a single run takes minutes; trust-constr (tens of seconds per
solve) and the compiled methods (compiling the C code of an 11-sphere model takes minutes on a
fresh machine; they solve what ``ipopt``/``newton`` solve) everywhere. The table says so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..models.base import PARAM_SLICES, pack_params
from ..physics.cylinder import DIPOLE_ERROR_LIMIT, NEAR_FACTOR
from ..results import Equilibrium
from ..scene import Base, Environment, Magnet
from ..scenes.fidelity import dipole_range
from ..scenes.ladder import MagnetShape, rung_solver
from ..solve.continuation import ContinuationOptions, continue_to
from ..solve.forward import axisymmetric_loads
from ..solve.methods import BASELINES, METHODS
from .runner import REFERENCE_OPTIONS, csv_text
from .suite import COMPILED_METHODS, MAGNET, design_chain, field_env, validation_robot

__all__ = [
    "VERDICTS",
    "HardCase",
    "HardOutcome",
    "failure_cases",
    "failures_csv",
    "failures_markdown",
    "run_failures",
]

VERDICTS = ("right branch", "wrong branch", "saddle", "failed", "converged", "skipped")


@dataclass(frozen=True)
class HardCase:
    """A hard scene: a robot, its loads in order, the rung, and how to judge a result.

    Attributes
    ----------
    name, description : str
    robot : a robot design
    params : tuple of ndarray, shape (18,)
        The loads, solved in order by continuation.
    model : str
        The rung every method solves.
    branch_tol : float
        Largest sphere position error (m) against the reference that counts as the same branch.
    magnet : (diameter, length) or None
    continuation : ContinuationOptions or None
    skip : tuple of str
        Methods not run on this scene, reported as ``skipped`` (default: the compiled ones,
        whose C code for a 10-sphere model takes minutes to compile on a fresh machine, and
        trust-constr, which takes tens of seconds per solve).
    envs : tuple of Environment
        The loads as environments (for the dipole-range check), or empty.
    """

    name: str
    description: str
    robot: Any
    params: tuple[NDArray[np.float64], ...]
    model: str = "full"
    branch_tol: float = 1e-5
    magnet: MagnetShape = None
    continuation: ContinuationOptions | None = None
    skip: tuple[str, ...] = (*COMPILED_METHODS, "scipy-trust-constr")
    envs: tuple[Environment, ...] = ()


@dataclass(frozen=True)
class HardOutcome:
    """One (scene, method) result of the hard-scene suite.

    Attributes
    ----------
    scene, method : str
    verdict : str
        One of :data:`VERDICTS`.
    converged : int
        Steps that converged, of ``steps``.
    steps : int
    stable : bool
        Every step stable.
    error_m : float
        Largest sphere position error against the reference over the steps (NaN: not compared).
    time_s : float
        Wall time of the whole sequence.
    snap : bool
        A step was reported as a snap-through (or a saddle escape).
    both_branches : bool or None
        Hysteresis scene: the forward and backward shapes at the same load differ.
    contact : bool
        An inequality constraint (contact, catheter) was active at a step.
    warned : bool
        The dipole model was used closer than one magnet diameter.
    reference_ok : bool
        The reference converged and was stable at every step (not a CSV column).
    """

    scene: str
    method: str
    verdict: str
    converged: int
    steps: int
    stable: bool
    error_m: float
    time_s: float
    snap: bool
    both_branches: bool | None
    contact: bool
    warned: bool
    reference_ok: bool = True


# -- the scenes ------------------------------------------------------------------------------
def failure_cases(quick: bool = False) -> list[HardCase]:
    """The hard scenes (``quick``: the single-step ones, without the scipy baselines)."""
    chain = design_chain(11)
    slow = (*BASELINES, *COMPILED_METHODS, "ipopt-lbfgs")

    def in_field(
        name: str,
        description: str,
        angles: Sequence[float],
        strength: float = 0.04,
        robot: Any = chain,
        **kw: Any,
    ) -> HardCase:
        """``robot`` in a uniform field turned through ``angles``."""
        kw.setdefault("branch_tol", 1e-3 * robot.sphere_diameter)
        params = tuple(pack_params(Base(), field_env(a, strength)) for a in angles)
        return HardCase(name, description, robot, params, **kw)

    near_mag = Magnet.from_remanence(
        MAGNET["diameter"], MAGNET["length"], MAGNET["remanence"], (0.03, 0.0, -0.07), (-1, 0, 0)
    )
    near_env = Environment(magnet=near_mag)
    validation = validation_robot()
    magnet_near = HardCase(
        "magnet-near",
        "validation chain, N52 magnet 0.9 D from the nearest sphere (dipole model, 19 % off)",
        validation,
        (pack_params(Base(), near_env),),
        branch_tol=1e-3 * validation.sphere_diameter,
        envs=(near_env,),
    )
    cases = [
        in_field(
            "saddle-antiparallel",
            "straight chain in an exactly anti-parallel field (a saddle)",
            [180.0],
        ),
        in_field(
            "hysteresis",
            "field 150 -> 180 -> 210 -> 180 -> 150 deg: two snaps, two branches at 180 deg",
            [150.0, 180.0, 210.0, 180.0, 150.0],
            continuation=ContinuationOptions(jump_tol=1.0, max_depth=5),
            skip=slow,
        ),
        in_field(
            "curl-contact", "0.2 T at 175 deg: sphere 2 pressed on the catheter face", [175.0], 0.2
        ),
        in_field(
            "weak-field", "10 uT at 90 deg: a 0.1 mm deflection", [90.0], 1e-5, branch_tol=1e-6
        ),
        in_field("strong-field", "1 T at 90 deg", [90.0], 1.0),
        magnet_near,
        replace(
            magnet_near,
            name="magnet-near-exact",
            description="the same with the exact cylinder field (rung exact)",
            model="exact",
            magnet=(MAGNET["diameter"], MAGNET["length"]),
        ),
        in_field(
            "long-chain",
            "100 spheres (k4), 40 mT at 90 then 91 deg",
            [90.0, 91.0],
            robot=design_chain(100),
            model="k4",
            skip=slow,
        ),
    ]
    if quick:  # the single-step scenes, without the baselines
        keep = ("saddle-antiparallel", "curl-contact", "weak-field", "magnet-near")
        keep += ("magnet-near-exact",)
        cases = [replace(c, skip=(*BASELINES, *COMPILED_METHODS)) for c in cases if c.name in keep]
    return cases


# -- running ----------------------------------------------------------------------------------
def _sequence(solver: Any, case: HardCase) -> list[Equilibrium]:
    steps = [solver.solve(case.params[0])]
    for a, b in zip(case.params[:-1], case.params[1:], strict=True):
        if not steps[-1].success:
            break
        steps.append(continue_to(solver, a, steps[-1], b, case.continuation))
    return steps


def _distance(a: Equilibrium, b: Equilibrium, p: NDArray[np.float64]) -> float:
    """Largest sphere position difference (m), modulo the axial rotation when it is a symmetry."""
    pa, pb = np.asarray(a.positions), np.asarray(b.positions)
    if not axisymmetric_loads(p):
        return float(np.max(np.linalg.norm(pa - pb, axis=1)))
    base, u = p[PARAM_SLICES["base_pos"]], p[PARAM_SLICES["base_dir"]]

    def cyl(q: NDArray[np.float64]) -> NDArray[np.float64]:
        r = q - base
        ax = r @ u
        return np.column_stack([ax, np.linalg.norm(r - ax[:, None] * u, axis=1)])

    return float(np.max(np.linalg.norm(cyl(pa) - cyl(pb), axis=1)))


def _contact(eq: Equilibrium, n_eq: int) -> bool:
    lam = np.asarray(eq.lam_g, dtype=float)[n_eq:]
    return bool(np.any(np.abs(lam) > 1e-8))


def _warned(case: HardCase, steps: Sequence[Equilibrium]) -> bool:
    for env, eq in zip(case.envs, steps, strict=False):
        mag = env.magnet
        if mag is None or not case.model or "exact" in case.model:
            continue
        err, near = dipole_range(mag, eq.positions)
        if near < NEAR_FACTOR * mag.diameter or err > DIPOLE_ERROR_LIMIT:
            return True
    return False


def _both_branches(case: HardCase, steps: Sequence[Equilibrium]) -> bool | None:
    if case.name != "hysteresis" or len(steps) < 4:
        return None
    # raw positions: the two shapes at 180 deg are mirror images, which the rotation about the
    # (then symmetric) axis maps onto each other, yet the chain sits on a different side of it
    a, b = np.asarray(steps[1].positions), np.asarray(steps[3].positions)
    return float(np.max(np.linalg.norm(a - b, axis=1))) > 0.1 * case.robot.sphere_diameter


def _judge(
    case: HardCase,
    method: str,
    steps: Sequence[Equilibrium],
    ref: Sequence[Equilibrium] | None,
    seconds: float,
    n_eq: int,
) -> HardOutcome:
    converged = sum(1 for s in steps if s.success)
    total = len(case.params)
    stable = converged == total and all(s.stable for s in steps)
    err = math.nan
    if ref is not None and converged == total and len(ref) == total:
        err = max(_distance(s, r, p) for s, r, p in zip(steps, ref, case.params, strict=True))
    if converged < total:
        verdict = "failed"
    elif not stable:
        verdict = "saddle"
    elif ref is None:
        verdict = "converged"
    elif err > case.branch_tol:
        verdict = "wrong branch"
    else:
        verdict = "right branch"
    return HardOutcome(
        scene=case.name,
        method=method,
        verdict=verdict,
        converged=converged,
        steps=total,
        stable=stable,
        error_m=err,
        time_s=seconds,
        snap=any(s.snap or s.escaped_saddle for s in steps),
        both_branches=_both_branches(case, steps),
        contact=any(_contact(s, n_eq) for s in steps),
        warned=_warned(case, steps),
    )


def run_failures(
    cases: Sequence[HardCase],
    methods: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[HardOutcome]:
    """Every (scene, method) outcome; the reference is IPOPT at ``tol = 1e-12``."""
    names = list(METHODS) if methods is None else list(methods)
    out: list[HardOutcome] = []
    for case in cases:
        ref_solver = rung_solver(case.robot, case.model, "ipopt", case.magnet, REFERENCE_OPTIONS)
        ref = _sequence(ref_solver, case)
        ref_ok = len(ref) == len(case.params) and all(r.success and r.stable for r in ref)
        for method in names:
            if method in case.skip:
                out.append(
                    HardOutcome(
                        case.name,
                        method,
                        "skipped",
                        0,
                        len(case.params),
                        False,
                        math.nan,
                        math.nan,
                        False,
                        None,
                        False,
                        False,
                        ref_ok,
                    )
                )
                continue
            solver = rung_solver(case.robot, case.model, method, case.magnet)
            t0 = time.perf_counter()
            steps = _sequence(solver, case)
            seconds = time.perf_counter() - t0
            n_eq = solver.model.n_eq
            outcome = _judge(case, method, steps, ref if ref_ok else None, seconds, n_eq)
            out.append(replace(outcome, reference_ok=ref_ok))
            if progress is not None:
                o = out[-1]
                progress(f"{case.name:20s} {method:19s} {o.verdict:13s} {o.time_s:8.3f} s")
    return out


# -- the table --------------------------------------------------------------------------------
_CSV_COLUMNS = (
    "scene",
    "method",
    "verdict",
    "converged",
    "steps",
    "stable",
    "error_m",
    "time_s",
    "snap",
    "both_branches",
    "contact",
    "warned",
)


def failures_csv(outcomes: Sequence[HardOutcome]) -> str:
    """The outcomes as CSV (one row per scene and method)."""

    def cell(v: Any) -> Any:
        return ("" if not math.isfinite(v) else f"{v:.4g}") if isinstance(v, float) else v

    return csv_text(outcomes, _CSV_COLUMNS, cell)


def _cell(o: HardOutcome) -> str:
    if o.verdict == "skipped":
        return "skipped"
    short = {"right branch": "right", "wrong branch": "**wrong**", "saddle": "**saddle**"}
    text = short.get(o.verdict, f"**failed** {o.converged}/{o.steps}")
    flags = []
    if o.snap:
        flags.append("snap")
    if o.both_branches:
        flags.append("2 branches")
    if o.contact:
        flags.append("contact")
    if o.warned:
        flags.append("warned")
    tail = f" ({', '.join(flags)})" if flags else ""
    return f"{text}{tail}, {o.time_s:.2g} s"


def failures_markdown(outcomes: Sequence[HardOutcome]) -> str:
    """The method × scene table in Markdown: verdict, flags and wall time per cell."""
    scenes = list(dict.fromkeys(o.scene for o in outcomes))
    methods = list(dict.fromkeys(o.method for o in outcomes))
    cell = {(o.scene, o.method): _cell(o) for o in outcomes}
    lines = ["| method | " + " | ".join(scenes) + " |", "|---|" + "---|" * len(scenes)]
    for m in methods:
        lines.append(f"| {m} | " + " | ".join(cell.get((s, m), "") for s in scenes) + " |")
    lines += [
        "",
        "Verdicts against IPOPT at tol = 1e-12 on the same continuation: *right* (converged, "
        "stable, on the reference's branch), *wrong* (converged and stable, another branch), "
        "*saddle* (converged to an unstable point), *failed* (steps converged / steps). Flags: "
        "*snap* a snap-through or saddle escape was reported, *2 branches* the hysteresis "
        "sweep found different shapes at 180° forward and backward, *contact* an inequality "
        "was active, *warned* the dipole model was used out of its range. Times are wall "
        "times of the whole sequence on the machine that ran the bench.",
    ]
    return "\n".join(lines) + "\n"
