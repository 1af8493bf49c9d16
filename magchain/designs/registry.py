"""The robot-design protocol and the one registry of designs.

A design is everything magchain knows about one kind of robot besides its frozen data
(:mod:`magchain.robots`): how its ``[robot]`` table is parsed, which symbolic model each model
rung builds, how the workspace study changes its length, how figures draw it and how large its
nodes are. Code that depends on the design asks the registry (:func:`design_of`) instead of
testing design names. Adding a design is one module with a class satisfying
:class:`RobotDesign` and one :func:`register` call (see :mod:`magchain.designs`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..models.base import SymbolicModel

__all__ = ["DEFAULT_DESIGN", "DESIGNS", "RobotDesign", "design_of", "register"]

DEFAULT_DESIGN = "ball_chain"
"""The design of a ``[robot]`` table without a ``design`` key."""


@runtime_checkable
class RobotDesign(Protocol):
    """What magchain needs of a robot design (all lengths in m).

    Attributes
    ----------
    name : str
        The ``[robot] design`` value and the robot objects' ``design`` attribute.
    robot_type : type
        The frozen dataclass of the design's robots.
    color : str
        The design's colour in every figure.
    length_key : str
        The ``[robot]`` key the workspace study sets from its lengths.
    rung_ladder : bool
        The design's models are the rungs of the ball chain's model ladder (neighbour
        truncation, field models, planar embedding): they have error estimates and ``auto``.
    plannable : bool
        ``magchain plan`` supports the design.
    """

    name: str
    robot_type: type
    color: str
    length_key: str
    rung_ladder: bool
    plannable: bool

    def parse(self, table: Mapping[str, Any]) -> Any:
        """The robot of a ``[robot]`` table (raises InputError naming the key)."""
        ...

    def build_model(self, robot: Any, rung: str) -> SymbolicModel:
        """The symbolic model of ``robot`` at model rung ``rung`` (InputError on a bad rung)."""
        ...

    def length_model(self, robot: Any, rung: str) -> SymbolicModel | None:
        """One model of ``robot`` at rung ``rung`` for every length: p gets the values of
        :meth:`length_parameters` appended. None when the design's model structure depends on
        its length (a ball chain's sphere count): one model per length."""
        ...

    def length_parameters(self, robot: Any) -> NDArray[np.float64]:
        """What a model of :meth:`length_model` appends to p for ``robot`` (SI units)."""
        ...

    def uses_magnet_shape(self, rung: str) -> bool:
        """Whether rung ``rung`` evaluates the magnet's field from its cylinder shape."""
        ...

    def dipole_magnet(self, rung: str) -> bool:
        """Whether rung ``rung`` models the external magnet as a point dipole."""
        ...

    def at_length(self, robot: Any, length: float) -> Any:
        """The robot of (nearest) straight reach ``length``, or None when at that length it has
        no flexible part (it stays straight)."""
        ...

    def template_length(self, full_length: float) -> float:
        """The value of :attr:`length_key` in a workspace template (before :meth:`at_length`)."""
        ...

    def default_lengths(self, robot: Any) -> tuple[float, ...]:
        """The workspace lengths of a study made from an ordinary scene, m."""
        ...

    def node_radii(self, robot: Any, nodes: int) -> NDArray[np.float64]:
        """The radius of every one of the ``nodes`` rows of a model's ``positions``, shape (n,)."""
        ...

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
        """Draw the equilibrium ``eq`` of ``robot`` on the matplotlib Axes ``ax`` in mm, world
        coordinates ``axes`` as (horizontal, vertical)."""
        ...

    def draw_shape(
        self,
        ax: Any,
        pts: NDArray[np.float64],
        robot: Any,
        *,
        color: str,
        alpha: float,
    ) -> None:
        """Draw one planar shape (node or sphere centres (n, 2) in mm) of ``robot``."""
        ...


DESIGNS: dict[str, RobotDesign] = {}
"""Design name -> design, in registration order."""


def register(design: RobotDesign) -> RobotDesign:
    """Add ``design`` to :data:`DESIGNS` (a name registered twice is an error)."""
    if not isinstance(design, RobotDesign):
        raise TypeError(f"{design!r} does not implement RobotDesign")
    if design.name in DESIGNS:
        raise ValueError(f"design {design.name!r} is registered already")
    DESIGNS[design.name] = design
    return design


def design_of(robot: Any) -> RobotDesign:
    """The registered design of ``robot`` (InputError ``robot.design`` when there is none)."""
    try:
        return DESIGNS[robot.design]
    except (KeyError, AttributeError):
        name = getattr(robot, "design", None)
        raise InputError("robot.design", f"no model for design {name!r}") from None
