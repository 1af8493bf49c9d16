"""The tables of a navigation scene as validated, frozen data (SI units).

``[tube]`` is the passive elastic tube the robot is mounted on, ``[insertion]`` the inserted
lengths to solve, ``[steer]`` how the field is chosen at each step. TOML is parsed in
:mod:`magchain.navigation.scene_io`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import InputError
from ..validate import (
    RANGES,
    in_range,
    non_negative,
    positive_in_range,
    string,
    unit_vector,
)

__all__ = [
    "DEFAULT_STEER_STRENGTH",
    "PEBAX_YOUNGS_MODULUS",
    "STEER_POLICIES",
    "InsertionSettings",
    "NavigationScene",
    "SteerSettings",
    "Tube",
]

PEBAX_YOUNGS_MODULUS = 0.3e9
"""Young's modulus assumed for the paper's Pebax tube, Pa. Pebax grades span about 0.01 to
0.5 GPa (shore 25D to 72D); a catheter shaft of 2.7 mm is typically 55D-72D, 0.2-0.4 GPa."""

DEFAULT_STEER_STRENGTH = 0.04
"""Field strength at the tip a steering policy aims for, T (the paper's ~40 mT)."""


STEER_POLICIES = ("path", "fixed")
"""``[steer] policy``: ``path`` (the field follows the path to the target, :mod:`.steering`) or
``fixed`` (the scene's own loads: ``[field]``/``[magnet]``, or per-step ``[[steps]]``)."""


@dataclass(frozen=True)
class Tube:
    """A passive elastic tube that carries the robot at its distal end.

    Attributes
    ----------
    outer_diameter, inner_diameter : float
        Diameters in m (0 <= inner < outer). The outer diameter is the tube's size in the lumen.
    youngs_modulus : float
        Young's modulus E in Pa.
    segment_length : float or None
        Length of the tube's straight segments in the model, m; None: the robot's model length
        (the sphere diameter, the rod diameter).
    """

    outer_diameter: float = 2.7e-3
    inner_diameter: float = 1.9e-3
    youngs_modulus: float = PEBAX_YOUNGS_MODULUS
    segment_length: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "outer_diameter", positive_in_range("outer_diameter", self.outer_diameter)
        )
        inner = non_negative("inner_diameter", self.inner_diameter)
        object.__setattr__(self, "inner_diameter", in_range("inner_diameter", inner, "thickness"))
        modulus = positive_in_range("youngs_modulus", self.youngs_modulus, "modulus")
        object.__setattr__(self, "youngs_modulus", modulus)
        if self.inner_diameter >= self.outer_diameter:
            raise InputError(
                "inner_diameter",
                f"must be < outer_diameter ({self.outer_diameter!r} m); "
                f"instead received {self.inner_diameter!r}",
            )
        if self.segment_length is not None:
            object.__setattr__(
                self, "segment_length", positive_in_range("segment_length", self.segment_length)
            )

    @property
    def second_moment(self) -> float:
        """I = π(OD⁴ − ID⁴)/64 in m⁴."""
        return math.pi * (self.outer_diameter**4 - self.inner_diameter**4) / 64.0

    @property
    def bending_stiffness(self) -> float:
        """E·I in N m²."""
        return self.youngs_modulus * self.second_moment

    @property
    def radius(self) -> float:
        """Outer radius in m: how close a tube node may come to a wall."""
        return 0.5 * self.outer_diameter


@dataclass(frozen=True)
class InsertionSettings:
    """Inserted lengths to solve: ``start``, ``start + step``, ... up to ``stop`` (m).

    ``inserted`` is the arc length of robot (then tube) past the lumen entrance. With
    ``stop_when_entered`` the insertion ends at the first step whose tip is in the target branch
    (:attr:`SteerSettings.depth` past its first point), as an operator stops pushing once the
    robot is in.
    """

    start: float = 0.0
    stop: float = 0.03
    step: float = 0.5e-3
    stop_when_entered: bool = False

    def __post_init__(self) -> None:
        start = non_negative("start", self.start)
        object.__setattr__(self, "start", in_range("start", start, "path_length"))
        object.__setattr__(self, "stop", positive_in_range("stop", self.stop, "distance"))
        object.__setattr__(self, "step", positive_in_range("step", self.step, "distance"))
        if not isinstance(self.stop_when_entered, bool):
            raise InputError(
                "stop_when_entered", f"must be true or false; instead {self.stop_when_entered!r}"
            )
        if self.stop <= self.start:
            raise InputError(
                "stop", f"must be > start ({self.start!r} m); instead received {self.stop!r}"
            )
        most = RANGES["steps"].high
        if (self.stop - self.start) / self.step > most:
            raise InputError(
                "step",
                f"gives more than {most:g} inserted lengths from start to stop; instead "
                f"received {self.step!r}",
            )

    @property
    def lengths(self) -> tuple[float, ...]:
        """The inserted lengths in m, ``start`` first and ``stop`` last."""
        n = max(1, math.ceil((self.stop - self.start) / self.step - 1e-9))
        return tuple(self.start + (self.stop - self.start) * k / n for k in range(n + 1))


@dataclass(frozen=True)
class SteerSettings:
    """How the field is chosen at each step (``[steer]``).

    Attributes
    ----------
    target : str
        The branch to enter.
    strength : float or None
        |B| at the tip the policy aims for, T; None: the ``[field]``'s strength, or
        :data:`DEFAULT_STEER_STRENGTH` with a magnet.
    lead : float
        How far ahead of the tip, along the path to the target, the policy reads the direction
        to steer toward, m (>= 0; default 0: the direction at the tip).
    turn : float
        Path length over which the field turns from one branch's direction to the next as the
        read-out point passes their junction, m (> 0; default 2.5 mm, half the paper's channel
        width).
    depth : float or None
        How far past the target branch's first point the tip must be for the target to count
        as entered, m (> 0); None: one robot diameter (sphere or rod).
    magnet_side : tuple of 3 floats or None
        Unit vector from the tip toward the magnet (the magnet is kept on that side);
        None: against the plate normal of a rectangular lumen, else −z.
    policy : str
        One of :data:`STEER_POLICIES`.
    """

    target: str
    strength: float | None = None
    lead: float = 0.0
    turn: float = 2.5e-3
    depth: float | None = None
    magnet_side: tuple[float, float, float] | None = None
    policy: str = "path"

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", string("target", self.target))
        if self.strength is not None:
            strength = positive_in_range("strength", self.strength, "flux_density")
            object.__setattr__(self, "strength", strength)
        lead = non_negative("lead", self.lead)
        object.__setattr__(self, "lead", in_range("lead", lead, "path_length"))
        object.__setattr__(self, "turn", positive_in_range("turn", self.turn, "distance"))
        if self.depth is not None:
            object.__setattr__(self, "depth", positive_in_range("depth", self.depth, "distance"))
        if self.magnet_side is not None:
            object.__setattr__(self, "magnet_side", unit_vector("magnet_side", self.magnet_side))
        if self.policy not in STEER_POLICIES:
            raise InputError(
                "policy",
                f"must be one of {', '.join(STEER_POLICIES)}; instead received {self.policy!r}",
            )


@dataclass(frozen=True)
class NavigationScene:
    """A navigation problem: a scene with a lumen, how the robot is inserted and steered.

    Attributes
    ----------
    scene : Scene
        The robot, its lumen (``scene.lumen``), the loads of the first step and the model
        settings; its base is the lumen's entrance (the robot enters tip first along the
        entrance's first segment).
    insertion : InsertionSettings
    tube : Tube or None
        The tube the robot is mounted on; None: the robot's base is pushed straight along the
        entrance axis.
    steer : SteerSettings
    schedule : tuple of (float, Environment)
        Explicit loads: from each inserted length (m, increasing) on, that step's environment
        (``policy = "fixed"`` with ``[[steps]]``); empty otherwise.
    source : str
        What the policy turns: ``"field"`` (the uniform field) or ``"magnet"`` (its pose);
        ``"none"`` under the ``fixed`` policy.
    """

    scene: Any
    insertion: InsertionSettings
    tube: Tube | None
    steer: SteerSettings
    schedule: tuple[tuple[float, Any], ...] = ()
    source: str = "field"

    @property
    def name(self) -> str:
        """The scene's name."""
        return str(self.scene.name)

    def loads_at(self, inserted: float) -> Any:
        """The scene's environment at an inserted length (explicit schedule, else the first)."""
        env = self.scene.steps[0]
        for at, step_env in self.schedule:
            if inserted >= at - 1e-12:
                env = step_env
        return env
