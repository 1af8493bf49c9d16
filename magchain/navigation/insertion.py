"""Quasi-static insertion through a lumen, on a passive tube, steered step by step.

The robot (on its tube, :mod:`magchain.models.tube`) is pushed into the lumen's entrance: the
tube's proximal clamp sits on the entrance axis, ``inserted − L_robot − L_tube`` past the
entrance point, so that ``inserted`` is the arc length of robot (then tube) past the entrance.
Every sphere, rod node and tube node stays inside the lumen (:mod:`magchain.lumen.walls`; the
part of the tube behind the entrance lies in the straight guide behind it). Each inserted
length is solved from the previous shape by continuation (:mod:`magchain.solve.continuation`,
the snap flags and stability test of ``magchain solve``), with the wall pieces re-assigned
after each solve (:class:`magchain.lumen.contact.LumenStepper`).

The insertion force
-------------------
The force the hand must apply at the entrance to hold an insertion is F = dE*/ds, the
derivative of the minimum energy with respect to the inserted length. By the envelope theorem
it is the partial derivative of the Lagrangian L = f + λᵀg with respect to the parameter that
fixes s, at the solution: here the clamp position, F = ∂L/∂p_clamp · u_entrance. It needs no
extra solve. It is positive while the walls (or the field) resist the insertion and climbs
steeply at a jam; a step is ``stuck`` when over the last :data:`STUCK_DIAMETERS` robot
diameters of insertion the tip advanced (along the branch it is in) less than
:data:`STUCK_ADVANCE` of that length while the force rose to its highest, and the insertion
stops there.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..models.base import PARAM_SLICES, SymbolicModel, pack_params
from ..models.factory import build_model
from ..models.tube import mount_on_tube
from ..results import Equilibrium
from ..scene import Base, Environment, Magnet, UniformField
from ..solve.continuation import ContinuationOptions
from ..solve.forward import SolverOptions
from ..solve.methods import DEFAULT_METHOD, make_method
from .settings import DEFAULT_STEER_STRENGTH, NavigationScene
from .steering import PathPolicy, branch_path, magnet_pose_for_field

__all__ = [
    "STUCK_ADVANCE",
    "STUCK_DIAMETERS",
    "STUCK_FORCE",
    "InsertionRun",
    "InsertionStep",
    "insert",
    "robot_length",
]

STUCK_DIAMETERS = 2.0
"""Insertion length over which a jam is judged, in robot diameters (longer than the stick-slip
of a chain rounding a corner: its tip may rest against a wall while one sphere's length of
chain slides up behind it, then pops round)."""
STUCK_ADVANCE = 0.2
"""Largest tip advance, as a fraction of the inserted length over the window, of a jam."""
STUCK_FORCE = 1e-3
"""Least insertion force of a jam, N (a force that rises from zero by rounding is none)."""
INSERTION_CONTINUATION = ContinuationOptions(max_depth=4)
"""Continuation of one insertion step: a step is short (0.5 mm), so legs of 1/16 of it resolve
a smooth branch, and a snap is found after at most 16 subdivisions instead of the 64 of
``magchain solve``'s load steps."""
TUBE_MARGIN = 2
"""Tube segments modelled beyond the longest insertion (the clamp stays behind the entrance)."""


def robot_length(robot: Any) -> float:
    """Arc length from the robot's base node to its tip when straight, m."""
    return float(robot.length)


def robot_diameter(robot: Any) -> float:
    """The robot's diameter, m (sphere or rod)."""
    d = getattr(robot, "sphere_diameter", None)  # a ball chain's spheres, else a rod's diameter
    return float(d if d is not None else robot.outer_diameter)


@dataclass(frozen=True)
class InsertionStep:
    """One solved inserted length.

    Attributes
    ----------
    inserted : float
        Arc length of robot (then tube) past the entrance, m.
    equilibrium : Equilibrium
        The solved shape of the whole model (robot rows first, then the tube's).
    env : Environment
        The loads applied.
    insertion_force : float
        dE*/ds, N.
    tip_branch : str or None
        The branch holding the tip.
    tip_arc : float
        The tip's arc length along that branch from its first point, m.
    clearance : float
        Smallest distance from a node's surface to the wall, m (negative: penetration).
    energy : dict of str to float
        The equilibrium's energy terms, J, with the tube's bending (``tube``) apart from the
        robot's ``skin``.
    stuck : bool
        This step is judged a jam.
    """

    inserted: float
    equilibrium: Equilibrium
    env: Environment
    insertion_force: float
    tip_branch: str | None
    tip_arc: float
    clearance: float
    energy: dict[str, float] = field(default_factory=dict)
    stuck: bool = False


@dataclass(frozen=True)
class InsertionRun:
    """A whole insertion: its steps and its verdict.

    Attributes
    ----------
    scene : NavigationScene
    steps : tuple of InsertionStep
    status : str
        ``entered``, ``missed``, ``stuck`` or ``failed`` (CONTRACT: see the module doc).
    n_robot : int
        Rows of each equilibrium's positions that are the robot's.
    tube_rows : slice
        Rows that are the tube's nodes, clamp first (empty without a tube).
    solve_time_s : float
        Wall time of the whole insertion, s.
    build_time_s : float
        Wall time spent building the model and its solver, s.
    tube_length : float
        Length of the modelled tube, m (0 without a tube).
    """

    scene: NavigationScene
    steps: tuple[InsertionStep, ...]
    status: str
    n_robot: int
    tube_rows: slice
    solve_time_s: float
    build_time_s: float = 0.0
    tube_length: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Built:
    model: SymbolicModel
    solver: Any
    walls: Any
    n_robot: int
    tube_rows: slice
    tube_length: float
    dlag_dp: ca.Function
    tube_energy: ca.Function | None


MAX_TUBE_SEGMENTS = 300
"""Most tube segments in the lumen: each adds three unknowns to every dense factorization."""


def _build(nav: NavigationScene, method: str, options: SolverOptions | None) -> _Built:
    from ..lumen.walls import node_radii, with_walls

    scene = nav.scene
    robot = scene.robot
    lumen = scene.lumen
    rung = scene.model.fidelity if scene.model.fidelity not in ("auto",) else "full"
    base_model = build_model(robot, rung)
    n_robot = int(base_model.positions.shape[0])
    radii_robot = np.asarray(node_radii(robot, base_model), dtype=float)
    l_rob = robot_length(robot)
    if nav.tube is None:
        seg0 = float(lumen.branch(lumen.entrance).lengths[0])
        if nav.insertion.stop - l_rob > seg0:
            raise InputError(
                "insertion.stop",
                f"without a [tube] the robot's base is pushed straight along the entrance's first "
                f"segment ({seg0:.4g} m); stop may be at most {l_rob + seg0:.4g} m",
            )
        model = base_model
        radii = radii_robot
        nodes = list(range(1, n_robot))
        tube_rows = slice(n_robot, n_robot)
        tube_length = 0.0
    else:
        h = nav.tube.segment_length or base_model.length_scale
        inside = max(nav.insertion.stop - l_rob, 0.0)
        n_seg = math.ceil(inside / h - 1e-9) + TUBE_MARGIN
        if n_seg > MAX_TUBE_SEGMENTS:
            raise InputError(
                "insertion.stop",
                f"puts {inside:.4g} m of tube into the lumen: {n_seg} tube segments of "
                f"{h:.4g} m, more than the {MAX_TUBE_SEGMENTS} a solve handles in reasonable "
                "time (insert less, or set a longer tube.segment_length)",
            )
        lengths = np.full(n_seg, h)
        model = mount_on_tube(base_model, lengths, nav.tube.bending_stiffness, nav.tube.radius)
        radii = np.concatenate([radii_robot, np.full(n_seg + 1, nav.tube.radius)])
        # the robot's base node is the tube's end: constrained once, with the robot's radius;
        # the clamp is fixed by the parameters
        nodes = list(range(n_robot)) + list(range(n_robot + 1, n_robot + n_seg))
        tube_rows = slice(n_robot, n_robot + n_seg + 1)
        tube_length = float(lengths.sum())
    walled = with_walls(model, lumen, radii=radii, nodes=nodes)
    if options is None:  # contacts open and close at almost every step of an insertion
        from ..lumen.scene_solve import WALL_OPTIONS

        options = SolverOptions(**WALL_OPTIONS)
    solver = make_method(method, walled, options)
    lam = ca.SX.sym("lam", walled.g.numel())
    lag = walled.objective + ca.dot(lam, walled.g)
    dlag_dp = ca.Function("dlag_dp", [walled.x, walled.p, lam], [ca.gradient(lag, walled.p)])
    tube_energy = None
    if nav.tube is not None:
        tube_energy = ca.Function("tube_energy", [walled.x, walled.p], [model.meta["tube_energy"]])
    return _Built(
        walled, solver, walled.meta["walls"], n_robot, tube_rows, tube_length, dlag_dp, tube_energy
    )


class _Loads:
    """The environment of each step: the steering policy or the scene's schedule."""

    def __init__(self, nav: NavigationScene) -> None:
        self.nav = nav
        lumen = nav.scene.lumen
        branches = {b.name: np.asarray(b.points, dtype=float) for b in lumen.branches}
        self.path = branch_path(branches, lumen.entrance, nav.steer.target)
        first = nav.scene.steps[0]
        strength = nav.steer.strength
        if strength is None:
            strength = first.field.strength if first.field is not None else DEFAULT_STEER_STRENGTH
        self.policy = PathPolicy(self.path, branches, strength, nav.steer.lead, nav.steer.turn)
        side = nav.steer.magnet_side
        if side is None:
            side = (
                tuple(-np.asarray(lumen.normal, dtype=float))
                if lumen.cross_section == "rectangle"
                else (0.0, 0.0, -1.0)
            )
        self.side = np.asarray(side, dtype=float)

    def at(self, inserted: float, tip: NDArray[np.float64], tip_branch: str | None) -> Environment:
        nav = self.nav
        if nav.steer.policy == "fixed":
            return nav.loads_at(inserted)
        cmd = self.policy.command(tip, tip_branch)
        env = nav.scene.steps[0]
        if nav.source == "field":
            return replace(env, field=UniformField(cmd.strength, tuple(cmd.direction)))
        magnet: Magnet = env.magnet
        pos, direction = magnet_pose_for_field(
            tip, cmd.strength * cmd.direction, magnet.moment, self.side
        )
        return replace(env, magnet=magnet.moved(tuple(pos), tuple(direction)))


def _clamp(nav: NavigationScene, inserted: float, l_rob: float, l_tube: float) -> Base:
    lumen = nav.scene.lumen
    e = np.asarray(lumen.entrance_point, dtype=float)
    u = np.asarray(lumen.entrance_direction, dtype=float)
    return Base(tuple(e + (inserted - l_rob - l_tube) * u), tuple(u))


IMPERFECTION = 0.02
"""Size of the perturbation (model lengths) with which a failed step is retried."""


def _imperfect(
    stepper: Any, p18: NDArray[np.float64], prev: Equilibrium, failed: Equilibrium, k: int
) -> Equilibrium:
    """Retry a failed step from the previous shape perturbed by :data:`IMPERFECTION` (seeded
    by the step index): a robot pushed straight against an end or a corner has no lateral
    motion to start from, as a perfect column has no way to buckle. A success is flagged as a
    snap (the robot left the branch it was on)."""
    rng = np.random.default_rng(k)
    x0 = np.asarray(prev.x, dtype=float) + IMPERFECTION * rng.standard_normal(prev.x.shape)
    eq = stepper.first(p18, x0=x0)
    if not eq.success:
        return failed
    return replace(eq, snap=True, substeps=failed.substeps + eq.substeps)


def _clearance(lumen: Any, points: NDArray[np.float64], radii: NDArray[np.float64]) -> NDArray:
    """Distance from each node's surface to the wall, m (``Lumen.clearance`` at its radius)."""
    out = np.empty(len(points))
    for r in np.unique(radii):
        sel = radii == r
        out[sel] = np.atleast_1d(lumen.clearance(points[sel], float(r)))
    return out


def _entered(nav: NavigationScene, step: InsertionStep) -> bool:
    """The tip is in the target branch, ``depth`` (default one robot diameter) past its start."""
    depth = nav.steer.depth or robot_diameter(nav.scene.robot)
    return step.tip_branch == nav.steer.target and step.tip_arc >= depth


def _stuck(steps: list[InsertionStep], window: float) -> bool:
    """Whether the insertion has jammed: over the last ``window`` m of insertion the tip
    advanced (along the branch it is in) less than :data:`STUCK_ADVANCE` of it, while the
    force rose to its highest over the window, above :data:`STUCK_FORCE`."""
    if len(steps) < 2 or steps[-1].inserted - steps[0].inserted < window - 1e-12:
        return False
    k = len(steps) - 1
    while k > 0 and steps[-1].inserted - steps[k].inserted < window - 1e-12:
        k -= 1
    win = steps[k:]
    ds = win[-1].inserted - win[0].inserted
    advance = 0.0
    for a, b in itertools.pairwise(win):  # along the branch, else the distance moved
        if a.tip_branch == b.tip_branch:
            advance += max(b.tip_arc - a.tip_arc, 0.0)
        else:
            advance += float(np.linalg.norm(b.equilibrium.tip - a.equilibrium.tip))
    forces = np.array([s.insertion_force for s in win])
    rising = forces[-1] > STUCK_FORCE and forces[-1] > forces[0] and forces[-1] >= forces.max()
    return bool(rising) and advance < STUCK_ADVANCE * ds


def insert(
    nav: NavigationScene,
    method: str = DEFAULT_METHOD,
    options: SolverOptions | None = None,
    continuation: ContinuationOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> InsertionRun:
    """Insert the robot step by step (module doc).

    Parameters
    ----------
    nav : NavigationScene
    method : str
        Forward method (:mod:`magchain.solve.methods`).
    options, continuation :
        Solver and continuation options.
    progress : callable or None
        ``progress(done, total)`` after each step.
    """
    from ..lumen.contact import LumenStepper

    t0 = time.perf_counter()
    built = _build(nav, method, options)
    build_time = time.perf_counter() - t0
    stepper = LumenStepper(built.solver, built.walls, continuation or INSERTION_CONTINUATION)
    loads = _Loads(nav)
    lumen = nav.scene.lumen
    robot = nav.scene.robot
    l_rob = robot_length(robot)
    u = np.asarray(lumen.entrance_direction, dtype=float)
    e = np.asarray(lumen.entrance_point, dtype=float)
    lengths = nav.insertion.lengths
    e0 = built.model.energy_scale
    clamp_sl = PARAM_SLICES["base_pos"]
    radii = np.asarray(built.walls.radii, dtype=float)
    nodes = list(built.walls.nodes)

    steps: list[InsertionStep] = []
    status = "missed"
    tip = e + (lengths[0]) * u
    tip_branch: str | None = lumen.entrance
    p_prev: NDArray[np.float64] | None = None
    eq_prev: Equilibrium | None = None
    for k, s in enumerate(lengths):
        env = loads.at(s, tip, tip_branch)
        p18 = pack_params(_clamp(nav, s, l_rob, built.tube_length), env)
        if eq_prev is None:
            eq = stepper.first(p18)
        else:
            eq = stepper.step(p_prev, eq_prev, p18)
            if not eq.success:  # e.g. a straight robot pushed on end: buckle it
                eq = _imperfect(stepper, p18, eq_prev, eq, k)
        p_full = built.walls.full(p18, stepper.assignment)
        grad = np.asarray(built.dlag_dp(eq.x, p_full, eq.lam_g)).ravel()
        force = float(e0 * grad[clamp_sl] @ u) if eq.success else float("nan")
        tip = np.asarray(eq.tip, dtype=float)
        loc = lumen.locate(tip)
        tip_branch = loc.branch
        pos = np.asarray(eq.positions, dtype=float)
        clear = _clearance(lumen, pos[nodes], radii)
        energy = dict(eq.energy)
        if built.tube_energy is not None:
            tube_e = e0 * float(built.tube_energy(eq.x, p_full))
            energy["skin"] -= tube_e
            energy["tube"] = tube_e
        step = InsertionStep(
            s, eq, env, force, tip_branch, float(loc.s), float(np.min(clear)), energy
        )
        steps.append(step)
        if progress is not None:
            progress(k + 1, len(lengths))
        if not eq.success:
            status = "failed"
            break
        if _stuck(steps, STUCK_DIAMETERS * robot_diameter(robot)):
            steps[-1] = replace(step, stuck=True)
            status = "stuck"
            break
        if nav.insertion.stop_when_entered and _entered(nav, step):
            break
        p_prev, eq_prev = p18, eq
    if status not in ("failed", "stuck"):
        status = "entered" if _entered(nav, steps[-1]) else "missed"
    return InsertionRun(
        nav,
        tuple(steps),
        status,
        built.n_robot,
        built.tube_rows,
        time.perf_counter() - t0,
        build_time,
        built.tube_length,
    )
