"""One place that turns a robot design (and a model rung) into a symbolic model."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..errors import InputError
from .ball_chain import build_ball_chain
from .base import SymbolicModel

__all__ = ["MODEL_BUILDERS", "build_model"]


def _ball_chain(robot: Any, rung: str) -> SymbolicModel:
    if rung == "full":
        return build_ball_chain(robot)
    if rung.startswith("k") and rung[1:].isdigit() and int(rung[1:]) >= 1:
        return build_ball_chain(robot, neighbours=int(rung[1:]))
    raise InputError(
        "model.fidelity",
        f"unknown rung {rung!r} for a ball chain (known: full, kN for N nearest neighbours)",
    )


MODEL_BUILDERS: dict[str, Callable[[Any, str], SymbolicModel]] = {"ball_chain": _ball_chain}
"""Design name -> ``builder(robot, rung)``."""


def build_model(robot: Any, rung: str = "full") -> SymbolicModel:
    """The symbolic model of ``robot`` at model rung ``rung`` (``"full"`` by default)."""
    try:
        builder = MODEL_BUILDERS[robot.design]
    except KeyError:
        raise InputError("robot.design", f"no model for design {robot.design!r}") from None
    return builder(robot, rung)
