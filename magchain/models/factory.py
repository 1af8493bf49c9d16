"""One place that turns a robot design (and a model rung) into a symbolic model."""

from __future__ import annotations

from typing import Any

from ..designs.registry import design_of
from .base import SymbolicModel

__all__ = ["build_model"]


def build_model(robot: Any, rung: str = "full") -> SymbolicModel:
    """The symbolic model of ``robot`` at model rung ``rung`` (``"full"`` by default), built by
    its registered design (:mod:`magchain.designs`)."""
    return design_of(robot).build_model(robot, rung)
