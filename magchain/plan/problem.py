"""The planning problem and its result: magnet poses, constraints, options, results."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..results import Equilibrium
from ..scene import PLAN_METHODS, Magnet, PlanSettings
from ..solve.sensitivity import EquilibriumSensitivity
from ..validate import non_negative

__all__ = [
    "DEFAULT_METHOD",
    "POSE_REACH",
    "PlanConstraints",
    "PlanOptions",
    "PlanState",
    "Pose",
    "TargetPlan",
    "plan_in_turn",
]

DEFAULT_METHOD = "outer"
"""The default planning method (faster and more reliable in ``scripts/bench_plan.py``)."""

POSE_REACH = 3.0
"""Method "kkt": the magnet centre stays within this many pose lengths ℓ of its start (per
axis) in one NLP, besides the ``[plan]`` box."""


@dataclass(frozen=True)
class Pose:
    """A magnet pose.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Centre in m.
    direction : ndarray, shape (3,)
        Unit dipole direction.
    """

    position: NDArray[np.float64]
    direction: NDArray[np.float64]

    def json(self) -> dict[str, list[float]]:
        """``{"position": [...], "direction": [...]}``."""
        return {
            "position": [float(v) for v in self.position],
            "direction": [float(v) for v in self.direction],
        }


@dataclass(frozen=True)
class PlanConstraints:
    """What a planned pose must satisfy.

    Attributes
    ----------
    min_distance : float
        Least distance in m from the magnet centre to every sphere centre (> 0).
    lower, upper : ndarray, shape (3,), or None
        Box for the magnet centre in m (either may be None: unbounded on that side).
    tolerance : float
        Tip error in m that counts as reached.
    """

    min_distance: float
    lower: NDArray[np.float64] | None = None
    upper: NDArray[np.float64] | None = None
    tolerance: float = 1e-4

    @classmethod
    def from_settings(cls, settings: PlanSettings, magnet: Magnet) -> PlanConstraints:
        """The constraints of a ``[plan]`` table; ``min_distance`` defaults to the diameter."""
        md = settings.min_distance if settings.min_distance is not None else magnet.diameter
        lo = None if settings.position_lower is None else np.asarray(settings.position_lower)
        hi = None if settings.position_upper is None else np.asarray(settings.position_upper)
        return cls(float(md), lo, hi, float(settings.tolerance))

    def clearance(self, positions: NDArray[np.float64], centre: NDArray[np.float64]) -> float:
        """Least sphere-to-magnet-centre distance in m minus ``min_distance`` (>= 0: allowed)."""
        return float(np.min(np.linalg.norm(positions - centre, axis=1))) - self.min_distance

    def in_box(self, centre: NDArray[np.float64], slack: float = 1e-12) -> bool:
        """The centre lies in the box."""
        lo_ok = self.lower is None or bool(np.all(centre >= self.lower - slack))
        hi_ok = self.upper is None or bool(np.all(centre <= self.upper + slack))
        return lo_ok and hi_ok


@dataclass(frozen=True)
class PlanOptions:
    """Options of :class:`Planner`.

    Attributes
    ----------
    method : str
        ``"outer"`` or ``"kkt"`` (module doc).
    regularization : float
        ρ, the weight of the squared pose change (in ℓ and radians) against the squared tip
        error (in sphere diameters); >= 0.
    pose_length : float or None
        ℓ in m; None: the magnet diameter.
    max_iter : int
        Outer iterations (accepted or rejected steps) per plan.
    jump_tol : float
        Largest distance, in model lengths (sphere diameters), between an equilibrium and its
        prediction from the previous one for the step to count as continuous.
    max_move : float
        Largest predicted move of any sphere in one path step, in model lengths.
    trust_radius : float
        Initial trust radius of the outer iteration (ℓ and radians).
    damping : float
        Levenberg-Marquardt damping μ of the outer steps (added to the Gauss-Newton Hessian
        with ρ): steps are minimum-norm in the pose directions that do not move the tip, so
        the iteration drifts little from its start.
    converge_fraction : float
        The outer iteration stops when the tip error is below this fraction of the tolerance.
    repair : bool
        Repair a realized equilibrium that misses the target (outer iterations from it).
    kkt_max_iter : int
        IPOPT iteration limit of the ``"kkt"`` NLP.
    second_order : bool
        Predict each path step's equilibrium to second order (else first order).
    geodesic : bool
        Correct each outer step for the curvature of the tip's path (geodesic acceleration).
    restarts : int
        When the outer iteration from the start stops short of the target, try again along
        other paths, through up to this many of :meth:`Planner.seeds` (0: never).
    nearest_iter : int
        Once the tip is on target after a long move (more than ℓ/4 or 0.25 rad), up to this
        many undamped iterations that lower F with the tip kept on target: the pose moves
        toward the nearest one. 0 (default): stop at the target; the damped steps are
        minimum-norm in the pose directions that do not move the tip, so the pose is already
        near the start (on the benchmark's targets 6 such iterations shorten the pose change
        by about 9 % for 40 % more time).
    step_fallback : bool
        A path step whose forward solve Newton's method gives up on from the prediction (its
        step too long, no convergence) is refused as not continuous, as a jump from the
        prediction is (False, the default: the outer iteration shrinks its trust radius, a walk
        halves its step); True: it is solved by IPOPT, warm-started at the prediction. Such
        IPOPT solves were most of the slowest cold plans' time for the same targets reached:
        ``bench/plan.md`` (False) against ``bench/plan_step_fallback.md`` (True).
    carry_defect : bool
        The exact-field planner (:mod:`magchain.plan.exact`) aims its first dipole plan at
        the target less the defect of its start (the exact-field tip less the dipole tip at
        the start pose: the correction the previous plan ended with) when True (the default),
        at the target itself when False (or when the start's exact-field shape is not
        stable). Along a trajectory the defect changes little from one point to the next, so
        most points need no further correction.
    """

    method: str = DEFAULT_METHOD
    regularization: float = 1e-5
    pose_length: float | None = None
    max_iter: int = 80
    jump_tol: float = 0.25
    max_move: float = 2.0
    trust_radius: float = 0.5
    damping: float = 1e-4
    converge_fraction: float = 0.2
    repair: bool = True
    kkt_max_iter: int = 150
    second_order: bool = True
    geodesic: bool = True
    restarts: int = 4
    nearest_iter: int = 0
    step_fallback: bool = False
    carry_defect: bool = True

    def __post_init__(self) -> None:
        if self.method not in PLAN_METHODS:
            raise InputError(
                "method", f"unknown method {self.method!r} (known: {', '.join(PLAN_METHODS)})"
            )
        non_negative("regularization", self.regularization)


@dataclass(frozen=True)
class TargetPlan:
    """The outcome of planning one target, by either planner (dipole model or exact field).

    Attributes
    ----------
    status : str
        ``"reached"`` (realized tip within tolerance, stable, on the planned branch),
        ``"unreachable"`` (the best pose found leaves the tip ``tip_error`` away) or
        ``"failed"`` (no usable equilibrium).
    target, tip : ndarray, shape (3,)
        Target and realized tip in m.
    tip_error : float
        |tip − target| in m.
    pose : Pose
        The planned (final) magnet pose.
    path : tuple of Pose
        Magnet poses from the starting pose to ``pose``; each one's equilibrium was solved from
        the previous one's.
    equilibrium : Equilibrium
        The realized equilibrium at ``pose`` (``stable`` set by the second-order test).
    stable : bool
    solve_time_s : float
        Wall time of planning and realizing, in s.
    method : str
    iterations : int
        Outer iterations (``"outer"``) or IPOPT iterations of the NLP (``"kkt"``).
    forward_solves : int
        Forward solves used (planning, realization and repair).
    planned_tip : ndarray, shape (3,)
        The tip the plan predicted at ``pose`` before realization (m).
    repaired : bool
        The first realized equilibrium was not reached; outer iterations repaired it.
    snap : bool
        The realization met a fold (the equilibrium left its branch).
    clearance : float
        Least distance of any sphere to the magnet centre along the path, minus
        ``min_distance`` (m; >= 0 when the constraint held everywhere).
    message : str
        Why the plan ended as it did.
    corrections : int or None
        Aim corrections made for the exact field of the magnet (``tip``, ``equilibrium``,
        ``stable`` and ``status`` are then the exact field's, :mod:`magchain.plan.exact`);
        None: planned and realized on the dipole model alone.
    state : PlanState, ExactStart or None
        Where the next plan by the same planner starts: the final pose with its equilibrium
        (and that equilibrium's derivatives).
    """

    status: str
    target: NDArray[np.float64]
    tip: NDArray[np.float64]
    tip_error: float
    pose: Pose
    path: tuple[Pose, ...]
    equilibrium: Equilibrium
    stable: bool
    solve_time_s: float
    method: str
    iterations: int
    forward_solves: int
    planned_tip: NDArray[np.float64]
    repaired: bool = False
    snap: bool = False
    clearance: float = 0.0
    message: str = ""
    corrections: int | None = None
    state: Any = field(default=None, repr=False)

    @property
    def reached(self) -> bool:
        """``status == "reached"``."""
        return self.status == "reached"


@dataclass(frozen=True)
class PlanState:
    """A magnet pose with its equilibrium and that equilibrium's derivatives.

    Attributes
    ----------
    pose : Pose
    p : ndarray, shape (18,)
        The forward parameter vector.
    eq : Equilibrium
        The equilibrium (``stable`` from the second-order test).
    sens : EquilibriumSensitivity
    """

    pose: Pose
    p: NDArray[np.float64]
    eq: Equilibrium
    sens: EquilibriumSensitivity

    @property
    def equilibrium(self) -> Equilibrium:
        """The chain's equilibrium at ``pose`` (``eq``; the exact-field planner's states
        name theirs the same way)."""
        return self.eq


def plan_in_turn(
    plan: Callable[[Any, Any], TargetPlan],
    targets: Sequence[Sequence[float]] | NDArray[np.float64],
    start: Any,
) -> list[TargetPlan]:
    """``plan(target, state)`` for every target in order, each from the state the previous plan
    ended in (``start`` for the first); a bad target is named ``targets[k]``."""
    out: list[TargetPlan] = []
    st = start
    for k, t in enumerate(targets):
        try:
            res = plan(t, st)
        except InputError as err:
            raise err.within(f"targets[{k}]") from None
        out.append(res)
        st = res.state
    return out
