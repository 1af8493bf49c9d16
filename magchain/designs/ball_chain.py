"""The ball chain design: spheres in a silicone skin (:class:`magchain.robots.BallChain`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..models.ball_chain import ChainRung, build_ball_chain
from ..models.base import SymbolicModel
from ..robots import BallChain
from ..tables import check_keys, keywords
from .drawing import SKIN, SPHERE, outline

__all__ = ["BallChainDesign"]


class BallChainDesign:
    """The ball chain (:class:`~magchain.designs.registry.RobotDesign`)."""

    name = "ball_chain"
    robot_type = BallChain
    color = "#1f77b4"
    length_key = "spheres"
    rung_ladder = True
    plannable = True

    def parse(self, table: Mapping[str, Any]) -> BallChain:
        t = table
        check_keys(
            t,
            {
                "design",
                "spheres",
                "sphere_diameter",
                "sphere_remanence",
                "sphere_moment",
                "sphere_mass",
                "skin_youngs_modulus",
                "skin_thickness",
            },
            "",
            ("spheres", "sphere_diameter"),
        )
        return BallChain(**keywords(t))

    def build_model(self, robot: Any, rung: str) -> SymbolicModel:
        # the rung grammar (planar, kN, exact|dipole|uniform|gradient, noskin, nogravity) is
        # documented and parsed in magchain.models.ball_chain; bad names raise InputError
        return build_ball_chain(robot, rung=rung)

    def length_model(self, robot: Any, rung: str) -> SymbolicModel | None:
        return None  # the sphere count is the length: one model per length

    def length_parameters(self, robot: Any) -> NDArray[np.float64]:
        return np.zeros(0)

    def uses_magnet_shape(self, rung: str) -> bool:
        return ChainRung.parse(rung).field in ("exact", "uniform", "gradient")

    def dipole_magnet(self, rung: str) -> bool:
        return ChainRung.parse(rung).field == "dipole"

    def at_length(self, robot: Any, length: float) -> Any:
        # the chain is clamped at the centre of sphere 1 and reaches (n - 1/2) d: the nearest n
        n = max(2, math.floor(length / robot.sphere_diameter + 1.0))
        return replace(robot, spheres=n)

    def template_length(self, full_length: float) -> float:
        return 2  # any valid count: the workspace sets it per length

    def default_lengths(self, robot: Any) -> tuple[float, ...]:
        d = robot.sphere_diameter
        return tuple((k - 0.5) * d for k in range(2, robot.spheres + 1))

    def node_radii(self, robot: Any, nodes: int) -> NDArray[np.float64]:
        return np.full(nodes, 0.5 * robot.sphere_diameter)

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
        from matplotlib.patches import Circle

        i, j = axes
        pts = 1e3 * eq.positions[:, [i, j]]
        r = 0.5 * robot.sphere_diameter
        r_sphere, r_skin = 1e3 * r, 1e3 * (r + robot.skin_thickness)
        skin_color = SKIN if color is None else color
        if robot.skin_thickness > 0.0:
            centre = np.vstack([pts, 1e3 * eq.tip[[i, j]]])
            a, b = outline(centre, r_skin)
            ax.plot(a[:, 0], a[:, 1], color=skin_color, lw=0.8, alpha=alpha)
            ax.plot(b[:, 0], b[:, 1], color=skin_color, lw=0.8, alpha=alpha)
        for k, c in enumerate(pts):
            ax.add_patch(
                Circle(
                    c,
                    r_sphere,
                    facecolor=SPHERE if color is None else color,
                    edgecolor="k",
                    lw=0.4,
                    alpha=0.6 * alpha,
                    label=label if k == 0 else None,
                )
            )
        if arrows:
            d = eq.dipoles[:, [i, j]] * r_sphere * 0.9
            ax.quiver(
                pts[:, 0] - 0.5 * d[:, 0],
                pts[:, 1] - 0.5 * d[:, 1],
                d[:, 0],
                d[:, 1],
                angles="xy",
                scale_units="xy",
                scale=1,
                width=0.004,
                color="crimson",
                alpha=alpha,
            )

    def draw_shape(
        self, ax: Any, pts: NDArray[np.float64], robot: Any, *, color: str, alpha: float
    ) -> None:
        from matplotlib.patches import Circle

        r = 0.5e3 * robot.sphere_diameter
        for q in pts:
            ax.add_patch(Circle(q, r, facecolor=color, edgecolor="k", lw=0.2, alpha=0.5 * alpha))
