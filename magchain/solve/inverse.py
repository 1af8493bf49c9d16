"""Inverse planning: the external magnet pose that brings the robot's tip to a target.

The decision variables are the magnet's centre c (m) and its unit dipole direction u; the
magnet's moment magnitude is fixed. Every sphere centre must stay at least ``min_distance`` from c
(where the point-dipole model of the magnet holds) and c may be limited to a box. The objective is

    F(c, u) = |tip − target|² / d²  +  ρ (|c − c₀|² / ℓ² + |u − u₀|²),

the squared tip error in sphere diameters d plus a small pull toward the starting pose (c₀, u₀),
so that among the many poses that put the tip on the target (five pose coordinates for three tip
coordinates) the planner returns one near where the magnet already is; ℓ is a pose length
(default: the magnet diameter).

Two methods (``PLAN_METHODS``):

``"outer"`` (the default)
    A trust-region Gauss-Newton (Levenberg-Marquardt) iteration over the pose around
    warm-started forward solves. d(tip)/d(pose) and d(centres)/d(pose) come from the implicit
    function theorem on the forward KKT system (:mod:`magchain.solve.sensitivity`). Each step
    solves a five-variable QP (linearized distance constraints, the box, the trust region, a cap
    of ``max_move`` sphere diameters on the predicted sphere moves) and adds half the geodesic
    acceleration (the tip's path curves strongly in the one direction the tip barely moves in:
    toward or away from the base). A step is accepted only when the equilibrium found from the
    previous one, started from its second-order prediction, stays within ``jump_tol`` sphere
    diameters of that prediction, is stable and keeps every constraint: the accepted iterates
    are a continuation path, and the final equilibrium is the one a user gets by moving the
    magnet through them. The damped steps are minimum-norm in the pose directions that leave
    the tip where it is, so the pose found is near the start; ``nearest_iter`` undamped steps
    can move it further toward the minimizer of F. When the iteration stops short of the target (a
    local minimum of the tip error, often on the box), it is restarted along other paths
    (:meth:`Planner.seeds`).
``"kkt"``
    One NLP over the shape and the pose together, with the forward problem's first-order
    conditions (∇ₓL = 0, the equalities, the inequalities active at the starting equilibrium
    held active with signed multipliers, the others kept feasible) as constraints, solved by
    IPOPT (exact Hessian, adaptive barrier, the shape in the reach box, the centre within
    ``POSE_REACH`` pose lengths of the start). When it does not converge, the tip target is
    approached in pieces. The planned equilibrium must pass the second-order test (the NLP
    only knows first-order conditions and often ends on a saddle of the energy); the planned
    pose is then realized by moving the magnet along straight segments (centre linear,
    direction along the great circle) with the same predictor-corrector steps, and the
    realized shape must match the planned one.

Either way, a realized equilibrium that misses the target, is unstable or lies on another branch
than the plan assumed is not ``reached``: the planner repairs it (outer iterations from the
realized state, extending the path) when ``repair`` is on, and reports it otherwise.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..models.base import PARAM_SLICES, pack_params
from ..results import Equilibrium
from ..scene import PLAN_METHODS, Base, Environment, Magnet, PlanSettings
from ..validate import non_negative, vector3
from .continuation import slerp
from .forward import ForwardSolver, reach_box
from .sensitivity import EquilibriumSensitivity, KKTSensitivity
from .threads import single_threaded

__all__ = [
    "DEFAULT_METHOD",
    "PLAN_METHODS",
    "PlanConstraints",
    "PlanOptions",
    "PlanResult",
    "PlanState",
    "Planner",
    "Pose",
    "plan_json",
    "trajectory_json",
]

DEFAULT_METHOD = "outer"
"""The default planning method (faster and more reliable in ``scripts/bench_plan.py``)."""

_POS, _MOM = PARAM_SLICES["mag_pos"], PARAM_SLICES["mag_mom"]
_BIG = 1e20  # "no bound" for the QP
POSE_REACH = 3.0
"""Method "kkt": the magnet centre stays within this many pose lengths ℓ of its start (per
axis) in one NLP, besides the ``[plan]`` box."""
_MIN_RADIUS, _MAX_RADIUS = 1e-6, 2.0  # trust radii of the outer iteration (ℓ and radians)
_STALL_STEPS, _STALL_DECREASE = 8, 0.02  # stop when 8 accepted steps lower F by less than 2 %


# -- data -------------------------------------------------------------------------------------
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

    def __post_init__(self) -> None:
        if self.method not in PLAN_METHODS:
            raise InputError(
                "method", f"unknown method {self.method!r} (known: {', '.join(PLAN_METHODS)})"
            )
        non_negative("regularization", self.regularization)


@dataclass(frozen=True)
class PlanResult:
    """The outcome of planning one target.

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
    state : PlanState or None
        The final pose with its equilibrium and derivatives: the start of the next plan.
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
    state: PlanState | None = field(default=None, repr=False)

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


# -- cached building blocks -------------------------------------------------------------------
_SENSITIVITIES: dict[int, tuple[Any, KKTSensitivity]] = {}
_QPS: dict[int, Any] = {}
_KKT_PROGRAMS: dict[tuple[int, tuple[bool, ...], int], tuple[Any, _KKTProgram]] = {}


def _sensitivity_for(model: Any) -> KKTSensitivity:
    key = id(model)
    if key not in _SENSITIVITIES or _SENSITIVITIES[key][0] is not model:
        _SENSITIVITIES[key] = (model, KKTSensitivity(model))
    return _SENSITIVITIES[key][1]


_STEP_SOLVERS: dict[int, tuple[ForwardSolver, ForwardSolver]] = {}
STEP_MAX_ITER = 40
"""IPOPT iteration limit of a path step's solve: a step that needs more is not continuous."""


def _step_solver_for(solver: ForwardSolver) -> ForwardSolver:
    """``solver`` with the iteration limit of path steps (built once per solver)."""
    key = id(solver)
    if key not in _STEP_SOLVERS or _STEP_SOLVERS[key][0] is not solver:
        fast = solver
        if solver.options.max_iter > STEP_MAX_ITER:
            fast = solver.with_options(max_iter=STEP_MAX_ITER)
        _STEP_SOLVERS[key] = (solver, fast)
    return _STEP_SOLVERS[key][1]


def _qp_for(n: int) -> Any:
    """A dense 5-variable QP solver with n + 3(n − 1) constraint rows (daqp)."""
    if n not in _QPS:
        rows = n + 3 * (n - 1)
        _QPS[n] = ca.conic(
            "pose_step",
            "daqp",
            {"h": ca.Sparsity.dense(5, 5), "a": ca.Sparsity.dense(rows, 5)},
            {"error_on_fail": False},
        )
    return _QPS[n]


def _tangent_basis(u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors orthogonal to the unit vector ``u`` and to each other."""
    a = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def _interpolate(a: Pose, b: Pose, s: float) -> Pose:
    """The pose a fraction ``s`` from ``a`` to ``b``: centre linear, direction great circle."""
    u = slerp(a.direction, b.direction, s)
    return Pose((1.0 - s) * a.position + s * b.position, u / np.linalg.norm(u))


class _KKTProgram:
    """Method "kkt": one NLP over (x, c/ℓ, u, λ) with the forward KKT conditions as constraints.

    ``active`` marks the forward constraints held active (all equalities, and the inequalities
    active at the starting equilibrium); their multipliers are variables (signed for the
    inequalities), the others are zero and their constraints are kept feasible.
    """

    def __init__(self, model: Any, active: tuple[bool, ...], options: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        self.model = model
        self.active = np.asarray(active, dtype=bool)
        nx = model.nx
        n_eq = model.n_eq
        act = np.flatnonzero(self.active)
        inact = np.flatnonzero(~self.active)
        d = model.length_scale
        n = int(model.positions.shape[0])
        x = ca.SX.sym("x", nx)
        cs = ca.SX.sym("c", 3)
        u = ca.SX.sym("u", 3)
        lam = ca.SX.sym("lam", act.size)
        par = ca.SX.sym("P", 18 + 3 + 3 + 3 + 4)
        p_env, target, c0s, u0 = par[0:18], par[18:21], par[21:24], par[24:27]
        rho, dmin, ell, mom = par[27], par[28], par[29], par[30]
        p_expr = ca.vertcat(p_env[0:9], ell * cs, mom * u, p_env[15:18])
        fns = ca.Function(
            "forward_pieces",
            [model.x, model.p],
            [
                ca.gradient(model.objective, model.x),
                ca.jacobian(model.g, model.x),
                model.g,
                model.tip,
                model.positions,
            ],
        )
        grad_f, jac, g, tip, pos = fns(x, p_expr)
        stationarity = grad_f + ca.mtimes(jac[act.tolist(), :].T, lam)
        rel = pos - ca.repmat((ell * cs).T, n, 1)
        clear = ca.sum2(rel * rel) / d**2 - (dmin / d) ** 2
        cons = [stationarity, g[act.tolist()], ca.sumsqr(u) - 1.0]
        lbg = [np.zeros(nx), model.lbg[act], np.zeros(1)]
        ubg = [np.zeros(nx), model.lbg[act], np.zeros(1)]
        if inact.size:
            cons.append(g[inact.tolist()])
            lbg.append(model.lbg[inact])
            ubg.append(np.full(inact.size, np.inf))
        cons.append(clear)
        lbg.append(np.zeros(n))
        ubg.append(np.full(n, np.inf))
        err = (tip - target) / d
        obj = ca.sumsqr(err) + rho * (ca.sumsqr(cs - c0s) + ca.sumsqr(u - u0))
        z = ca.vertcat(x, cs, u, lam)
        self.nz = int(z.numel())
        self.nx = nx
        self.n_lam = int(act.size)
        self.lam_ineq = act >= n_eq
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        self.solver = ca.nlpsol(
            "plan_kkt", "ipopt", {"x": z, "p": par, "f": obj, "g": ca.vertcat(*cons)}, options
        )
        self.tip = ca.Function("plan_tip", [z, par], [tip])
        self.build_time_s = time.perf_counter() - t0

    def solve(
        self,
        p_env: NDArray[np.float64],
        target: NDArray[np.float64],
        guess: tuple[NDArray[np.float64], Pose, NDArray[np.float64]],
        q0: Pose,
        rho: float,
        dmin: float,
        ell: float,
        moment: float,
        lower: NDArray[np.float64] | None,
        upper: NDArray[np.float64] | None,
    ) -> tuple[Pose, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int, bool, str]:
        """Solve from ``guess`` = (x, pose, multipliers of the held-active constraints).

        Returns (pose, x, tip (m), multipliers, iterations, success, status).
        """
        x_g, pose_g, lam_g = guess
        par = np.concatenate(
            [p_env, target, q0.position / ell, q0.direction, [rho, dmin, ell, moment]]
        )
        z0 = np.concatenate([x_g, pose_g.position / ell, pose_g.direction, lam_g])
        lbx = np.full(self.nz, -np.inf)
        ubx = np.full(self.nz, np.inf)
        reach = reach_box(self.model, p_env)
        if reach is not None:
            lbx[: self.nx], ubx[: self.nx] = -reach, reach
        lbx[self.nx + 3 : self.nx + 6], ubx[self.nx + 3 : self.nx + 6] = -1.5, 1.5
        cs = slice(self.nx, self.nx + 3)
        lbx[cs] = q0.position / ell - POSE_REACH
        ubx[cs] = q0.position / ell + POSE_REACH
        if lower is not None:
            lbx[cs] = np.maximum(lbx[cs], lower / ell)
        if upper is not None:
            ubx[cs] = np.minimum(ubx[cs], upper / ell)
        lam_slice = slice(self.nx + 6, self.nz)
        lam0 = z0[lam_slice]
        bound = 10.0 * (1.0 + np.max(np.abs(lam0), initial=0.0))
        lb_lam, ub_lam = np.full(self.n_lam, -bound), np.full(self.n_lam, bound)
        ub_lam[self.lam_ineq] = 0.0
        lbx[lam_slice], ubx[lam_slice] = lb_lam, ub_lam
        sol = self.solver(x0=z0, p=par, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        stats = self.solver.stats()
        z = np.asarray(sol["x"]).ravel()
        u = z[self.nx + 3 : self.nx + 6]
        pose = Pose(ell * z[self.nx : self.nx + 3], u / np.linalg.norm(u))
        tip = np.asarray(self.tip(z, par)).ravel()
        status = stats["return_status"]
        ok = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        return pose, z[: self.nx], tip, z[lam_slice], int(stats["iter_count"]), ok, status


def _kkt_program_for(model: Any, active: tuple[bool, ...], max_iter: int) -> _KKTProgram:
    key = (id(model), active, max_iter)
    if key not in _KKT_PROGRAMS or _KKT_PROGRAMS[key][0] is not model:
        opts = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-10,
            "ipopt.acceptable_tol": 1e-7,
            "ipopt.max_iter": max_iter,
            "ipopt.mu_strategy": "adaptive",
        }
        _KKT_PROGRAMS[key] = (model, _KKTProgram(model, active, opts))
    return _KKT_PROGRAMS[key][1]


# -- the planner ------------------------------------------------------------------------------
class Planner:
    """Plans magnet poses for one robot, base and environment (field, gravity, magnet).

    Parameters
    ----------
    solver : ForwardSolver
        The forward solver of the robot's model (e.g. from
        :func:`magchain.solve.scene_solve.solver_for`).
    base : Base
    environment : Environment
        Loads; its magnet (required) gives the magnet's size, moment and starting pose.
    constraints : PlanConstraints
    options : PlanOptions or None
    """

    def __init__(
        self,
        solver: ForwardSolver,
        base: Base,
        environment: Environment,
        constraints: PlanConstraints,
        options: PlanOptions | None = None,
    ) -> None:
        if environment.magnet is None:
            raise InputError("magnet", "planning needs an external magnet ([magnet] table)")
        self.solver = solver
        self.model = solver.model
        self.base = base
        self.environment = environment
        self.magnet = environment.magnet
        self.constraints = constraints
        self.options = options or PlanOptions()
        self.length = float(self.options.pose_length or self.magnet.diameter)
        self._p_env = pack_params(base, environment)
        self._sens = _sensitivity_for(self.model)
        self._n = int(self.model.positions.shape[0])
        self._qp = _qp_for(self._n)
        self._warm = _step_solver_for(solver)
        self._solves = 0
        self._clear = np.inf

    # -- helpers ---------------------------------------------------------------------------
    def start_pose(self) -> Pose:
        """The environment's magnet pose."""
        return Pose(np.asarray(self.magnet.position, float), np.asarray(self.magnet.direction))

    def params(self, pose: Pose) -> NDArray[np.float64]:
        """The forward parameter vector (18,) with the magnet at ``pose``."""
        p = self._p_env.copy()
        p[_POS] = pose.position
        p[_MOM] = self.magnet.moment * pose.direction
        return p

    def state(self, pose: Pose, eq: Equilibrium) -> PlanState:
        """``eq`` (a converged equilibrium at ``pose``) with its derivatives and verdict."""
        p = self.params(pose)
        sens = self._sens.evaluate(eq.x, p, eq.lam_g, self.solver.symmetry_generator(eq.x, p))
        eq = replace(eq, stable=sens.verdict.stable, min_eigenvalue=sens.verdict.min_eigenvalue)
        return PlanState(pose, p, eq, sens)

    @single_threaded
    def start_state(self, pose: Pose | None = None) -> PlanState:
        """The equilibrium at ``pose`` (default: the starting pose), solved from straight."""
        pose = pose or self.start_pose()
        eq = self.solver.solve(self.params(pose))
        self._solves += 1
        return self.state(pose, eq)

    def _check_start(self, st: PlanState) -> None:
        c = self.constraints
        if c.clearance(st.eq.positions, st.pose.position) < -1e-9:
            raise InputError(
                "magnet.position",
                f"the starting pose is closer than plan.min_distance = {c.min_distance:g} m "
                "to a sphere",
            )
        if not c.in_box(st.pose.position, slack=1e-9):
            raise InputError("magnet.position", "the starting pose lies outside the [plan] box")

    def _error(self, st: PlanState, target: NDArray[np.float64]) -> float:
        return float(np.linalg.norm(st.eq.tip - target))

    def _moved(self, st: PlanState, q0: Pose) -> float:
        """How far the pose is from ``q0``: the larger of |Δc|/ℓ and the turn in radians."""
        turn = float(np.arccos(np.clip(st.pose.direction @ q0.direction, -1.0, 1.0)))
        return max(float(np.linalg.norm(st.pose.position - q0.position)) / self.length, turn)

    def _objective(self, st: PlanState, target: NDArray[np.float64], q0: Pose) -> float:
        r = (st.eq.tip - target) / self.model.length_scale
        dc = (st.pose.position - q0.position) / self.length
        du = st.pose.direction - q0.direction
        return float(r @ r) + self.options.regularization * float(dc @ dc + du @ du)

    # -- one continuous step ------------------------------------------------------------------
    def _step(self, st: PlanState, pose: Pose) -> tuple[PlanState | None, str, float]:
        """The equilibrium at ``pose`` continued from ``st``.

        Returns the new state (None when the step is not continuous or not allowed), the
        reason of a refusal, and the distance between the equilibrium found and its
        first-order prediction in model lengths (inf when the solve failed).
        """
        p = self.params(pose)
        dp = p - st.p
        x_pred = st.eq.x + st.sens.dx_dp @ dp
        lam_pred = st.eq.lam_g + st.sens.dlam_dp @ dp
        pos_pred = st.sens.positions + st.sens.dpositions_dp @ dp
        if self.options.second_order:
            so = self._sens.second_order(st.sens, dp)
            x_pred = x_pred + 0.5 * so.dx2
            second = 0.5 * so.dpositions2
            pos_pred = pos_pred + second
            bend = float(np.max(np.linalg.norm(second, axis=1))) / self.model.length_scale
            if bend > self.options.jump_tol:  # beyond the predictor's reach: do not solve
                return None, f"the predicted shape curves {bend:.2g} sphere diameters", 2 * bend
        eq = self._warm.solve(p, x_pred, lam_pred, stability=False, escape=False)
        self._solves += 1
        if not eq.success:
            return None, f"forward solve failed ({eq.status})", np.inf
        dev = float(np.max(np.linalg.norm(eq.positions - pos_pred, axis=1)))
        dev /= self.model.length_scale
        if dev > self.options.jump_tol:
            return None, f"the shape jumps {dev:.2g} sphere diameters from its prediction", dev
        clear = self.constraints.clearance(eq.positions, pose.position)
        if clear < 0.0:
            return None, "min_distance would be violated", dev
        new = self.state(pose, eq)
        if not new.eq.stable:
            return None, "the equilibrium turns unstable", dev
        self._clear = min(self._clear, clear)
        return new, "", dev

    def _resize(self, size: float, dev: float) -> float:
        """A step size whose predictor error (quadratic in the size) is about jump_tol/2."""
        if not np.isfinite(dev):
            return 0.25 * size
        ratio = 0.5 * self.options.jump_tol / max(dev, 1e-12)
        return size * float(np.clip(np.sqrt(ratio), 0.1, 2.0))

    # -- the outer (implicit-function) iteration ----------------------------------------------
    def _pose_step(
        self,
        st: PlanState,
        target: NDArray[np.float64],
        q0: Pose,
        radius: float,
        damping: float,
    ) -> tuple[NDArray[np.float64] | None, float, float, NDArray[np.float64]]:
        """The step (δc/ℓ, a, b) within ``radius``: the step, the decrease of F its model
        predicts, the decrease the Gauss-Newton (linear) model predicts for the QP step, and
        the tangent basis of the direction."""
        o, c = self.options, self.constraints
        d, ell, rho, n = self.model.length_scale, self.length, o.regularization, self._n
        u = st.pose.direction
        tang = np.column_stack(_tangent_basis(u))  # (3, 2): u' = normalize(u + tang @ (a, b))
        mom = self.magnet.moment
        s_dp = st.sens
        jt = np.hstack([s_dp.dtip_dp[:, _POS] * ell, s_dp.dtip_dp[:, _MOM] @ tang * mom]) / d
        jp = np.concatenate(
            [s_dp.dpositions_dp[:, :, _POS] * ell, s_dp.dpositions_dp[:, :, _MOM] @ tang * mom],
            axis=2,
        )  # (n, 3, 5): m per scaled pose unit
        r = (st.eq.tip - target) / d
        zeta = np.concatenate([(st.pose.position - q0.position) / ell, tang.T @ (u - q0.direction)])
        hess = jt.T @ jt + (rho + damping) * np.eye(5)
        grad = jt.T @ r + rho * zeta
        rel = st.eq.positions - st.pose.position
        dist = np.linalg.norm(rel, axis=1)
        nrm = rel / dist[:, None]
        jd = np.einsum("ik,ikj->ij", nrm, jp)  # d|p_i − c| = n_iᵀ(dp_i − dc)
        jd[:, :3] -= nrm * ell
        a = np.vstack([jd / d, jp[1:].reshape(-1, 5) / d])
        lba = np.concatenate(
            [(c.min_distance - dist) / d + 1e-6, np.full(3 * (n - 1), -o.max_move)]
        )
        uba = np.concatenate([np.full(n, _BIG), np.full(3 * (n - 1), o.max_move)])
        lbx, ubx = np.full(5, -radius), np.full(5, radius)
        if c.lower is not None:
            lbx[:3] = np.minimum(np.maximum(lbx[:3], (c.lower - st.pose.position) / ell), 0.0)
        if c.upper is not None:
            ubx[:3] = np.maximum(np.minimum(ubx[:3], (c.upper - st.pose.position) / ell), 0.0)
        sol = self._qp(h=hess, g=grad, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        if not self._qp.stats()["success"]:
            return None, 0.0, 0.0, tang

        def decrease(step: NDArray[np.float64], r2: NDArray[np.float64]) -> float:
            # model of F: |r + Jδ + ½ r''|² + ρ|ζ + δ|², against F = |r|² + ρ|ζ|²
            res, z = r + jt @ step + 0.5 * r2, zeta + step
            return float(r @ r - res @ res) + rho * float(zeta @ zeta - z @ z)

        v = np.asarray(sol["x"]).ravel()
        pred = pred_lin = decrease(v, np.zeros(3))
        if o.geodesic and pred > 0.0:
            # δ = v + ½a with a = −(JᵀJ + μ)⁻¹Jᵀr''(v, v): the model residual r + Jv + ½(r'' + Ja)
            # loses the part of the tip path's curvature J can undo; used while the
            # acceleration is modest, 2|a| <= 0.75|v| (Transtrum & Sethna 2012)
            r2 = self._tip_curvature(st, v, tang) / d
            acc = -np.linalg.solve(hess, jt.T @ r2)
            pred = decrease(v, r2)
            if 2.0 * np.linalg.norm(acc) <= 0.75 * np.linalg.norm(v):
                geo = np.clip(v + 0.5 * acc, lbx, ubx)
                pred_geo = decrease(geo, r2)
                if pred_geo > pred:
                    return geo, pred_geo, pred_lin, tang
        return v, pred, pred_lin, tang

    def _tip_curvature(
        self, st: PlanState, v: NDArray[np.float64], tang: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """d²tip/ds² (m) along the pose path c + sℓv_c, normalize(u + s·tang·v_ab) at s = 0."""
        u, mom = st.pose.direction, self.magnet.moment
        t = tang @ v[3:]
        dp = np.zeros_like(st.p)
        dp[_POS] = self.length * v[:3]
        dp[_MOM] = mom * t
        ddp = np.zeros_like(st.p)
        ddp[_MOM] = -mom * float(t @ t) * u  # normalize(u + s t)'' at s = 0, t ⊥ u
        return self._sens.second_order(st.sens, dp, ddp).dtip2

    def _outer(
        self,
        st: PlanState,
        target: NDArray[np.float64],
        q0: Pose,
        path: list[Pose],
        max_iter: int,
    ) -> tuple[PlanState, int, str]:
        """Trust-region Gauss-Newton from ``st``; returns (state, iterations, message)."""
        o, c = self.options, self.constraints
        radius = o.trust_radius
        f = self._objective(st, target, q0)
        history = [f]
        near = o.converge_fraction * c.tolerance
        polish = -1  # nearest-pose iterations left once the tip is on target (-1: not yet)
        for it in range(max_iter + 1):
            if polish < 0 and self._error(st, target) <= near:
                if o.nearest_iter == 0 or o.regularization == 0.0 or self._moved(st, q0) < 0.25:
                    return st, it, "converged"  # a short move is nearest to first order
                polish = o.nearest_iter
            if polish == 0:
                return st, it, "converged (nearest pose)"
            if it == max_iter:
                break
            damping = 0.0 if polish > 0 else o.damping
            step, pred, pred_lin, tang = self._pose_step(st, target, q0, radius, damping)
            if polish > 0:
                polish -= 1
            if step is None:
                radius *= 0.25
                if radius < _MIN_RADIUS:
                    return st, it + 1, "no feasible step within the constraints"
                continue
            if pred_lin <= 1e-14 + 1e-10 * f:
                if polish >= 0:
                    return st, it + 1, "converged (nearest pose)"
                return st, it + 1, "stationary: no descent within the constraints"
            if pred <= 0.0:
                radius *= 0.25
                if radius < _MIN_RADIUS:
                    return st, it + 1, "the tip error's curvature allows no descent"
                continue
            centre = st.pose.position + self.length * step[:3]
            if c.lower is not None:
                centre = np.maximum(centre, c.lower)
            if c.upper is not None:
                centre = np.minimum(centre, c.upper)
            u = st.pose.direction + tang @ step[3:]
            trial, why, dev = self._step(st, Pose(centre, u / np.linalg.norm(u)))
            f_new = self._objective(trial, target, q0) if trial is not None else np.inf
            ratio = (f - f_new) / pred
            size = float(np.max(np.abs(step)))
            if polish >= 0 and trial is not None and self._error(trial, target) > near:
                trial = None  # the nearest-pose search keeps the tip on target
            if trial is None or ratio < 1e-4:
                radius = min(self._resize(size, dev), 0.5 * size) if trial is None else 0.25 * size
                if radius < _MIN_RADIUS:
                    reason = why or "no further decrease"
                    return st, it + 1, f"the branch cannot be continued ({reason})"
                continue
            if polish >= 0 and f - f_new < 1e-3 * f:
                st, f = trial, f_new
                path.append(st.pose)
                return st, it + 1, "converged (nearest pose)"
            st, f = trial, f_new
            path.append(st.pose)
            history.append(f)
            if (
                len(history) > _STALL_STEPS
                and f > (1.0 - _STALL_DECREASE) * history[-_STALL_STEPS - 1]
            ):
                if self._error(st, target) > c.tolerance:
                    return st, it + 1, "stalled: the tip error no longer decreases"
            if ratio > 0.75 and size > 0.9 * radius:
                radius = min(self._resize(size, dev), 2.0 * radius, _MAX_RADIUS)
            elif ratio < 0.25:
                radius = 0.5 * size
        return st, max_iter, "iteration limit"

    # -- walking a straight path ------------------------------------------------------------
    @single_threaded
    def walk(self, start: PlanState, goal: Pose) -> tuple[PlanState, bool, list[Pose]]:
        """Move the magnet from ``start`` straight to ``goal`` (centre linear, direction on the
        great circle), each equilibrium continued from the previous one.

        Returns the state reached (at ``goal`` unless the branch ended on the way), whether it
        ended (a fold: the next equilibrium is not continuous), and the poses passed.
        """
        path = [start.pose]
        st, snapped, _ = self._walk(start, goal, path)
        return st, snapped, path

    def objective(self, st: PlanState, target: Any, q0: Pose) -> float:
        """F at ``st`` for ``target`` (m) and the starting pose ``q0`` (module doc)."""
        return self._objective(st, np.asarray(target, dtype=float), q0)

    def _walk(self, st: PlanState, goal: Pose, path: list[Pose]) -> tuple[PlanState, bool, str]:
        """Move the magnet from ``st`` straight to ``goal``; returns (state, snapped, message)."""
        o = self.options
        start = st.pose
        s, h = 0.0, 1.0
        while s < 1.0 - 1e-12:
            h = min(h, 1.0 - s)
            pose = _interpolate(start, goal, s + h)
            dp = self.params(pose) - st.p
            move = float(np.max(np.abs(st.sens.dpositions_dp @ dp))) / self.model.length_scale
            if move > o.max_move and h > 1.0 / 1024.0:
                h *= max(0.9 * o.max_move / move, 1.0 / 64.0)
                continue
            trial, why, _ = self._step(st, pose)
            if trial is None:
                h *= 0.5
                if h < 1.0 / 1024.0:
                    return st, True, f"the branch ends on the way ({why})"
                continue
            st, s = trial, s + h
            path.append(st.pose)
            h = min(2.0 * h, 1.0)
        return st, False, "realized"

    # -- other paths ------------------------------------------------------------------------
    def seeds(self, target: NDArray[np.float64]) -> list[Pose]:
        """Poses from which the field at the base points along the target direction t̂.

        At the starting distance R from the base and at 0.75 R: in front (the base on the
        magnet's axis, dipole along t̂), beside the chain on the side gravity pulls it to and
        on the opposite side (the base on the magnet's equator, dipole along −t̂), and behind
        (on the axis again). Poses outside the ``[plan]`` box are moved into it; poses too
        close to the chain (min_distance plus the chain's reach) are dropped.
        """
        b = np.asarray(self.base.position, dtype=float)
        t = np.asarray(target, dtype=float) - b
        if not np.linalg.norm(t) > 0.0:
            return []
        t /= np.linalg.norm(t)
        g = self.environment.gravity_vector
        side = g - (g @ t) * t
        if not np.linalg.norm(side) > 1e-9 * max(float(np.linalg.norm(g)), 1.0):
            side = _tangent_basis(t)[0]
        side /= np.linalg.norm(side)
        radius = float(np.linalg.norm(np.asarray(self.magnet.position) - b))
        blocks = self.model.initial(self._p_env).reshape(-1, 3)
        reach = float(np.max(np.linalg.norm(blocks, axis=1))) * self.model.length_scale
        c = self.constraints
        out: list[Pose] = []
        for r in (radius, 0.75 * radius):
            for where, direction in ((t, t), (side, -t), (-side, -t), (-t, t)):
                centre = b + r * where
                if c.lower is not None:
                    centre = np.maximum(centre, c.lower)
                if c.upper is not None:
                    centre = np.minimum(centre, c.upper)
                if np.linalg.norm(centre - b) >= c.min_distance + reach:
                    out.append(Pose(centre, direction))
        return out

    def _restart(
        self,
        start: PlanState,
        target: NDArray[np.float64],
        q0: Pose,
        best: PlanState,
        best_path: list[Pose],
        message: str,
    ) -> tuple[PlanState, list[Pose], int, str]:
        """Other paths: walk from the start to each of :meth:`seeds`, then outer iterations
        from wherever the walk got; keep the lowest tip error."""
        tol = self.constraints.tolerance
        iterations = 0
        for k, seed in enumerate(self.seeds(target)[: self.options.restarts]):
            path = [start.pose]
            st, _, _ = self._walk(start, seed, path)
            st, its, msg = self._outer(st, target, q0, path, self.options.max_iter)
            iterations += its
            if self._error(st, target) < self._error(best, target):
                best, best_path, message = st, path, f"via seed pose {k + 1}: {msg}"
            if self._error(best, target) <= tol:
                break
        return best, best_path, iterations, message

    # -- method "kkt" -------------------------------------------------------------------------
    def _plan_kkt(
        self, start: PlanState, target: NDArray[np.float64], q0: Pose, path: list[Pose]
    ) -> tuple[PlanState, NDArray[np.float64], int, bool, bool, str]:
        """The KKT NLP, then the walk to its pose.

        When the NLP does not converge for the whole move of the tip, the tip target is moved
        in pieces along the straight line from the start tip (each NLP started from the
        previous one's solution, pieces halved down to 1/4); the realization then walks
        through every piece's pose. Returns (state, planned tip, iterations, snapped,
        realized as planned, message).
        """
        o, c = self.options, self.constraints
        active = tuple(bool(v) for v in start.sens.verdict.active)
        program = _kkt_program_for(self.model, active, o.kkt_max_iter)
        guess = (start.eq.x, start.pose, start.eq.lam_g[np.asarray(active)])
        tip0 = start.eq.tip
        plans: list[tuple[Pose, NDArray[np.float64]]] = []
        planned_tip = tip0
        done, h, iterations = 0.0, 1.0, 0
        ok, status = True, ""
        while done < 1.0 - 1e-12:
            s_try = min(1.0, done + h)
            goal = tip0 + s_try * (target - tip0)
            pose, x, tip, lam, its, ok, status = program.solve(
                self._p_env,
                goal,
                guess,
                q0,
                o.regularization,
                c.min_distance,
                self.length,
                self.magnet.moment,
                c.lower,
                c.upper,
            )
            iterations += its
            if not ok:
                h *= 0.5
                if h < 0.25:
                    break
                continue
            plans.append((pose, x))
            guess, done, planned_tip = (x, pose, lam), s_try, tip
            h = min(2.0 * h, 1.0 - done) if done < 1.0 else h
        if not ok:
            return start, planned_tip, iterations, False, False, f"the KKT NLP: {status}"
        pose, x = plans[-1]
        lam_full = np.zeros(self.model.g.numel())
        lam_full[np.asarray(active)] = guess[2]
        p_plan = self.params(pose)
        verdict = self._sens.evaluate(
            x, p_plan, lam_full, self.solver.symmetry_generator(x, p_plan)
        ).verdict
        if not verdict.stable:
            message = "the planned equilibrium is not stable (a saddle of the energy)"
            return start, planned_tip, iterations, False, False, message
        st = start
        for pose, x in plans:
            st, snap, message = self._walk(st, pose, path)
            if snap:
                return st, planned_tip, iterations, True, False, message
            if float(np.max(np.abs(st.eq.x - x))) > o.jump_tol:
                message = "realized on another branch than planned"
                return st, planned_tip, iterations, False, False, message
        pieces = f" in {len(plans)} pieces" if len(plans) > 1 else ""
        return st, planned_tip, iterations, False, True, f"planned{pieces} and realized"

    # -- public ---------------------------------------------------------------------------
    @single_threaded
    def plan(
        self,
        target: Sequence[float] | NDArray[np.float64],
        start: PlanState | None = None,
    ) -> PlanResult:
        """Plan the magnet pose that brings the tip to ``target`` (m, world frame).

        Parameters
        ----------
        target : array-like, shape (3,)
            Tip target in m.
        start : PlanState or None
            Where the magnet and the chain start (:meth:`start_state`, or a previous result's
            :attr:`PlanResult.state`); None: the environment's magnet pose and its equilibrium
            solved from straight.
        """
        t0 = time.perf_counter()
        target = np.asarray(vector3("target", target), dtype=float)
        self._solves, self._clear = 0, np.inf
        if start is None:
            start = self.start_state()
        self._check_start(start)
        o, c = self.options, self.constraints
        self._clear = c.clearance(start.eq.positions, start.pose.position)
        path: list[Pose] = [start.pose]
        q0 = start.pose
        repaired = snap = False
        realized = True
        st = start
        if not start.eq.success:
            planned_tip, iterations, message = start.eq.tip, 0, "no equilibrium at the start"
        elif o.method == "outer":
            st, iterations, message = self._outer(start, target, q0, path, o.max_iter)
            if o.restarts > 0 and self._error(st, target) > c.tolerance:
                st, path, more, message = self._restart(start, target, q0, st, path, message)
                iterations += more
            planned_tip = st.eq.tip
        else:
            st, planned_tip, iterations, snap, realized, message = self._plan_kkt(
                start, target, q0, path
            )
            if o.repair and (not realized or self._error(st, target) > c.tolerance):
                st, more, why = self._outer(st, target, q0, path, o.max_iter)
                iterations += more
                repaired, realized = True, True
                message = f"{message}; repaired by outer iterations: {why}"
        err = self._error(st, target)
        if not st.eq.success or not realized:
            status = "failed"
        elif err <= c.tolerance and st.eq.stable:
            status = "reached"
        else:
            status = "unreachable"
        return PlanResult(
            status=status,
            target=target,
            tip=st.eq.tip,
            tip_error=err,
            pose=st.pose,
            path=tuple(path),
            equilibrium=st.eq,
            stable=bool(st.eq.stable),
            solve_time_s=time.perf_counter() - t0,
            method=o.method,
            iterations=int(iterations),
            forward_solves=self._solves,
            planned_tip=np.asarray(planned_tip, dtype=float),
            repaired=repaired,
            snap=snap,
            clearance=float(self._clear),
            message=message,
            state=st,
        )

    def plan_trajectory(
        self,
        targets: Sequence[Sequence[float]] | NDArray[np.float64],
        start: PlanState | None = None,
    ) -> list[PlanResult]:
        """Plan ``targets`` (shape (k, 3), m) in order, each from the previous pose and shape."""
        out: list[PlanResult] = []
        st = start
        for k, t in enumerate(targets):
            try:
                res = self.plan(t, st)
            except InputError as err:
                raise err.within(f"targets[{k}]") from None
            out.append(res)
            st = res.state
        return out


# -- JSON ----------------------------------------------------------------------------------
def plan_json(result: PlanResult) -> dict[str, Any]:
    """The JSON object of ``magchain plan`` for one target (CONTRACT.md keys first)."""
    eq = result.equilibrium
    return {
        "status": result.status,
        "target": [float(v) for v in result.target],
        "tip": [float(v) for v in result.tip],
        "tip_error": float(result.tip_error),
        "magnet": result.pose.json(),
        "path": [q.json() for q in result.path],
        "stable": bool(result.stable),
        "shape": {
            "positions": np.asarray(eq.positions, dtype=float).tolist(),
            "dipoles": np.asarray(eq.dipoles, dtype=float).tolist(),
        },
        "solve_time_s": float(result.solve_time_s),
        "method": result.method,
        "iterations": int(result.iterations),
        "forward_solves": int(result.forward_solves),
        "planned_tip": [float(v) for v in result.planned_tip],
        "repaired": bool(result.repaired),
        "snap": bool(result.snap),
        "clearance": float(result.clearance),
        "min_eigenvalue": float(eq.min_eigenvalue) if np.isfinite(eq.min_eigenvalue) else None,
        "message": result.message,
    }


def trajectory_json(results: Sequence[PlanResult], scene: str = "") -> dict[str, Any]:
    """The JSON object of ``magchain plan --targets``: one :func:`plan_json` entry per target."""
    entries = [plan_json(r) for r in results]
    reached = sum(r.reached for r in results)
    status = "reached" if reached == len(results) else "unreachable"
    if any(r.status == "failed" for r in results):
        status = "failed"
    return {
        "scene": scene,
        "status": status,
        "reached": int(reached),
        "count": len(results),
        "solve_time_s": float(sum(r.solve_time_s for r in results)),
        "trajectory": entries,
    }
