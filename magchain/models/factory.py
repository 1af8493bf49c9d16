"""One place that turns a robot design (and a model rung) into a symbolic model."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..errors import InputError
from .ball_chain import build_ball_chain
from .base import SymbolicModel
from .rods import build_rod, rod_rung

__all__ = ["MODEL_BUILDERS", "build_model"]


def _ball_chain(robot: Any, rung: str) -> SymbolicModel:
    # the rung grammar (planar, kN, exact|dipole|uniform|gradient, noskin, nogravity) is
    # documented and parsed in magchain.models.ball_chain; bad names raise InputError
    return build_ball_chain(robot, rung=rung)


def _rod(robot: Any, rung: str) -> SymbolicModel:
    segments, grading = rod_rung(robot, rung)
    return build_rod(robot, segments, grading)


MODEL_BUILDERS: dict[str, Callable[[Any, str], SymbolicModel]] = {
    "ball_chain": _ball_chain,
    "tip_magnet_rod": _rod,
    "particle_rod": _rod,
}
"""Design name -> ``builder(robot, rung)``."""


def build_model(robot: Any, rung: str = "full") -> SymbolicModel:
    """The symbolic model of ``robot`` at model rung ``rung`` (``"full"`` by default)."""
    try:
        builder = MODEL_BUILDERS[robot.design]
    except KeyError:
        raise InputError("robot.design", f"no model for design {robot.design!r}") from None
    return builder(robot, rung)
