"""Robot designs as validated, frozen data (SI units). No solver and no CasADi here.

A design only says what the robot is made of; :mod:`magchain.models` turns it into an energy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import InputError
from .physics.dipole import sphere_moment
from .validate import integer, non_negative, positive

__all__ = ["BallChain", "tube_second_moment"]


def tube_second_moment(inner_diameter: float, outer_diameter: float) -> float:
    """Second moment of area of a tube, I = π(OD⁴ − ID⁴)/64, in m⁴ (diameters in m)."""
    return math.pi * (outer_diameter**4 - inner_diameter**4) / 64.0


@dataclass(frozen=True)
class BallChain:
    """A chain of identical, uniformly magnetized spheres in a cylindrical silicone skin.

    Sphere 1 is clamped at the base; every sphere's dipole is free to turn (2 DOF) and every
    sphere but the first is free to roll on its neighbour.

    Attributes
    ----------
    spheres : int
        Number of spheres n (>= 2).
    sphere_diameter : float
        Sphere diameter d in m.
    sphere_moment : float
        Magnitude of each sphere's dipole moment in A m². Use :meth:`from_remanence` to give
        the remanence instead.
    sphere_mass : float
        Mass of each sphere in kg (default 0).
    skin_youngs_modulus : float
        Young's modulus E of the skin in Pa (default 0: no skin).
    skin_thickness : float
        Wall thickness t of the skin in m; required (> 0) when the modulus is > 0.
    """

    spheres: int
    sphere_diameter: float
    sphere_moment: float
    sphere_mass: float = 0.0
    skin_youngs_modulus: float = 0.0
    skin_thickness: float = 0.0

    design = "ball_chain"

    def __post_init__(self) -> None:
        object.__setattr__(self, "spheres", integer("spheres", self.spheres, 2))
        object.__setattr__(
            self, "sphere_diameter", positive("sphere_diameter", self.sphere_diameter)
        )
        object.__setattr__(self, "sphere_moment", positive("sphere_moment", self.sphere_moment))
        object.__setattr__(self, "sphere_mass", non_negative("sphere_mass", self.sphere_mass))
        e = non_negative("skin_youngs_modulus", self.skin_youngs_modulus)
        t = non_negative("skin_thickness", self.skin_thickness)
        if e > 0.0 and t <= 0.0:
            raise InputError("skin_thickness", "must be > 0 when skin_youngs_modulus is > 0")
        object.__setattr__(self, "skin_youngs_modulus", e)
        object.__setattr__(self, "skin_thickness", t)

    @classmethod
    def from_remanence(
        cls, spheres: int, sphere_diameter: float, sphere_remanence: float, **kwargs: float
    ) -> BallChain:
        """A chain whose sphere moment is Br·V/μ0 (remanence in T, diameter in m)."""
        d = positive("sphere_diameter", sphere_diameter)
        br = positive("sphere_remanence", sphere_remanence)
        return cls(spheres, d, sphere_moment(d, br), **kwargs)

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
