"""Robot designs turned into symbolic (CasADi) energies and constraints, ready for a solver."""

from .base import PARAM_SLICES, SymbolicModel, pack_params

__all__ = ["PARAM_SLICES", "SymbolicModel", "pack_params"]
