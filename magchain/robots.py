"""Robot designs as validated, frozen data (SI units). No solver and no CasADi here.

A design only says what the robot is made of; :mod:`magchain.models` turns it into an energy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import InitVar, dataclass

from .errors import InputError
from .physics.dipole import cylinder_moment, sphere_moment
from .validate import count, in_range, one_of

__all__ = [
    "BallChain",
    "ParticleRod",
    "TipMagnetRod",
    "rod_second_moment",
    "tube_second_moment",
]


FIELD_KINDS = {
    "sphere_diameter": "size",
    "sphere_moment": "moment",
    "sphere_mass": "mass",
    "skin_youngs_modulus": "skin_modulus",
    "skin_thickness": "thickness",
    "length": "size",
    "outer_diameter": "size",
    "youngs_modulus": "modulus",
    "magnet_diameter": "size",
    "magnet_length": "size",
    "magnet_moment": "moment",
    "magnet_mass": "mass",
    "mass_per_length": "mass_per_length",
    "moment_per_length": "moment_per_length",
}
"""Field of a robot design -> kind of value, whose meaningful range
(:data:`magchain.validate.RANGES`) every design checks on construction."""


def _validate(robot: object, positives: Iterable[str], non_negatives: Iterable[str]) -> None:
    """Check and store the robot's fields, each in the range of its kind (:data:`FIELD_KINDS`):
    ``positives`` must be > 0, ``non_negatives`` may be 0 (their ranges say so)."""
    for key in (*positives, *non_negatives):
        object.__setattr__(robot, key, in_range(key, getattr(robot, key), FIELD_KINDS[key]))


def _moment(
    robot: object,
    key: str,
    remanence_key: str,
    remanence: float | None,
    moment_of: Callable[[float], float],
) -> None:
    """Check and store the moment field ``key``: as given, or ``moment_of(Br)`` from the
    remanence Br in T given instead (exactly one of the two)."""
    if one_of(remanence_key, remanence, key, getattr(robot, key)) == remanence_key:
        value = moment_of(in_range(remanence_key, remanence, "remanence"))
    else:
        value = getattr(robot, key)
    object.__setattr__(robot, key, in_range(key, value, FIELD_KINDS[key]))


def tube_second_moment(inner_diameter: float, outer_diameter: float) -> float:
    """Second moment of area of a tube, I = π(OD⁴ − ID⁴)/64, in m⁴ (diameters in m)."""
    return math.pi * (outer_diameter**4 - inner_diameter**4) / 64.0


@dataclass(frozen=True)
class BallChain:
    """A chain of identical, uniformly magnetized spheres in a cylindrical silicone skin.

    Sphere 1 is clamped at the base; every sphere's dipole is free to turn (2 DOF) and every
    sphere but the first is free to roll on its neighbour. The keywords are the ``[robot]``
    keys of a scene file, checked the same way (:class:`~magchain.errors.InputError` naming
    the key), e.g. ``BallChain(spheres=10, sphere_diameter=3.175e-3, sphere_remanence=1.32)``.

    Attributes
    ----------
    spheres : int
        Number of spheres n (>= 2).
    sphere_diameter : float
        Sphere diameter d in m.
    sphere_moment : float
        Magnitude of each sphere's dipole moment in A m²; give it or ``sphere_remanence``.
    sphere_mass : float
        Mass of each sphere in kg (default 0).
    skin_youngs_modulus : float
        Young's modulus E of the skin in Pa (default 0: no skin).
    skin_thickness : float
        Wall thickness t of the skin in m; required (> 0) when the modulus is > 0.
    sphere_remanence : float, optional (keyword only on construction)
        Remanence Br of the spheres in T instead of ``sphere_moment``, which becomes
        Br·(πd³/6)/μ0. Not stored.
    """

    spheres: int
    sphere_diameter: float
    sphere_moment: float | None = None
    sphere_mass: float = 0.0
    skin_youngs_modulus: float = 0.0
    skin_thickness: float = 0.0
    sphere_remanence: InitVar[float | None] = None

    design = "ball_chain"

    def __post_init__(self, sphere_remanence: float | None) -> None:
        object.__setattr__(self, "spheres", count("spheres", self.spheres, "spheres"))
        _validate(self, ("sphere_diameter",), ())
        d = self.sphere_diameter
        _moment(
            self,
            "sphere_moment",
            "sphere_remanence",
            sphere_remanence,
            lambda br: sphere_moment(d, br),
        )
        _validate(self, (), ("sphere_mass", "skin_youngs_modulus", "skin_thickness"))
        if self.skin_youngs_modulus > 0.0 and self.skin_thickness <= 0.0:
            raise InputError("skin_thickness", "must be > 0 when skin_youngs_modulus is > 0")

    @classmethod
    def from_remanence(
        cls, spheres: int, sphere_diameter: float, sphere_remanence: float, **kwargs: float
    ) -> BallChain:
        """A chain whose sphere moment is Br·V/μ0 (remanence in T, diameter in m)."""
        return cls(spheres, sphere_diameter, sphere_remanence=sphere_remanence, **kwargs)

    @property
    def skin_bending_stiffness(self) -> float:
        """E·I of the skin in N m², with I of a tube of inner diameter d and wall thickness t."""
        if self.skin_youngs_modulus == 0.0:
            return 0.0
        d = self.sphere_diameter
        return self.skin_youngs_modulus * tube_second_moment(d, d + 2.0 * self.skin_thickness)

    @property
    def length(self) -> float:
        """Centre-to-distal-pole length of the straight chain, (n − 1)·d + d/2, in m."""
        return (self.spheres - 0.5) * self.sphere_diameter


def rod_second_moment(diameter: float) -> float:
    """Second moment of area of a solid round rod, I = πD⁴/64, in m⁴ (diameter in m)."""
    return math.pi * diameter**4 / 64.0


@dataclass(frozen=True)
class TipMagnetRod:
    """A silicone rod clamped at its base with a rigid cylinder magnet at its free end.

    The magnet is part of the robot's length: the flexible rod spans ``length − magnet_length``
    from the base, then the magnet (rigid, dipole along its own axis) ends at the tip.

    Attributes
    ----------
    length : float
        Base-to-tip length of the straight robot in m, magnet included (> ``magnet_length``).
    outer_diameter : float
        Rod diameter in m (the magnet is encased in it: ``magnet_diameter <= outer_diameter``).
    youngs_modulus : float
        Young's modulus E of the rod in Pa (> 0).
    magnet_diameter, magnet_length : float
        Size of the cylinder magnet in m.
    magnet_moment : float
        Magnitude of the magnet's dipole moment in A m²; give it or ``magnet_remanence``.
    mass_per_length : float
        Linear density of the rod in kg/m (default 0).
    magnet_mass : float
        Mass of the magnet in kg (default 0).
    magnet_remanence : float, optional (keyword only on construction)
        Remanence Br of the magnet in T instead of ``magnet_moment``, which becomes
        Br·(πD²L/4)/μ0. Not stored.

    The keywords are the ``[robot]`` keys of a scene file, checked the same way.
    """

    length: float
    outer_diameter: float
    youngs_modulus: float
    magnet_diameter: float
    magnet_length: float
    magnet_moment: float | None = None
    mass_per_length: float = 0.0
    magnet_mass: float = 0.0
    magnet_remanence: InitVar[float | None] = None

    design = "tip_magnet_rod"
    magnet_nodes = 1
    """Rod nodes on the rigid magnet besides the one where it is attached (its distal end)."""

    def __post_init__(self, magnet_remanence: float | None) -> None:
        _validate(
            self,
            ("length", "outer_diameter", "youngs_modulus", "magnet_diameter", "magnet_length"),
            (),
        )
        dm, lm = self.magnet_diameter, self.magnet_length
        _moment(
            self,
            "magnet_moment",
            "magnet_remanence",
            magnet_remanence,
            lambda br: cylinder_moment(dm, lm, br),
        )
        _validate(self, (), ("mass_per_length", "magnet_mass"))
        if self.length <= self.magnet_length:
            raise InputError(
                "length",
                f"must be > magnet_length ({self.magnet_length!r} m) so that the rod has a "
                f"flexible part; instead received {self.length!r}",
            )
        if self.magnet_diameter > self.outer_diameter:
            raise InputError(
                "magnet_diameter",
                f"must be <= outer_diameter ({self.outer_diameter!r} m): the magnet is encased "
                f"in the rod; instead received {self.magnet_diameter!r}",
            )

    @classmethod
    def from_remanence(
        cls,
        length: float,
        outer_diameter: float,
        youngs_modulus: float,
        magnet_diameter: float,
        magnet_length: float,
        magnet_remanence: float,
        **kwargs: float,
    ) -> TipMagnetRod:
        """A rod whose magnet moment is Br·(πD²L/4)/μ0 (remanence in T, sizes in m)."""
        return cls(
            length,
            outer_diameter,
            youngs_modulus,
            magnet_diameter,
            magnet_length,
            magnet_remanence=magnet_remanence,
            **kwargs,
        )

    @property
    def rod_length(self) -> float:
        """Length of the flexible part in m, ``length − magnet_length``."""
        return self.length - self.magnet_length

    @property
    def bending_stiffness(self) -> float:
        """E·I of the rod in N m², with I of a solid rod of ``outer_diameter``."""
        return self.youngs_modulus * rod_second_moment(self.outer_diameter)


@dataclass(frozen=True)
class ParticleRod:
    """A silicone rod loaded with hard-magnetic particles, magnetized along its centerline.

    Attributes
    ----------
    length : float
        Base-to-tip length of the straight rod in m.
    outer_diameter : float
        Rod diameter in m.
    youngs_modulus : float
        Young's modulus E of the composite in Pa (> 0).
    moment_per_length : float
        Magnetic moment per unit length along the local tangent in A m (A m² per m); give it
        or ``remanence``.
    mass_per_length : float
        Linear density in kg/m (default 0).
    remanence : float, optional (keyword only on construction)
        Remanence Br of the composite in T instead of ``moment_per_length``, which becomes
        Br·(πD²/4)/μ0. Not stored.

    The keywords are the ``[robot]`` keys of a scene file, checked the same way.
    """

    length: float
    outer_diameter: float
    youngs_modulus: float
    moment_per_length: float | None = None
    mass_per_length: float = 0.0
    remanence: InitVar[float | None] = None

    design = "particle_rod"

    def __post_init__(self, remanence: float | None) -> None:
        _validate(self, ("length", "outer_diameter", "youngs_modulus"), ())
        d = self.outer_diameter
        # the moment of a 1 m length of the rod
        _moment(
            self,
            "moment_per_length",
            "remanence",
            remanence,
            lambda br: cylinder_moment(d, 1.0, br),
        )
        _validate(self, (), ("mass_per_length",))

    @classmethod
    def from_remanence(
        cls,
        length: float,
        outer_diameter: float,
        youngs_modulus: float,
        remanence: float,
        **kwargs: float,
    ) -> ParticleRod:
        """A rod whose moment per length is Br·(πD²/4)/μ0 (remanence in T, diameter in m)."""
        return cls(length, outer_diameter, youngs_modulus, remanence=remanence, **kwargs)

    @property
    def rod_length(self) -> float:
        """Length of the flexible part in m (the whole rod)."""
        return self.length

    @property
    def bending_stiffness(self) -> float:
        """E·I of the rod in N m², with I of a solid rod of ``outer_diameter``."""
        return self.youngs_modulus * rod_second_moment(self.outer_diameter)
