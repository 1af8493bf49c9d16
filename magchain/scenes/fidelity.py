"""Which model a scene needs: the error estimate of every rung, and ``fidelity = "auto"``.

The reference is the most faithful model magchain has: the exact cylinder field of the magnet,
all sphere pairs, skin and gravity (rung ``exact``). Every other rung of the ladder
(:mod:`magchain.models.ball_chain`) leaves something out; its *estimated error* is the largest
sphere position error, in m, it makes against the reference.

How the estimate is made
------------------------
At an equilibrium x* of a rung R the reference is not in equilibrium: its energy has the extra
gradient r = ∇(U_ref − U_R)(x*) — the neglected pairs, the difference between the exact field and
R's field model (force and torque on every sphere), the skin and gravity if R drops them. One
Newton step of the reference from x*, restricted to the active constraints (and modulo the axial
symmetry when the loads have it),

    δx = −Z (Zᵀ H Z)⁻¹ Zᵀ r,      Z a basis of the null space of the active constraints' Jacobian,

is the first-order distance from x* to the reference's equilibrium on the same branch, and its
largest sphere displacement d·|δXᵢ| is the estimate. H is R's Hessian of the Lagrangian at x*
(the one the stability test uses). The estimate is exact to first order in the neglected energy;
near a fold, where Zᵀ H Z is nearly singular, it grows without bound, as the true error does. Where
Zᵀ H Z is not positive definite (an unstable point) or a kN rung's solution lets two spheres
farther apart than its contact window overlap, the estimate is infinite. A planar rung on a
planar scene adds nothing (its solution is an exact 3-D equilibrium; stability is tested in 3-D).

Because δx is linear in r, one solution gives the estimate of every rung at once: the residual of
each neglected piece (pairs s places apart for each s, each field model, skin, gravity) is solved
for once, and a rung's δx is the sum of its pieces.

``fidelity = "auto"``
---------------------
1. *Pilot*: solve the scene's first step, cold, with the exact field and all pairs (``exact``;
   ``k8`` pairs beyond 30 spheres, whose build would otherwise dominate).
2. Estimate every candidate rung from the pilot's equilibrium and take the cheapest whose estimate
   times :data:`SAFETY` is within the tolerance (``[model] tolerance``, default 10 µm). Cost is
   a count of the symbolic terms (:func:`rung_cost`): interacting pairs and contact constraints
   (×:data:`PLANAR_FACTOR` in the plane, as measured), skin and field terms, ×1.8 for the exact
   field's re-sampling. Stay with the pilot's rung (its first step is solved, its solver
   built) when it meets the tolerance itself and the cheaper rung would cost more than
   :data:`PAYOFF` of it.
3. Solve the scene with it by continuation (the pilot's first step is reused when the pilot is
   chosen; another rung's first solve starts from the pilot's shape, on its branch), and
   estimate its error again at every step's own equilibrium. If a step exceeds the
   tolerance (the loads changed along the way), the rung's path stops there, the pilot
   estimates are scaled by how far off they were and the next rung that meets the scaled
   tolerance is tried; after :data:`MAX_TRIES` rungs the scene is solved with the pilot's rung
   at all pairs, whose estimate is the re-sampling tolerance.

The result records ``{"name", "estimated_error", "requested", "tolerance", "dipole_error",
"warnings"}``; explicit rungs get the same estimate (``full`` is the paper's dipole model, so its
estimate is the dipole model's error for the scene).

The dipole model's range (docs/model.md)
----------------------------------------
Every solve with a magnet reports ``dipole_error``, the largest relative error of the point-dipole
field at the solved sphere positions (:func:`magchain.physics.cylinder.dipole_error`). A rung
that uses the dipole field *warns* (``warnings`` in the JSON, one line on standard error from
``magchain solve``) when a sphere comes closer than one magnet diameter to its centre or the
dipole error exceeds 2 %; it does not refuse, because ``auto`` and the ``exact`` rung are there to
solve such scenes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..designs.registry import design_of
from ..models.ball_chain import (
    ChainRung,
    chain_state,
    energy_gradients,
    external_gradient,
    symmetry_plane,
)
from ..models.base import N_PARAMS, PARAM_SLICES, pack_params
from ..physics.cylinder import (
    DIPOLE_ERROR_LIMIT,
    NEAR_FACTOR,
    dipole_error,
    dipole_field_and_gradient,
)
from ..results import Equilibrium
from ..scene import Magnet, Scene
from ..solve.continuation import ContinuationOptions, interpolate_params, solve_path
from ..solve.forward import SolverOptions, axial_generator
from ..solve.kkt import constrained_response
from ..solve.methods import DEFAULT_METHOD
from ..solve.stability import active_set
from .ladder import RESAMPLE_TOL, MagnetShape, RungSolver, SpatialKKT, exact_sampler, rung_solver

__all__ = [
    "PAYOFF",
    "SAFETY",
    "ModelChoice",
    "RungEstimate",
    "candidate_rungs",
    "dipole_range",
    "estimate_rungs",
    "ladder_start",
    "magnet_shape",
    "pilot_rung",
    "planar_scene",
    "rung_cost",
    "scene_params",
    "solve_steps",
    "solve_with_fidelity",
]

SAFETY = 2.0
"""A rung is chosen only if its estimate times this is within the tolerance."""
PILOT_ALL_PAIRS_MAX = 30
"""Largest chain whose pilot solve uses all pairs (longer: ``k8``)."""
NEIGHBOUR_LADDER = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64)
"""The kN rungs ``auto`` considers (those with N < n − 1)."""
PLANAR_FACTOR = 1.6
"""Cost of the planar rung relative to its 3-D twin. It has 2/3 of the variables, but its
stability test runs in 3-D on top of the planar solve (the out-of-plane modes are the ones that
fail, e.g. the validation chain's sideways buckling), so a warm Newton step costs more: in
``bench/results.csv`` (10 spheres) 3.4 ms against 2.7 ms (``exact``, ×1.24) and 2.1 ms against
1.4 ms (``full``, ×1.57); the factor is the larger ratio."""
PAYOFF = 0.5
"""``auto`` leaves the pilot's rung (whose first step is solved and whose solver is built) only for
a rung of at most this fraction of its cost: a rung that saves less costs more than it saves."""
MAX_TRIES = 3
"""Rungs ``auto`` solves a scene with before it falls back to the pilot's rung at all pairs."""
CONTACT_SLACK = 1e-6
"""A pair closer than (1 + this) diameters is in contact."""


# -- results ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RungEstimate:
    """A rung's estimated largest sphere position error (m) and its relative cost."""

    rung: str
    error_m: float
    cost: float


@dataclass(frozen=True)
class ModelChoice:
    """The rung a scene was solved with, and what is known of its error.

    Attributes
    ----------
    name : str
        The rung solved.
    requested : str
        ``[model] fidelity`` as given (``"auto"`` or a rung name).
    tolerance : float
        ``[model] tolerance`` in m.
    estimated_error : float or None
        Largest estimated sphere position error over the steps, m (None: no estimate for this
        design).
    dipole_error : float or None
        Largest relative error of the dipole field at the solved sphere positions (None: no
        magnet).
    warnings : tuple of str
        What the user should know (the dipole model used out of its range).
    candidates : tuple of RungEstimate
        ``auto`` only: every rung considered, estimated from the pilot solve.
    """

    name: str
    requested: str
    tolerance: float
    estimated_error: float | None
    dipole_error: float | None = None
    warnings: tuple[str, ...] = ()
    candidates: tuple[RungEstimate, ...] = field(default=(), repr=False)

    def json(self) -> dict[str, Any]:
        """The ``"model"`` object of the solve JSON."""

        def num(v: float | None) -> float | None:
            return None if v is None or not math.isfinite(v) else float(v)

        return {
            "name": self.name,
            "estimated_error": num(self.estimated_error),
            "requested": self.requested,
            "tolerance": float(self.tolerance),
            "dipole_error": num(self.dipole_error),
            "warnings": list(self.warnings),
        }


# -- the scene's geometry ---------------------------------------------------------------------
def magnet_shape(scene: Scene) -> MagnetShape:
    """(diameter, length) in m of the scene's magnet, or None without one."""
    for env in scene.steps:
        if env.magnet is not None:
            return (env.magnet.diameter, env.magnet.length)
    return None


def scene_params(scene: Scene) -> list[NDArray[np.float64]]:
    """The parameter vector (shape (18,)) of every step of ``scene``."""
    return [pack_params(scene.base, env) for env in scene.steps]


def planar_scene(scene: Scene, gravity: bool = True) -> bool:
    """Whether every step and the continuation between steps keep the loads in one plane
    through the base axis (:func:`magchain.models.ball_chain.symmetry_plane`)."""
    params = scene_params(scene)
    probes = list(params)
    for a, b in itertools.pairwise(params):
        probes += [interpolate_params(a, b, s) for s in (0.25, 0.5, 0.75)]
    normal = None
    for p in probes:
        e2 = symmetry_plane(p, gravity)
        if e2 is None:
            return False
        nrm = np.cross(p[PARAM_SLICES["base_dir"]], e2)
        if normal is None:
            normal = nrm
        elif np.linalg.norm(np.cross(normal, nrm)) > 1e-9:
            return False
    return True


def _has_gravity(scene: Scene) -> bool:
    return scene.robot.sphere_mass > 0.0 and any(
        env.gravity is not None and np.any(env.gravity_vector) for env in scene.steps
    )


def rung_cost(robot: Any, rung: ChainRung) -> float:
    """Relative cost of a rung: its symbolic terms, in units of one sphere pair.

    Pairs and contact constraints count 1 each, a skin bend 2, the dipole field 1 and the
    gradient field 0.3 per sphere, gravity 0.1; the planar rung costs :data:`PLANAR_FACTOR` of
    its 3-D twin and the exact field re-samples (×1.8).
    """
    n = robot.spheres
    nb = n - 1 if rung.neighbours is None else min(rung.neighbours, n - 1)
    win = n - 1 if rung.contact_window is None else min(rung.contact_window, n - 1)
    pairs = sum(n - s for s in range(1, nb + 1))
    contacts = sum(n - s for s in range(2, win + 1))
    per_sphere = {"dipole": 1.0, "exact": 1.0, "gradient": 0.3, "uniform": 0.1}[rung.field]
    terms = pairs + contacts + (n - 1) * per_sphere
    if rung.skin and robot.skin_bending_stiffness > 0.0:
        terms += 2.0 * (n - 1)
    if rung.gravity and robot.sphere_mass > 0.0:
        terms += 0.1 * (n - 1)
    if rung.planar:
        terms *= PLANAR_FACTOR
    if rung.field == "exact":
        terms *= 1.8
    return float(terms)


def candidate_rungs(scene: Scene) -> list[ChainRung]:
    """The rungs ``auto`` chooses from for a ball chain scene, cheapest first."""
    robot = scene.robot
    n = robot.spheres
    fields = ["dipole", "exact", "uniform", "gradient"] if magnet_shape(scene) else ["dipole"]
    neighbours: list[int | None] = [k for k in NEIGHBOUR_LADDER if k < n - 1] + [None]
    skins = [True, False] if robot.skin_bending_stiffness > 0.0 else [True]
    gravities = [True, False] if _has_gravity(scene) else [True]
    planar = {g: planar_scene(scene, g) for g in gravities}
    out = []
    for nb in neighbours:
        for f in fields:
            for sk in skins:
                for gr in gravities:
                    out.append(ChainRung(False, nb, f, sk, gr))
                    if planar[gr]:
                        out.append(ChainRung(True, nb, f, sk, gr))
    out.sort(key=lambda r: (rung_cost(robot, r), r.name))
    return out


def pilot_rung(scene: Scene) -> ChainRung:
    """The rung of ``auto``'s pilot solve (module doc)."""
    n = scene.robot.spheres
    nb = None if n <= PILOT_ALL_PAIRS_MAX else 8
    f = "exact" if magnet_shape(scene) else "dipole"
    return ChainRung(PLANAR_FACTOR < 1.0 and planar_scene(scene), nb, f)


# -- the estimate -----------------------------------------------------------------------------
def _kkt_at(solver: Any, eq: Equilibrium, p18: NDArray[np.float64]):
    """(model, p, hess, jac, g) of the 3-D model at the equilibrium ``eq`` of ``solver``."""
    if isinstance(solver, RungSolver):
        model = solver.model
        pm = solver.params(model, p18, eq.x)
        kkt = solver.kkt3 if solver.kkt3 is not None else _kkt_function(solver.inner)
    else:
        model, pm, kkt = solver.model, p18, _kkt_function(solver)
    hess, jac, g = kkt(eq.x, pm, eq.lam_g)
    return model, pm, np.asarray(hess), np.asarray(jac), np.asarray(g).ravel()


def _kkt_function(method: Any):
    return method.kkt if hasattr(method, "kkt") else SpatialKKT(method.model)


def _field_residuals(
    robot: Any, x3: NDArray[np.float64], p18: NDArray[np.float64], shape: MagnetShape
) -> dict[str, NDArray[np.float64]]:
    """∇(U_ext,exact − U_ext,f) at x3 for each field model f (zero without a magnet)."""
    nx = x3.size
    zero = {f: np.zeros(nx) for f in ("dipole", "exact", "uniform", "gradient")}
    mom = p18[PARAM_SLICES["mag_mom"]]
    if shape is None or not np.any(mom):
        return zero
    exact = exact_sampler(shape)
    pos = chain_state(robot, x3, p18).positions
    b_ex, g_ex = exact(pos, p18)
    base = p18[PARAM_SLICES["base_pos"]]
    b0, g0 = exact(base[None, :], p18)
    b_dp, g_dp = dipole_field_and_gradient(pos, p18[PARAM_SLICES["mag_pos"]], mom)
    models = {
        "dipole": (b_dp, g_dp),
        "uniform": (np.broadcast_to(b0, pos.shape), np.zeros_like(g_ex)),
        "gradient": (b0 + (pos - base) @ g0[0].T, np.broadcast_to(g0, g_ex.shape)),
    }
    out = dict(zero)
    for f, (b, g) in models.items():
        out[f] = external_gradient(robot, x3, p18, b_ex - b, g_ex - g)
    return out


def estimate_rungs(
    robot: Any,
    solver: Any,
    eq: Equilibrium,
    p: NDArray[np.float64],
    rungs: Sequence[ChainRung],
    shape: MagnetShape = None,
) -> dict[str, float]:
    """Estimated largest sphere position error (m) against the reference of each of ``rungs``,
    by the linear response at the equilibrium ``eq`` of ``solver`` (module doc).

    Parameters
    ----------
    robot : BallChain
    solver : Method
        The solver that found ``eq`` (its Hessian of the Lagrangian is used).
    eq : Equilibrium
        A converged equilibrium (``x``, ``lam_g`` in the 3-D layout).
    p : ndarray, shape (18,)
        Its parameters.
    rungs : sequence of ChainRung
    shape : (diameter, length) or None
        The magnet's size in m.
    """
    n, d = robot.spheres, robot.sphere_diameter
    inf = {r.name: math.inf for r in rungs}
    if not eq.success:
        return inf
    p18 = np.asarray(p, dtype=float)[:N_PARAMS]
    model, pm, hess, jac, g = _kkt_at(solver, eq, p18)
    x3 = np.asarray(eq.x, dtype=float)
    act = active_set(g, model.lbg, np.asarray(eq.lam_g, float), model.n_eq)
    a = jac[act]
    sym = axial_generator(model, x3, pm)
    if sym is not None and np.linalg.norm(sym) > 1e-9:
        a = np.vstack([a, sym / np.linalg.norm(sym)])
    grads = energy_gradients(robot, x3, p18)
    fields = _field_residuals(robot, x3, p18, shape)
    cols = [grads["pairs"].T, fields["dipole"][:, None], fields["uniform"][:, None]]
    cols += [fields["gradient"][:, None], grads["skin"][:, None], grads["gravity"][:, None]]
    delta = constrained_response(hess, a, np.hstack(cols))
    if delta is None:  # not a strict minimum
        return inf
    pair_delta = delta[:, : n - 1]
    tails = np.cumsum(pair_delta[:, ::-1], axis=1)[:, ::-1]  # tails[:, s-1] = sum over s' >= s
    named = {
        "dipole": delta[:, n - 1],
        "uniform": delta[:, n],
        "gradient": delta[:, n + 1],
        "skin": delta[:, n + 2],
        "gravity": delta[:, n + 3],
    }
    centres = chain_state(robot, x3, p18).centres
    dist = np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=-1)
    sep = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    touching = sep[(dist < 1.0 + CONTACT_SLACK) & (sep >= 2)]
    farthest_contact = int(touching.max()) if touching.size else 0

    out: dict[str, float] = {}
    for r in rungs:
        if r.contact_window is not None and farthest_contact > r.contact_window:
            out[r.name] = math.inf
            continue
        dx = np.zeros(x3.size)
        if r.neighbours is not None and r.neighbours < n - 1:
            dx += tails[:, r.neighbours]
        if r.field != "exact":
            dx += named[r.field]
        if not r.skin:
            dx += named["skin"]
        if not r.gravity:
            dx += named["gravity"]
        moves = d * np.linalg.norm(dx[: 3 * (n - 1)].reshape(n - 1, 3), axis=1)
        out[r.name] = float(moves.max())
    return out


# -- warnings about the dipole model ----------------------------------------------------------
def dipole_range(magnet: Magnet, positions: ArrayLike) -> tuple[float, float]:
    """(largest relative error of the point-dipole field at ``positions`` (k, 3) in m, distance
    in m from the magnet's centre to the nearest of them)."""
    pos = np.atleast_2d(np.asarray(positions, dtype=float))
    m = magnet
    err = dipole_error(pos, m.diameter, m.length, m.polarization, m.position, m.direction)
    near = float(np.min(np.linalg.norm(pos - np.asarray(m.position), axis=1)))
    return float(err.max()), near


def _dipole_check(
    scene: Scene, steps: Sequence[Equilibrium], rung: str
) -> tuple[float | None, tuple[str, ...]]:
    uses_dipole = design_of(scene.robot).dipole_magnet(rung)
    worst: float | None = None
    notes: list[str] = []
    for i, (env, eq) in enumerate(zip(scene.steps, steps, strict=True)):
        mag = env.magnet
        if mag is None or not eq.success:  # a failed solve's shape may sit on the magnet
            continue
        err, near = dipole_range(mag, eq.positions)
        worst = max(worst or 0.0, err)
        if not uses_dipole:
            continue
        label = f"step {i + 1}" + (f" ({env.label})" if env.label else "")
        if near < NEAR_FACTOR * mag.diameter:
            notes.append(
                f"{label}: a sphere is {near / mag.diameter:.2f} magnet diameters from the magnet "
                f"centre, closer than the dipole model's range; its field error there is "
                f'{100 * err:.0f} % (use fidelity = "auto" or "exact")'
            )
        elif err > DIPOLE_ERROR_LIMIT:
            notes.append(
                f"{label}: the dipole model of the magnet is off by {100 * err:.1f} % at "
                f'the chain (> {100 * DIPOLE_ERROR_LIMIT:.0f} %; use fidelity = "auto" or '
                '"exact")'
            )
    return worst, tuple(notes)


# -- solving a scene at its fidelity ----------------------------------------------------------
def solve_steps(
    solver: Any,
    params: Sequence[NDArray[np.float64]],
    continuation: ContinuationOptions | None = None,
    first: Equilibrium | None = None,
    near: Equilibrium | None = None,
    until: Callable[[int, Equilibrium], bool] | None = None,
    restart: Sequence[bool] | None = None,
) -> list[Equilibrium]:
    """Every step's equilibrium: the first one ``first`` (already solved), or solved from
    ``near`` (an equilibrium of another rung at the same loads), or cold; then continuation
    (stopping early when ``until``, :func:`magchain.solve.continuation.solve_path`), a step
    with ``restart`` True solved cold from the straight robot."""
    if first is None and near is not None and near.success:
        first = solver.solve(params[0], near.x, None)
        if not first.success:
            first = None
    return solve_path(solver, params, continuation, first, until, restart)


def ladder_start(
    robot: Any,
    rung: str,
    p0: NDArray[np.float64],
    method: str = DEFAULT_METHOD,
    shape: MagnetShape = None,
    options: SolverOptions | None = None,
) -> Equilibrium | None:
    """For a ball chain longer than :data:`PILOT_ALL_PAIRS_MAX` spheres at a rung with more than
    8 neighbours: the equilibrium of its ``k8`` twin at ``p0``, solved cold, to start the rung's
    own first solve from; None otherwise.

    Cold solves of long chains with all pairs are slow and fragile from the straight chain (100
    spheres: IPOPT stops at its 500-iteration limit, unconverged); from the ``k8`` shape, which
    is within its error estimate of the answer, they converge in a few iterations (8, in 1 s).
    None too when the straight chain is already a stable equilibrium at ``p0`` (a field along
    it, or none): the rung's own solve certifies it, and the twin would be built for nothing.
    """
    if not design_of(robot).rung_ladder or robot.spheres <= PILOT_ALL_PAIRS_MAX:
        return None
    spec = ChainRung.parse(rung)
    if spec.neighbours is not None and spec.neighbours <= 8:
        return None
    own = rung_solver(robot, rung, method, shape, options)  # built already by the caller
    rest = getattr(own, "rest_multipliers", None)
    x0 = own.initial(p0)
    lam = None if rest is None else rest(p0, x0)
    if lam is not None and own.stability(x0, p0, lam, certify=True).stable:
        return None  # the straight chain is already a stable equilibrium: nothing to start
    twin = replace(spec, neighbours=8)
    eq = rung_solver(robot, twin.name, method, shape, options).solve(p0)
    return eq if eq.success else None


def _solve_estimated(
    robot: Any,
    solver: Any,
    params: Sequence[NDArray[np.float64]],
    rung: ChainRung,
    shape: MagnetShape,
    continuation: ContinuationOptions | None = None,
    first: Equilibrium | None = None,
    near: Equilibrium | None = None,
    stop_over: float | None = None,
    restart: Sequence[bool] | None = None,
) -> tuple[list[Equilibrium], float]:
    """The steps solved at ``rung`` (:func:`solve_steps`) and the largest estimated error of
    ``rung`` over them; with ``stop_over``, the path stops at the first step whose estimate
    times :data:`SAFETY` exceeds it (a trial rung that fails: the later steps are not needed)."""
    errs: list[float] = []

    def over(i: int, eq: Equilibrium) -> bool:
        errs.append(_step_estimate(robot, solver, eq, params[i], rung, shape))
        return stop_over is not None and SAFETY * errs[-1] > stop_over

    steps = solve_steps(solver, params, continuation, first, near, until=over, restart=restart)
    return steps, max(errs)


def _step_estimate(
    robot: Any,
    solver: Any,
    eq: Equilibrium,
    p: NDArray[np.float64],
    rung: ChainRung,
    shape: MagnetShape,
) -> float:
    """The estimated error of ``rung`` at one step's equilibrium ``eq`` (the re-sampling
    tolerance included for the exact field)."""
    reference_like = rung.neighbours is None and rung.skin and rung.gravity
    if reference_like and (rung.field == "exact" or shape is None):
        return RESAMPLE_TOL if rung.field == "exact" and shape is not None else 0.0
    own = estimate_rungs(robot, solver, eq, p, [rung], shape)[rung.name]
    return own + (RESAMPLE_TOL if rung.field == "exact" else 0.0)


def _pilot_choice(
    scene: Scene, method: str, options: SolverOptions | None
) -> tuple[ChainRung, Equilibrium, tuple[RungEstimate, ...]]:
    """The pilot rung, its first-step equilibrium, and every candidate's estimate from it,
    cheapest first."""
    robot, shape = scene.robot, magnet_shape(scene)
    pilot = pilot_rung(scene)
    psolver = rung_solver(robot, pilot.name, method, shape, options)
    p0 = scene_params(scene)[0]
    first = psolver.solve(p0)
    cands = candidate_rungs(scene)
    est = estimate_rungs(robot, psolver, first, p0, cands, shape)
    ranked = tuple(RungEstimate(r.name, est[r.name], rung_cost(robot, r)) for r in cands)
    return pilot, first, ranked


def _pick(
    robot: Any, ranked: Sequence[RungEstimate], budget: float, pilot: ChainRung
) -> RungEstimate | None:
    """The cheapest rung whose estimate times :data:`SAFETY` is within ``budget``, unless it
    saves less than :data:`PAYOFF` of the pilot's cost and the pilot itself is within it."""
    pick = next((r for r in ranked if SAFETY * r.error_m <= budget), None)
    if pick is None or pick.rung == pilot.name:
        return pick
    own = next((r for r in ranked if r.rung == pilot.name), None)
    if own is not None and SAFETY * own.error_m <= budget:
        if pick.cost > PAYOFF * rung_cost(robot, pilot):
            return own
    return pick


def solve_with_fidelity(
    scene: Scene,
    method: str = DEFAULT_METHOD,
    options: SolverOptions | None = None,
    continuation: ContinuationOptions | None = None,
) -> tuple[list[Equilibrium], ModelChoice]:
    """Solve every step of ``scene`` at its ``[model]`` fidelity (module doc).

    Returns the equilibria, one per step, and the :class:`ModelChoice`.
    """
    robot = scene.robot
    params = scene_params(scene)
    shape = magnet_shape(scene)
    requested, tol = scene.model.fidelity, scene.model.tolerance
    restart = scene.restarts

    if not design_of(robot).rung_ladder:
        rung = "full" if requested == "auto" else requested
        solver = rung_solver(robot, rung, method, shape, options)
        steps = solve_steps(solver, params, continuation, restart=restart)
        dip, notes = _dipole_check(scene, steps, rung)
        return steps, ModelChoice(rung, requested, tol, None, dip, notes)

    if requested != "auto":
        spec = ChainRung.parse(requested)
        solver = rung_solver(robot, spec.name, method, shape, options)
        near = ladder_start(robot, spec.name, params[0], method, shape, options)
        steps, est = _solve_estimated(
            robot, solver, params, spec, shape, continuation, near=near, restart=restart
        )
        dip, notes = _dipole_check(scene, steps, spec.name)
        return steps, ModelChoice(spec.name, requested, tol, est, dip, notes)

    pilot, first, ranked = _pilot_choice(scene, method, options)
    safe = ChainRung(pilot.planar, None, pilot.field)
    budget = tol  # what a rung's pilot estimate may be, corrected after each miss
    for tries in range(MAX_TRIES + 1):
        pick = _pick(robot, ranked, budget, pilot) if tries < MAX_TRIES else None
        chosen = safe if pick is None else ChainRung.parse(pick.rung)
        solver = rung_solver(robot, chosen.name, method, shape, options)
        trial = pick is not None and chosen != safe
        start = first if chosen == pilot else None
        steps, err = _solve_estimated(
            robot,
            solver,
            params,
            chosen,
            shape,
            continuation,
            start,
            first,
            tol if trial else None,
            restart,
        )
        if not trial or SAFETY * err <= tol:
            break
        # the loads along the scene made it worse than at the first step: ask for less
        budget = min(budget, pick.error_m * tol / err) * 0.999
    dip, notes = _dipole_check(scene, steps, chosen.name)
    return steps, ModelChoice(chosen.name, requested, tol, err, dip, notes, ranked)
