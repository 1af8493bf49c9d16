"""Scenes as validated, frozen data (SI units): a robot, its clamped base, and its loads.

TOML is parsed elsewhere (:mod:`magchain.scene_io`); everything here can also be built in Python.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .lumen.geometry import Lumen
from .physics.dipole import cylinder_moment, cylinder_remanence
from .validate import count, in_range, string, unit_vector, vector_in_range

__all__ = [
    "FIT_PARAMETERS",
    "PLAN_METHODS",
    "STEP_STARTS",
    "Base",
    "Environment",
    "FitSettings",
    "Gravity",
    "Magnet",
    "ModelSettings",
    "ParameterBounds",
    "PlanSettings",
    "Scene",
    "UniformField",
]


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class Base:
    """Clamped pose of sphere 1 (or of a rod's first node).

    Attributes
    ----------
    position : tuple of 3 floats
        Centre of sphere 1 in m (default origin).
    direction : tuple of 3 floats
        Unit direction of the chain at its base, normalized on construction (default +x).
    """

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _set(self, "position", vector_in_range("position", self.position, "coordinate"))
        _set(self, "direction", unit_vector("direction", self.direction))


@dataclass(frozen=True)
class UniformField:
    """A uniform flux density of ``strength`` T (>= 0) along the unit ``direction``."""

    strength: float
    direction: tuple[float, float, float]

    def __post_init__(self) -> None:
        _set(self, "strength", in_range("strength", self.strength, "flux_density"))
        _set(self, "direction", unit_vector("direction", self.direction))

    @property
    def vector(self) -> NDArray[np.float64]:
        """Flux density vector in T, shape (3,)."""
        return self.strength * np.asarray(self.direction)


@dataclass(frozen=True)
class Magnet:
    """An axially magnetized cylinder permanent magnet, modelled as a point dipole at its centre.

    The keywords are the ``[magnet]`` keys of a scene file, checked the same way
    (:class:`~magchain.errors.InputError` naming the key), e.g. ``Magnet(diameter=76.2e-3,
    length=38.1e-3, remanence=1.48, position=(0.35, 0.0, -0.05), direction=(1.0, 0.0, 0.0))``.

    Attributes
    ----------
    diameter, length : float
        Cylinder size in m (> 0).
    moment : float
        Dipole moment magnitude in A m² (> 0). Give it or ``remanence``: from a remanence Br
        it is Br·(πD²L/4)/μ0 (both may be given only when they agree).
    position : tuple of 3 floats
        Centre in m (required).
    direction : tuple of 3 floats
        Unit dipole direction (along the cylinder axis; required, normalized on construction).
    remanence : float or None
        Remanence in T when known (used by the exact cylinder field), else None.
    """

    diameter: float
    length: float
    moment: float | None = None
    position: tuple[float, float, float] | None = None
    direction: tuple[float, float, float] | None = None
    remanence: float | None = None

    def __post_init__(self) -> None:
        _set(self, "diameter", in_range("diameter", self.diameter, "size"))
        _set(self, "length", in_range("length", self.length, "size"))
        if self.remanence is not None:
            _set(self, "remanence", in_range("remanence", self.remanence, "remanence"))
        if self.moment is None:
            if self.remanence is None:
                raise InputError("remanence", "missing (or give moment)")
            _set(self, "moment", cylinder_moment(self.diameter, self.length, self.remanence))
        else:
            _set(self, "moment", in_range("moment", self.moment, "moment"))
            # both: only as this class pairs them (a magnet made from a remanence, then moved)
            implied = None
            if self.remanence is not None:
                implied = cylinder_moment(self.diameter, self.length, self.remanence)
            if implied is not None and not math.isclose(self.moment, implied, rel_tol=1e-12):
                raise InputError("moment", "give remanence or moment, not both")
        for key in ("position", "direction"):
            if getattr(self, key) is None:
                raise InputError(key, "missing")
        _set(self, "position", vector_in_range("position", self.position, "coordinate"))
        _set(self, "direction", unit_vector("direction", self.direction))

    @classmethod
    def from_remanence(
        cls, diameter: float, length: float, remanence: float, position: Any, direction: Any
    ) -> Magnet:
        """A magnet whose moment is Br·(πD²L/4)/μ0."""
        return cls(diameter, length, position=position, direction=direction, remanence=remanence)

    @property
    def moment_vector(self) -> NDArray[np.float64]:
        """Dipole moment vector in A m², shape (3,)."""
        return self.moment * np.asarray(self.direction)

    @property
    def polarization(self) -> float:
        """Br in T for the exact cylinder field: ``remanence`` when known, else μ0·|m|/V."""
        return self.remanence or cylinder_remanence(self.diameter, self.length, self.moment)

    def moved(self, position: Any = None, direction: Any = None) -> Magnet:
        """The same magnet at another pose (None keeps the current value)."""
        return replace(
            self,
            position=self.position if position is None else position,
            direction=self.direction if direction is None else direction,
        )


@dataclass(frozen=True)
class Gravity:
    """Gravitational acceleration vector in m/s² (pointing down, e.g. (0, 0, −9.81))."""

    acceleration: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def __post_init__(self) -> None:
        _set(
            self,
            "acceleration",
            vector_in_range("acceleration", self.acceleration, "acceleration"),
        )


STEP_STARTS = ("previous", "straight")
"""Where a step of a scene begins (:attr:`Environment.start`)."""


@dataclass(frozen=True)
class Environment:
    """Everything that loads the robot in one step: optional uniform field, magnet and gravity.

    ``label`` names the step in plots and reports (e.g. ``"psi = 30 deg"``). ``start`` is where a
    scene's step begins: ``"previous"`` (default) from the previous step's shape, ``"straight"``
    a new sequence from the straight robot (the first step always starts straight).
    """

    field: UniformField | None = None
    magnet: Magnet | None = None
    gravity: Gravity | None = None
    label: str = ""
    start: str = "previous"

    def __post_init__(self) -> None:
        if self.start not in STEP_STARTS:
            raise InputError(
                "start",
                f"must be one of {', '.join(STEP_STARTS)}; instead received {self.start!r}",
            )

    @property
    def gravity_vector(self) -> NDArray[np.float64]:
        """Gravitational acceleration in m/s² (zeros without gravity), shape (3,)."""
        return np.zeros(3) if self.gravity is None else np.asarray(self.gravity.acceleration)

    @property
    def field_vector(self) -> NDArray[np.float64]:
        """Uniform flux density in T (zeros without a field), shape (3,)."""
        return np.zeros(3) if self.field is None else self.field.vector


PLAN_METHODS = ("outer", "kkt")
"""Inverse-planning methods (:mod:`magchain.plan`)."""


@dataclass(frozen=True)
class PlanSettings:
    """Limits of the inverse problem (``[plan]`` table); lengths in m.

    Attributes
    ----------
    target : tuple of 3 floats or None
        Tip target in the world frame.
    min_distance : float or None
        Least distance from the magnet centre to every sphere centre; None: the magnet diameter.
    position_lower, position_upper : tuple of 3 floats or None
        Optional box for the magnet centre.
    tolerance : float
        Tip error that counts as reached (default 0.1 mm).
    method : str or None
        Planning method, one of ``PLAN_METHODS``; None: the planner's default.
    regularization : float or None
        Weight of the pull toward the starting pose (see :mod:`magchain.plan`);
        None: the planner's default.
    """

    target: tuple[float, float, float] | None = None
    min_distance: float | None = None
    position_lower: tuple[float, float, float] | None = None
    position_upper: tuple[float, float, float] | None = None
    tolerance: float = 1e-4
    method: str | None = None
    regularization: float | None = None

    def __post_init__(self) -> None:
        if self.target is not None:
            _set(self, "target", vector_in_range("target", self.target, "coordinate"))
        if self.min_distance is not None:
            _set(self, "min_distance", in_range("min_distance", self.min_distance, "distance"))
        for key in ("position_lower", "position_upper"):
            if getattr(self, key) is not None:
                _set(self, key, vector_in_range(key, getattr(self, key), "coordinate"))
        _set(self, "tolerance", in_range("tolerance", self.tolerance, "length_tolerance"))
        lo, hi = self.position_lower, self.position_upper
        if lo is not None and hi is not None and any(a > b for a, b in zip(lo, hi, strict=True)):
            raise InputError("position_lower", "must be <= position_upper in every component")
        if self.method is not None and self.method not in PLAN_METHODS:
            raise InputError(
                "method",
                f"must be one of {', '.join(PLAN_METHODS)}; instead received {self.method!r}",
            )
        if self.regularization is not None:
            _set(
                self,
                "regularization",
                in_range("regularization", self.regularization, "regularization"),
            )


FIT_PARAMETERS: dict[str, int] = {
    "robot.sphere_remanence": 1,
    "robot.sphere_moment": 1,
    "robot.sphere_mass": 1,
    "robot.skin_youngs_modulus": 1,
    "robot.skin_thickness": 1,
    "magnet.remanence": 1,
    "magnet.moment": 1,
    "magnet.offset": 3,
    "field.strength": 1,
    "gravity.acceleration": 3,
    "base.position": 3,
    "base.rotation": 3,
}
"""Parameters a fit can estimate -> number of components (:class:`FitSettings`)."""


@dataclass(frozen=True)
class ParameterBounds:
    """Bounds of one fit parameter, one value per component (SI, the parameter's unit)."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]


@dataclass(frozen=True)
class FitSettings:
    """The ``[fit]`` table: where the measured shapes are and what to estimate.

    The parameters that can be estimated (:data:`FIT_PARAMETERS`), each a scene value or a
    correction of one, within ``lower <= value <= upper``:

    ==============================  =====  ======  =================================================
    key                             size   unit    meaning
    ==============================  =====  ======  =================================================
    ``robot.sphere_remanence``      1      T       remanence of every sphere (or ``sphere_moment``)
    ``robot.sphere_moment``         1      A m²    moment of every sphere
    ``robot.sphere_mass``           1      kg      mass of every sphere
    ``robot.skin_youngs_modulus``   1      Pa      Young's modulus of the skin
    ``robot.skin_thickness``        1      m       wall thickness of the skin
    ``magnet.remanence``            1      T       remanence of the external magnet (or ``moment``)
    ``magnet.moment``               1      A m²    moment of the external magnet
    ``magnet.offset``               3      m       translation added to the magnet's every position
    ``field.strength``              1      T       the uniform field of every step, scaled by
                                                   value / the scene's ``[field] strength``
    ``gravity.acceleration``        3      m/s²    gravity of every step
    ``base.position``               3      m       centre of the clamped first sphere
    ``base.rotation``               3      rad     rotation vector (axis × angle, |angle| <= 0.5)
                                                   turning the scene's base direction about the
                                                   base centre; its component along the base
                                                   direction moves nothing: hold it (bounds 0, 0)
    ==============================  =====  ======  =================================================

    A component whose ``lower`` equals its ``upper`` is held at that value, not estimated.

    Attributes
    ----------
    measured : str or None
        CSV file of the measured centrelines (``[fit] measured``; :func:`magchain.scene_io.
        load_scene` makes a relative path relative to the scene file), or None.
    parameters : dict of str to ParameterBounds
        What to estimate, in the order given.
    """

    measured: str | None = None
    parameters: Mapping[str, ParameterBounds] = field(default_factory=dict)


@dataclass(frozen=True)
class ModelSettings:
    """Which model rung to solve (``[model]`` table).

    Attributes
    ----------
    fidelity : str
        ``"full"`` (all pairs, dipole magnet) or ``"auto"`` (cheapest rung whose estimated
        position error is below ``tolerance``), or a rung's name.
    tolerance : float
        Position error in m that ``auto`` may spend (default 10 µm).
    """

    fidelity: str = "full"
    tolerance: float = 1e-5

    def __post_init__(self) -> None:
        _set(self, "fidelity", string("fidelity", self.fidelity))
        _set(self, "tolerance", in_range("tolerance", self.tolerance, "length_tolerance"))


@dataclass(frozen=True)
class Scene:
    """A robot, its base and the sequence of environments (steps) to solve in order.

    Attributes
    ----------
    robot : a robot design (e.g. :class:`magchain.robots.BallChain`)
    base : Base
    steps : tuple of Environment
        At least one; solved in order, each from the previous shape (or from the straight
        robot where a step's ``start`` is ``"straight"``).
    name, description : str
    plan : PlanSettings
    model : ModelSettings
    lumen : Lumen or None
        The lumen the robot is in (wall contact), or None. It must be wider than the robot,
        and the base must lie inside it.
    fit : FitSettings or None
        The ``[fit]`` table, if any.
    """

    robot: Any
    base: Base = field(default_factory=Base)
    steps: tuple[Environment, ...] = (Environment(),)
    name: str = "scene"
    description: str = ""
    plan: PlanSettings = field(default_factory=PlanSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    lumen: Lumen | None = None
    fit: FitSettings | None = None

    def __post_init__(self) -> None:
        _set(self, "steps", tuple(self.steps))
        if not self.steps:
            raise InputError("steps", "must hold at least one step")
        count("steps", len(self.steps), "steps")
        if self.lumen is not None:
            self._check_lumen()

    def _check_lumen(self) -> None:
        """The robot fits the lumen and its base lies inside (a scene that inserts the robot
        has no base of its own: then only the fit is checked)."""
        lumen = self.lumen
        if not isinstance(lumen, Lumen):
            raise InputError("lumen", f"must be a Lumen; instead received {lumen!r}")
        robot = self.robot
        diameter = getattr(robot, "sphere_diameter", None) or robot.outer_diameter
        lumen.check_robot(0.5 * diameter, "lumen")
        if getattr(self, "insertion", None) is None:
            lumen.check_inside(self.base.position, 0.5 * diameter, "base.position")

    @property
    def restarts(self) -> tuple[bool, ...]:
        """Per step: True where it starts from the straight robot (always the first)."""
        return tuple(i == 0 or env.start == "straight" for i, env in enumerate(self.steps))
