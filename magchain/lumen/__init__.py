"""Lumens: branch networks with a cross-section, and wall contact for any robot model.

- :mod:`magchain.lumen.geometry`: branches, the lumen, its convex pieces (numpy only).
- :mod:`magchain.lumen.parse`: the ``[lumen]`` scene table and branch CSV files.
- :mod:`magchain.lumen.walls`: the wall constraints added to any symbolic model.
- :mod:`magchain.lumen.contact`: solves in a lumen (piece assignment, contact forces).
"""

from .geometry import FREE_PIECE, Branch, Location, Lumen, Piece

__all__ = ["FREE_PIECE", "Branch", "Location", "Lumen", "Piece"]
