"""The two rod designs: a rod with a tip magnet and a rod loaded with magnetic particles
(:class:`magchain.robots.TipMagnetRod`, :class:`magchain.robots.ParticleRod`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..models.base import SymbolicModel
from ..models.rods import build_rod, rod_rung
from ..robots import ParticleRod, TipMagnetRod
from ..tables import check_keys, keywords
from .drawing import SKIN, band

__all__ = ["ParticleRodDesign", "RodDesign", "TipMagnetRodDesign"]


class RodDesign:
    """What the rod designs share: the discretized rod models (rungs ``sN``, ``gN``), a
    point-dipole magnet, the workspace's length rule and the drawing."""

    length_key = "length"
    rung_ladder = False
    plannable = False

    def build_model(self, robot: Any, rung: str) -> SymbolicModel:
        segments, grading = rod_rung(robot, rung)
        return build_rod(robot, segments, grading)

    def length_model(self, robot: Any, rung: str) -> SymbolicModel | None:
        # the mesh is fractions of the flexible length: the length is a parameter
        segments, grading = rod_rung(robot, rung)
        return build_rod(robot, segments, grading, length_parameter=True)

    def length_parameters(self, robot: Any) -> NDArray[np.float64]:
        return np.array([robot.rod_length])

    def uses_magnet_shape(self, rung: str) -> bool:
        return False

    def dipole_magnet(self, rung: str) -> bool:
        return True

    def at_length(self, robot: Any, length: float) -> Any:
        return replace(robot, length=length)

    def template_length(self, full_length: float) -> float:
        return full_length

    def default_lengths(self, robot: Any) -> tuple[float, ...]:
        return tuple(robot.length * (i + 1) / 20.0 for i in range(20))

    def node_radii(self, robot: Any, nodes: int) -> NDArray[np.float64]:
        return np.full(nodes, 0.5 * robot.outer_diameter)

    def draw(
        self,
        ax: Any,
        eq: Any,
        robot: Any,
        axes: tuple[int, int],
        *,
        color: str | None,
        arrows: bool,
        alpha: float,
        label: str | None,
    ) -> None:
        i, j = axes
        pts = 1e3 * eq.positions[:, [i, j]]
        r_skin = 1e3 * (0.5 * robot.outer_diameter)
        skin_color = SKIN if color is None else color
        ax.fill(
            *band(pts, r_skin).T,
            color=skin_color,
            alpha=0.5 * alpha,
            lw=0,
            label=label,
        )
        ax.plot(pts[:, 0], pts[:, 1], color="k" if color is None else color, lw=0.8, alpha=alpha)
        magnet_nodes = getattr(robot, "magnet_nodes", 0)
        if magnet_nodes:
            seg = pts[-magnet_nodes - 1 :]
            ax.plot(seg[:, 0], seg[:, 1], color="crimson", lw=3, alpha=alpha)

    def draw_shape(
        self, ax: Any, pts: NDArray[np.float64], robot: Any, *, color: str, alpha: float
    ) -> None:
        if len(pts) >= 2:
            ax.fill(
                *band(pts, 0.5e3 * robot.outer_diameter).T, color=color, alpha=0.35 * alpha, lw=0
            )
        ax.plot(pts[:, 0], pts[:, 1], color=color, lw=0.6, alpha=alpha)
        nodes = getattr(robot, "magnet_nodes", 0)
        if nodes and len(pts) > nodes:
            ax.plot(*pts[-nodes - 1 :].T, color="k", lw=2.5, alpha=alpha, solid_capstyle="butt")


class TipMagnetRodDesign(RodDesign):
    """A silicone rod with a rigid cylinder magnet at its free end."""

    name = "tip_magnet_rod"
    robot_type = TipMagnetRod
    color = "#d62728"

    def parse(self, table: Mapping[str, Any]) -> TipMagnetRod:
        t = table
        base = ("length", "outer_diameter", "youngs_modulus", "magnet_diameter", "magnet_length")
        check_keys(
            t,
            {
                "design",
                *base,
                "magnet_remanence",
                "magnet_moment",
                "mass_per_length",
                "magnet_mass",
            },
            "",
            base,
        )
        return TipMagnetRod(**keywords(t))

    def at_length(self, robot: Any, length: float) -> Any:
        # the magnet is part of the length; no flexible part left: the robot is the rigid magnet
        if length <= robot.magnet_length * (1.0 + 1e-9):
            return None
        return replace(robot, length=length)

    def node_radii(self, robot: Any, nodes: int) -> NDArray[np.float64]:
        r = np.full(nodes, 0.5 * robot.outer_diameter)
        r[-2:] = 0.5 * max(robot.outer_diameter, robot.magnet_diameter)
        return r


class ParticleRodDesign(RodDesign):
    """A silicone rod loaded with hard-magnetic particles, magnetized along its centreline."""

    name = "particle_rod"
    robot_type = ParticleRod
    color = "#2ca02c"

    def parse(self, table: Mapping[str, Any]) -> ParticleRod:
        t = table
        base = ("length", "outer_diameter", "youngs_modulus")
        check_keys(
            t, {"design", *base, "remanence", "moment_per_length", "mass_per_length"}, "", base
        )
        return ParticleRod(**keywords(t))
