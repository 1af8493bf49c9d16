"""The paper's workspace (Sec. III, Fig. "boundary"): boundaries A, B, C, area, volume, turning.

The robot is clamped at the origin along +x; a uniform field of fixed strength turns in the x-y
plane from +x (ψ = 0) through +y to −x (ψ = 180°). For a robot of full length L:

- **A**: the straight robot as its length grows from 0 to L, the segment from the base to (L, 0);
- **B**: the tip as the field turns from 0 to 180° at full length, by continuation in angle (each
  shape from the previous one), so that the robot stays on the branch it started on;
- **C**: the tip with the field at 180° as the length shrinks from L back to 0. The straight robot
  in an anti-parallel field is a saddle, so every length reaches 180° by continuation from 0° too.

A → B → C is a closed curve in the x-y plane (the tips stay in it by symmetry): its area (shoelace
formula), the volume of the solid it sweeps about the robot axis (Pappus: 2π times the first
moment of the area about the axis) and the smallest turning radius are the design's workspace
figures. The upper bound is a rigid link of length L on a revolute joint at the base, πL²/2
(628.3 mm² for L = 20 mm).

Each (design, length) is one independent task, :func:`sweep`, run through any
:class:`concurrent.futures.Executor` (:mod:`magchain.executor`); results do not depend on the
executor or on the order the tasks finish in.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .designs.registry import DESIGNS, design_of
from .errors import InputError
from .executor import SerialExecutor
from .models.base import pack_params
from .models.factory import build_model
from .models.rods import joint_cells
from .physics.bending import bend_angle
from .scene import Base, Environment, Scene, UniformField
from .scene_io import parse_scene, read_toml
from .scenes.solvers import length_solver_for
from .solve.continuation import ContinuationOptions, solve_path
from .tables import check_keys
from .validate import RANGES, count, in_range, positive, string

__all__ = [
    "DesignWorkspace",
    "StudyResult",
    "SweepResult",
    "WorkspaceSettings",
    "WorkspaceStudy",
    "boundary_polygon",
    "design_study",
    "load_workspace",
    "polygon_area",
    "polygon_first_moment",
    "polygon_is_simple",
    "revolute_bound",
    "revolution_volume",
    "revolution_volume_sliced",
    "robot_at_length",
    "run_workspace",
    "study_from_scene",
    "summary_table",
    "sweep",
    "turning_radii",
    "workspace_json",
    "workspace_tasks",
]


# -- settings -------------------------------------------------------------------------------
@dataclass(frozen=True)
class WorkspaceSettings:
    """How the workspace is sampled.

    Attributes
    ----------
    field_strength : float
        |B| of the uniform field in T (> 0).
    lengths : tuple of float
        Robot lengths in m, increasing; the last is the full length L (boundary B), all of them
        give boundary C.
    angle_step_deg : float
        Step of the field angle in degrees at full length (boundary B), in (0, 90]; the field
        turns from 0 to 180°.
    c_angle_step_deg : float
        Step of the field angle for the shorter lengths, which only need the shape at 180° (a
        point of C) on the branch reached from 0°, in (0, 90].
    """

    field_strength: float
    lengths: tuple[float, ...]
    angle_step_deg: float = 2.5
    c_angle_step_deg: float = 15.0

    def __post_init__(self) -> None:
        strength = positive("field_strength", self.field_strength)
        object.__setattr__(
            self, "field_strength", in_range("field_strength", strength, "flux_density")
        )
        for key in ("angle_step_deg", "c_angle_step_deg"):
            object.__setattr__(self, key, in_range(key, getattr(self, key), "angle_step"))
        if isinstance(self.lengths, str | bytes) or not isinstance(self.lengths, Iterable):
            raise InputError(
                "lengths", f"must be a list of lengths; instead received {self.lengths!r}"
            )
        lengths = tuple(in_range(f"lengths[{i}]", v, "size") for i, v in enumerate(self.lengths))
        if not lengths:
            raise InputError("lengths", "must hold at least one length")
        count("lengths", len(lengths), "lengths")
        if any(b <= a for a, b in itertools.pairwise(lengths)):
            raise InputError("lengths", "must increase strictly")
        object.__setattr__(self, "lengths", lengths)

    def angles_deg(self, length: float) -> NDArray[np.float64]:
        """Field angles in degrees of the sweep at ``length`` m: 0, step, ..., 180 (180 always
        included; the B step at full length, the C step below)."""
        step = self.angle_step_deg if length >= self.full_length else self.c_angle_step_deg
        n = math.ceil(180.0 / step - 1e-9)
        return np.linspace(0.0, 180.0, n + 1)

    @property
    def full_length(self) -> float:
        """L, the longest length, in m."""
        return self.lengths[-1]


@dataclass(frozen=True)
class WorkspaceStudy:
    """Designs to compare under one set of :class:`WorkspaceSettings`.

    Attributes
    ----------
    name, description : str
    settings : WorkspaceSettings
    designs : tuple of (key, robot, label, rung)
        ``key`` names the design in the results; ``robot`` is a template whose length
        :func:`robot_at_length` replaces; ``rung`` is its model rung.
    """

    name: str
    description: str
    settings: WorkspaceSettings
    designs: tuple[tuple[str, Any, str, str], ...]


def robot_at_length(robot: Any, length: float) -> Any:
    """The design ``robot`` at straight base-to-tip length ``length`` m (None: rigid).

    A ball chain gets the sphere count n whose reach (n − 1/2)·d from the clamped sphere's centre
    is nearest ``length``; a tip-magnet rod's ``length`` includes its magnet.
    """
    design = DESIGNS.get(robot.design)
    if design is None:
        raise InputError("design", f"no workspace for design {robot.design!r}")
    return design.at_length(robot, length)


def _reach(robot: Any, length: float) -> float:
    return length if robot is None else float(robot.length)


# -- one task: a sweep in angle at one length -------------------------------------------------
@dataclass(frozen=True)
class SweepResult:
    """The field turning from 0 to 180° for one design at one length.

    Attributes
    ----------
    key : str
        The design's key in the study.
    length : float
        Requested length in m.
    reach : float
        Straight base-to-tip length of the robot actually solved, in m.
    angles_deg : ndarray, shape (k,)
    tips : ndarray, shape (k, 2)
        Tip (x, y) in m at each angle.
    shapes : ndarray, shape (k, n, 2)
        Node or sphere centres (x, y) in m at each angle.
    out_of_plane : float
        Largest |z| of any node in m (0 by symmetry, up to the solver's tolerance).
    min_radius : ndarray, shape (k,)
        Smallest turning radius of the centerline at each angle in m (:func:`turning_radii`).
    success, stable, snap : ndarray of bool, shape (k,)
        Per angle: converged; passed the second-order test; continuation flagged a jump.
    solves : int
        Forward solves used (continuation substeps included).
    time_s, build_time_s : float
        Wall time of the task and of building its solver in it (0 when an earlier task of
        the process built it: a rod's model serves every length), in s.
    model : str
        The model rung solved ("rigid" for a robot without a flexible part).
    """

    key: str
    length: float
    reach: float
    angles_deg: NDArray[np.float64]
    tips: NDArray[np.float64]
    shapes: NDArray[np.float64]
    out_of_plane: float
    min_radius: NDArray[np.float64]
    success: NDArray[np.bool_]
    stable: NDArray[np.bool_]
    snap: NDArray[np.bool_]
    solves: int
    time_s: float
    build_time_s: float
    model: str


def turning_radii(
    positions: NDArray[np.float64], base_direction: NDArray[np.float64], cells: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Radius of the arc at each joint of a discretized robot, ρⱼ = (cⱼ/2)·cot(θⱼ/2), in m.

    The paper's eq. (rho) with cⱼ = d for a ball chain; for a rod, cⱼ is the length of rod a
    joint stands for (a model's ``meta["joint_cells"]``). Straight joints have ρ = inf.

    Parameters
    ----------
    positions : ndarray, shape (n, 3) or (n, 2)
        Node or sphere centres in m, base first.
    base_direction : ndarray, shape like one position
        Clamped direction at the base (the first joint bends against it).
    cells : ndarray, shape (j,)
        Length in m each joint stands for, in order from the base (j <= n − 1 joints).
    """
    pts = np.asarray(positions, dtype=float)
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    u0 = np.zeros(3)
    u0[: len(base_direction)] = base_direction
    links = np.vstack([u0, np.diff(pts, axis=0)])
    cells = np.asarray(cells, dtype=float)
    theta = bend_angle(links[: len(cells)], links[1 : len(cells) + 1])
    with np.errstate(divide="ignore"):
        return np.where(theta > 1e-12, 0.5 * cells / np.tan(0.5 * theta), np.inf)


def _params(strength: float, angle_deg: float) -> NDArray[np.float64]:
    a = math.radians(angle_deg)
    env = Environment(field=UniformField(strength, (math.cos(a), math.sin(a), 0.0)))
    return pack_params(Base(), env)


def sweep(
    key: str, robot: Any, length: float, settings: WorkspaceSettings, rung: str = "full"
) -> SweepResult:
    """Turn the field from 0 to 180° with ``robot`` (None: rigid) at ``length`` m.

    A rod's model takes its length as a parameter, built once per process for every length
    (:func:`magchain.scenes.solvers.length_solver_for`). Every angle is solved from the
    previous shape (:func:`magchain.solve.continuation.solve_path`)
    with a jump tolerance of 1.5 times the tip's move if the whole robot turned rigidly by one
    step: a leg landing farther than that from its tangent prediction is subdivided, and a jump
    that survives subdivision is flagged as a snap.
    """
    t0 = time.perf_counter()
    angles = settings.angles_deg(length)
    k = angles.size
    reach = _reach(robot, length)
    if robot is None:
        tips = np.tile([reach, 0.0], (k, 1))
        shapes = np.tile(np.array([[0.0, 0.0], [reach, 0.0]]), (k, 1, 1))
        ones = np.ones(k, dtype=bool)
        return SweepResult(
            key, length, reach, angles, tips, shapes, 0.0, np.full(k, np.inf), ones, ones,
            ~ones, 0, time.perf_counter() - t0, 0.0, "rigid",
        )  # fmt: skip
    t_build = time.perf_counter()
    solver, extra = length_solver_for(robot, rung, settings.full_length)
    t_build = time.perf_counter() - t_build
    params = [np.concatenate([_params(settings.field_strength, a), extra]) for a in angles]
    step = math.radians(float(angles[1] - angles[0]))
    jump = max(0.25, 1.5 * reach * step / solver.model.length_scale)
    # the study needs the stability verdicts, not the eigenvalues
    eqs = solve_path(solver, params, ContinuationOptions(jump_tol=jump, eigenvalue=False))
    cells = joint_cells(solver.model, params[0])
    pos = np.stack([eq.positions for eq in eqs])
    radii = np.array([np.min(turning_radii(p, np.array([1.0, 0.0, 0.0]), cells)) for p in pos])
    return SweepResult(
        key=key,
        length=length,
        reach=reach,
        angles_deg=angles,
        tips=np.array([eq.tip[:2] for eq in eqs]),
        shapes=pos[:, :, :2].copy(),
        out_of_plane=float(np.max(np.abs(pos[:, :, 2]))),
        min_radius=radii,
        success=np.array([eq.success for eq in eqs]),
        stable=np.array([eq.stable for eq in eqs]),
        snap=np.array([eq.snap for eq in eqs]),
        solves=int(sum(eq.substeps for eq in eqs)),
        time_s=time.perf_counter() - t0,
        build_time_s=t_build,
        model=solver.model.rung,
    )


# -- geometry -------------------------------------------------------------------------------
def _closed(xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
        raise InputError("polygon", f"must have shape (n >= 3, 2); instead received {p.shape}")
    if np.allclose(p[0], p[-1]):
        p = p[:-1]
    return p, np.roll(p, -1, axis=0)


def polygon_area(xy: NDArray[np.float64]) -> float:
    """Area of a simple polygon (vertices in order, either orientation), shoelace formula.

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
        Vertices in any length unit; closing the polygon (repeating the first) is optional.

    Returns
    -------
    float
        Area in that unit squared (>= 0).
    """
    p, q = _closed(xy)
    return abs(0.5 * float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1])))


def polygon_first_moment(xy: NDArray[np.float64]) -> float:
    """First moment of a simple polygon's area about the x axis, ∫∫ y dA (sign: + above).

    Green's theorem on each edge: Σ (xᵢyᵢ₊₁ − xᵢ₊₁yᵢ)(yᵢ + yᵢ₊₁)/6, made independent of the
    orientation. Units: those of ``xy`` cubed.
    """
    p, q = _closed(xy)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    signed_area = 0.5 * float(np.sum(cross))
    moment = float(np.sum(cross * (p[:, 1] + q[:, 1]))) / 6.0
    return moment if signed_area >= 0.0 else -moment


def revolution_volume(xy: NDArray[np.float64]) -> float:
    """Volume swept by a simple polygon turning a full circle about the x axis.

    Pappus: V = 2π ∫∫ y dA for a region on one side of the axis (y >= 0 up to rounding). A
    region that crosses the axis sweeps the union of its two halves' solids; that case is left
    to :func:`revolution_volume_sliced`.
    """
    p, _ = _closed(xy)
    scale = max(float(np.max(np.abs(p))), 1e-300)
    if np.min(p[:, 1]) < -1e-9 * scale:
        return revolution_volume_sliced(xy)
    return 2.0 * math.pi * polygon_first_moment(xy)


def revolution_volume_sliced(xy: NDArray[np.float64], slices: int = 20000) -> float:
    """:func:`revolution_volume` by slicing along x, valid on both sides of the axis.

    Each slice x = const cuts the polygon into intervals of y; their images under |y| are
    merged and turned into annuli π(r₂² − r₁²). Midpoint rule in x with ``slices`` slices
    (an independent check of the Pappus formula, and the general case).
    """
    p, q = _closed(xy)
    x0, x1 = float(np.min(p[:, 0])), float(np.max(p[:, 0]))
    if x1 <= x0:
        return 0.0
    h = (x1 - x0) / slices
    xs = x0 + h * (np.arange(slices) + 0.5)
    total = 0.0
    for x in xs:
        lo, hi = np.minimum(p[:, 0], q[:, 0]), np.maximum(p[:, 0], q[:, 0])
        hit = (lo <= x) & (x < hi)
        t = (x - p[hit, 0]) / (q[hit, 0] - p[hit, 0])
        ys = np.sort(p[hit, 1] + t * (q[hit, 1] - p[hit, 1]))
        spans = []
        for a, b in zip(ys[0::2], ys[1::2], strict=False):
            if a >= 0.0 or b <= 0.0:
                spans.append((min(abs(a), abs(b)), max(abs(a), abs(b))))
            else:  # crosses the axis: covers radii 0 .. max
                spans.append((0.0, max(-a, b)))
        spans.sort()
        area, cur_lo, cur_hi = 0.0, None, None
        for a, b in spans:
            if cur_hi is None or a > cur_hi:
                if cur_hi is not None:
                    area += cur_hi**2 - cur_lo**2
                cur_lo, cur_hi = a, b
            else:
                cur_hi = max(cur_hi, b)
        if cur_hi is not None:
            area += cur_hi**2 - cur_lo**2
        total += math.pi * area * h
    return total


def _segments_cross(a, b, c, d, eps: float) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    return min(abs(d1), abs(d2), abs(d3), abs(d4)) > eps and d1 * d2 < 0.0 and d3 * d4 < 0.0


def polygon_is_simple(xy: NDArray[np.float64]) -> bool:
    """Whether no two non-adjacent edges of the polygon cross.

    Only proper crossings count: edges that touch or run along each other within rounding
    (1e-9 of the polygon's size), as where a short robot's boundary C meets the axis, do not.
    """
    p, q = _closed(xy)
    n = len(p)
    size = float(np.max(np.ptp(p, axis=0)))
    eps = 1e-9 * size**2  # |cross product| = edge length x distance: 1e-9 of the size
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_cross(p[i], q[i], p[j], q[j], eps):
                return False
    return True


def boundary_polygon(
    b_tips: NDArray[np.float64], c_tips: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The closed boundary A → B → C from the sweeps' tips.

    Parameters
    ----------
    b_tips : ndarray, shape (k, 2)
        Tips at full length for field angles 0 → 180° (B; its first point ends A).
    c_tips : ndarray, shape (j, 2)
        Tips at 180° for lengths increasing up to the full one (C, traversed backwards).

    Returns
    -------
    polygon, a, b, c : ndarray, shape (m, 2)
        The closed polygon (first point = last point = the base) and its three parts: A from
        the base to B's first point, B, and C from B's last point back to the base.
    """
    b = np.asarray(b_tips, dtype=float)
    c_in = np.asarray(c_tips, dtype=float)
    origin = np.zeros((1, 2))
    a = np.vstack([origin, b[:1]])
    c = np.vstack([b[-1:], c_in[:-1][::-1], origin])
    polygon = np.vstack([origin, b, c[1:]])
    return polygon, a, b, c


def revolute_bound(length: float) -> float:
    """πL²/2 in m²: the half disc a rigid link of length ``length`` m sweeps on a base joint."""
    return 0.5 * math.pi * length**2


# -- the study ------------------------------------------------------------------------------
@dataclass(frozen=True)
class DesignWorkspace:
    """One design's workspace.

    Attributes
    ----------
    key, design, label : str
    reach : float
        Straight length of the full-length robot in m (a ball chain's is the nearest (n − ½)d).
    polygon, a, b, c : ndarray, shape (m, 2)
        Closed boundary and its parts in m (:func:`boundary_polygon`).
    area : float
        In m².
    volume : float
        Volume of revolution about the robot axis in m³.
    min_turning_radius : float
        Smallest joint arc radius (:func:`turning_radii`) of the shapes along C, the field at
        180° and every length, in m: the tightest turn the design makes.
    min_turning_radius_length : float
        The length in m where it occurs.
    full_length_turning_radius : float
        Smallest joint arc radius of the full-length shapes along B (every field angle), in m.
    u_turn_radius : float
        Half the lateral offset of the full-length tip at 180° in m: the radius of the U-turn.
    simple : bool
        The boundary does not cross itself (else the area counts overlaps with a sign).
    sweeps : tuple of SweepResult
        By increasing length (the last is boundary B).
    """

    key: str
    design: str
    label: str
    reach: float
    polygon: NDArray[np.float64]
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    area: float
    volume: float
    min_turning_radius: float
    min_turning_radius_length: float
    full_length_turning_radius: float
    u_turn_radius: float
    simple: bool
    sweeps: tuple[SweepResult, ...]

    @property
    def converged(self) -> bool:
        """Every solve of every sweep converged."""
        return all(bool(np.all(s.success)) for s in self.sweeps)

    @property
    def stable(self) -> bool:
        """Every equilibrium passed the second-order test."""
        return all(bool(np.all(s.stable)) for s in self.sweeps)

    @property
    def snaps(self) -> int:
        """Angle steps flagged as a jump off the branch, over all sweeps."""
        return int(sum(int(np.sum(s.snap)) for s in self.sweeps))


@dataclass(frozen=True)
class StudyResult:
    """A whole study's workspaces, in the study's design order."""

    study: WorkspaceStudy
    designs: tuple[DesignWorkspace, ...]
    time_s: float
    executor: str = "serial"
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """Every solve converged to a stable equilibrium."""
        return all(d.converged and d.stable for d in self.designs)


def _design_workspace(key, design, label, sweeps: list[SweepResult]) -> DesignWorkspace:
    sweeps = sorted(sweeps, key=lambda s: s.length)
    full = sweeps[-1]
    polygon, a, b, c = boundary_polygon(full.tips, np.array([s.tips[-1] for s in sweeps]))
    radii = np.array([s.min_radius[-1] for s in sweeps])
    i = int(np.argmin(radii))
    return DesignWorkspace(
        key=key,
        design=design,
        label=label,
        reach=full.reach,
        polygon=polygon,
        a=a,
        b=b,
        c=c,
        area=polygon_area(polygon),
        volume=revolution_volume(polygon),
        min_turning_radius=float(radii[i]),
        min_turning_radius_length=sweeps[i].length,
        full_length_turning_radius=float(np.min(full.min_radius)),
        u_turn_radius=0.5 * abs(float(full.tips[-1, 1])),
        simple=polygon_is_simple(polygon),
        sweeps=tuple(sweeps),
    )


def workspace_tasks(study: WorkspaceStudy) -> list[tuple[str, Any, float, str]]:
    """The :func:`sweep` tasks of a study, ``(key, robot or None, length, rung)``, costliest
    first (long ball chains) so that parallel workers finish together."""
    tasks = []
    for key, template, _label, rung in study.designs:
        seen = set()
        for length in study.settings.lengths:
            robot = robot_at_length(template, length)
            if robot is not None and robot in seen:
                continue  # a ball chain rounds two lengths to one sphere count
            seen.add(robot)
            tasks.append((key, robot, length, rung))

    def cost(task: tuple[str, Any, float, str]) -> float:
        robot, length = task[1], task[2]
        n = getattr(robot, "spheres", 0)  # rods and rigid robots (None) count 0
        return -(4.0 * n * n + 10.0 * length / study.settings.full_length)

    return sorted(tasks, key=cost)


def run_workspace(
    study: WorkspaceStudy,
    executor: Executor | None = None,
    on_done: Callable[[SweepResult], None] | None = None,
) -> StudyResult:
    """Every design's workspace: one :func:`sweep` task per design and length.

    Parameters
    ----------
    study : WorkspaceStudy
    executor : concurrent.futures.Executor or None
        Where the tasks run (:func:`magchain.executor.make_executor`); None: in this process.
    on_done : callable or None
        Called with each finished task's result (progress reporting), in completion order.
    """
    t0 = time.perf_counter()
    settings = study.settings
    executor = executor or SerialExecutor()
    tasks = workspace_tasks(study)
    futures = {
        executor.submit(sweep, key, robot, length, settings, rung): key
        for key, robot, length, rung in tasks
    }
    done: dict[str, list[SweepResult]] = {key: [] for key, *_ in study.designs}
    for fut in as_completed(futures):
        res = fut.result()
        done[res.key].append(res)
        if on_done is not None:
            on_done(res)
    designs = tuple(
        _design_workspace(key, template.design, label, done[key])
        for key, template, label, _rung in study.designs
    )
    return StudyResult(study, designs, time.perf_counter() - t0)


# -- JSON -----------------------------------------------------------------------------------
def _mm(a: NDArray[np.float64]) -> list:
    return np.round(1e3 * np.asarray(a, dtype=float), 9).tolist()


def workspace_json(result: StudyResult) -> dict[str, Any]:
    """The JSON object of ``magchain workspace`` (docs/json.md: its keys first, then extensions)."""
    s = result.study.settings
    bound = revolute_bound(s.full_length)
    designs = {}
    for d in result.designs:
        designs[d.key] = {
            "area_mm2": 1e6 * d.area,
            "volume_mm3": 1e9 * d.volume,
            "boundary_mm": _mm(d.polygon),
            "design": d.design,
            "label": d.label,
            "model": d.sweeps[-1].model,
            "reach_mm": 1e3 * d.reach,
            "area_fraction": d.area / bound,
            "min_turning_radius_mm": 1e3 * d.min_turning_radius,
            "min_turning_radius_length_mm": 1e3 * d.min_turning_radius_length,
            "full_length_turning_radius_mm": 1e3 * d.full_length_turning_radius,
            "u_turn_radius_mm": 1e3 * d.u_turn_radius,
            "boundary_simple": d.simple,
            "A_mm": _mm(d.a),
            "B_mm": _mm(d.b),
            "C_mm": _mm(d.c),
            "B_angles_deg": d.sweeps[-1].angles_deg.tolist(),
            "C_lengths_mm": [1e3 * sw.length for sw in d.sweeps],
            "C_reaches_mm": [1e3 * sw.reach for sw in d.sweeps],
            "converged": d.converged,
            "stable": d.stable,
            "snaps": d.snaps,
            "out_of_plane_mm": 1e3 * max(sw.out_of_plane for sw in d.sweeps),
            "solves": int(sum(sw.solves for sw in d.sweeps)),
            "task_time_s": float(sum(sw.time_s for sw in d.sweeps)),
        }
    ranking = sorted(designs, key=lambda k: -designs[k]["area_mm2"])
    out = {
        "designs": designs,
        "scene": result.study.name,
        "field_strength": s.field_strength,
        "angle_step_deg": s.angle_step_deg,
        "c_angle_step_deg": s.c_angle_step_deg,
        "lengths_mm": [1e3 * v for v in s.lengths],
        "revolute_bound_mm2": 1e6 * bound,
        "ranking_by_area": ranking,
        "success": result.success,
        "time_s": result.time_s,
        "executor": result.executor,
    }
    out.update(result.extra)
    return out


def summary_table(data: Mapping[str, Any]) -> str:
    """A plain-text table of the headline numbers of :func:`workspace_json`'s object."""
    bound = data["revolute_bound_mm2"]
    rows = [
        f"{'design':<16}{'area mm2':>10}{'of bound':>10}{'volume mm3':>12}"
        f"{'r_min C mm':>12}{'r_min B mm':>12}{'U-turn mm':>11}  status"
    ]
    for key, d in data["designs"].items():
        status = "ok" if d["converged"] and d["stable"] else "NOT CONVERGED/STABLE"
        if d["snaps"]:
            status += f", {d['snaps']} snap(s)"
        rows.append(
            f"{key:<16}{d['area_mm2']:>10.1f}{d['area_fraction']:>10.1%}{d['volume_mm3']:>12.0f}"
            f"{d['min_turning_radius_mm']:>12.3f}{d['full_length_turning_radius_mm']:>12.3f}"
            f"{d['u_turn_radius_mm']:>11.3f}  {status}"
        )
    rows.append(f"revolute-joint bound pi L^2/2 = {bound:.1f} mm2; {data['time_s']:.1f} s")
    return "\n".join(rows) + "\n"


# -- files ----------------------------------------------------------------------------------
_WORKSPACE_KEYS = {
    "field_strength",
    "angle_step_deg",
    "c_angle_step_deg",
    "lengths",
    "length_step",
    "max_length",
}


def _settings(t: Mapping[str, Any]) -> WorkspaceSettings:
    check_keys(t, _WORKSPACE_KEYS, "", ("field_strength",))
    if "lengths" in t:
        if "length_step" in t or "max_length" in t:
            raise InputError("lengths", "give lengths or length_step and max_length, not both")
        lengths = t["lengths"]
    else:
        for k in ("length_step", "max_length"):
            if k not in t:
                raise InputError(k, "missing (or give lengths)")
        step = in_range("length_step", t["length_step"], "size")
        top = in_range("max_length", t["max_length"], "size")
        if top / step > RANGES["lengths"].high:
            raise InputError(
                "length_step",
                f"gives {top / step:.0f} lengths up to max_length; at most "
                f"{RANGES['lengths'].high:g} are allowed",
            )
        n = round(top / step)
        if n < 1 or abs(n * step - top) > 1e-9 * top:
            raise InputError("max_length", "must be a whole multiple of length_step")
        lengths = [step * (i + 1) for i in range(n)]
    steps = {k: t[k] for k in ("angle_step_deg", "c_angle_step_deg") if k in t}
    return WorkspaceSettings(t["field_strength"], tuple(lengths), **steps)


def _template(t: Mapping[str, Any], full_length: float) -> tuple[Any, str, str]:
    if not isinstance(t, Mapping):
        raise InputError("", f"must be a table; instead received {t!r}")
    design = t.get("design")
    if design not in DESIGNS:
        raise InputError(
            "design", f"unknown or missing design {design!r} (known: {', '.join(DESIGNS)})"
        )
    kind = DESIGNS[design]
    length_key = kind.length_key
    if length_key in t:
        raise InputError(length_key, "is set by the [workspace] lengths; remove it")
    label = string("label", t.get("label", design))
    rung = string("fidelity", t.get("fidelity", "full"))
    table = {k: v for k, v in t.items() if k not in ("label", "fidelity")}
    table[length_key] = kind.template_length(full_length)
    robot = kind.parse(table)
    rung = _checked_rung(robot, rung)
    return robot, label, rung


def _checked_rung(robot: Any, rung: str) -> str:
    """``rung`` ("auto" is "full"), after building the model once to check the name."""
    rung = "full" if rung == "auto" else rung
    try:
        build_model(robot, rung)
    except InputError as err:
        raise InputError("fidelity", err.message) from None
    return rung


def study_from_scene(scene: Scene) -> WorkspaceStudy:
    """The workspace of an ordinary scene's robot: in the strongest uniform field of its steps
    (their directions are ignored: the workspace turns the field itself), at the robot's length
    in 20 steps (a ball chain sphere by sphere), with the default angle steps.

    Raises :class:`InputError` when the scene has a magnet or gravity, or no field.
    """
    for env in scene.steps:
        for key, value in (("magnet", env.magnet), ("gravity", env.gravity)):
            if value is not None:
                raise InputError(key, "the paper's workspace has a uniform field only; remove it")
    strength = max((env.field.strength for env in scene.steps if env.field), default=0.0)
    if strength <= 0.0:
        raise InputError("field.strength", "a workspace needs a uniform field of strength > 0")
    robot = scene.robot
    settings = WorkspaceSettings(strength, design_of(robot).default_lengths(robot))
    try:
        rung = _checked_rung(robot, scene.model.fidelity)
    except InputError as err:
        raise err.within("model") from None
    return WorkspaceStudy(
        scene.name,
        scene.description,
        settings,
        ((robot.design, robot, robot.design, rung),),
    )


def design_study(
    designs: Sequence[Any],
    field_strength: float,
    lengths: Sequence[float] | None = None,
    fidelity: str = "full",
    name: str = "workspace",
) -> WorkspaceStudy:
    """The workspace study of robot designs built in code, each keyed by its design name.

    Parameters
    ----------
    designs : sequence of robot designs
        At most one of each design (their lengths are set by ``lengths``).
    field_strength : float
        |B| of the turning uniform field in T.
    lengths : sequence of float or None
        Robot lengths in m, increasing; None: the first design's length in 20 steps (a ball
        chain sphere by sphere).
    fidelity : str
        The model rung of every design (``"auto"`` is ``"full"``).
    """
    if not designs:
        raise InputError("designs", "must hold at least one robot design")
    entries = []
    for i, robot in enumerate(designs):
        key = getattr(robot, "design", None)
        if key not in DESIGNS:
            raise InputError(f"designs[{i}]", f"must be a robot design; instead received {robot!r}")
        if any(key == e[0] for e in entries):
            raise InputError(f"designs[{i}].design", f"{key!r} appears twice")
        try:
            rung = _checked_rung(robot, fidelity)
        except InputError as err:
            raise err.within(f"designs[{i}]") from None
        entries.append((key, robot, key, rung))
    first = designs[0]
    settings = WorkspaceSettings(
        field_strength, tuple(lengths or design_of(first).default_lengths(first))
    )
    return WorkspaceStudy(name, "", settings, tuple(entries))


def _study_from_scene(data: Mapping[str, Any], name: str) -> WorkspaceStudy:
    return study_from_scene(parse_scene(data, default_name=name))


def parse_workspace(data: Mapping[str, Any], name: str = "workspace") -> WorkspaceStudy:
    """A :class:`WorkspaceStudy` from a parsed TOML mapping (raises InputError with the key).

    Either a workspace file (``[workspace]`` and ``[[designs]]``, see docs/scenes.md) or an ordinary
    scene with one robot and a uniform ``[field]``: the strongest field of its steps (their
    directions are ignored: the workspace turns the field itself), the robot's length in 20
    steps (a ball chain sphere by sphere) and the default angle steps.
    """
    if "robot" in data:
        return _study_from_scene(data, name)
    check_keys(data, {"name", "description", "workspace", "designs"}, "")
    for k in ("workspace", "designs"):
        if k not in data:
            raise InputError(k, "missing (or give a scene with a [robot] table)")
    title = string("name", data.get("name", name))
    description = string("description", data.get("description", ""))
    if not isinstance(data["workspace"], Mapping):
        raise InputError("workspace", "must be a table")
    try:
        settings = _settings(data["workspace"])
    except InputError as err:
        raise err.within("workspace") from None
    tables = data["designs"]
    if not isinstance(tables, list) or not tables:
        raise InputError("designs", "must be a non-empty array of tables ([[designs]])")
    designs = []
    for i, t in enumerate(tables):
        try:
            robot, label, rung = _template(t, settings.full_length)
        except InputError as err:
            raise err.within(f"designs[{i}]") from None
        key = robot.design
        if any(key == d[0] for d in designs):
            raise InputError(f"designs[{i}].design", f"{key!r} appears twice")
        designs.append((key, robot, label, rung))
    return WorkspaceStudy(title, description, settings, tuple(designs))


def load_workspace(path: str | Path) -> WorkspaceStudy:
    """Read and validate a workspace (or scene) file; raises SceneError naming file and key."""
    return read_toml(path, lambda data, stem: parse_workspace(data, name=stem))
