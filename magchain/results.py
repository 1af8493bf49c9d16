"""Results of forward solves as frozen data, and their JSON form (docs/json.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Equilibrium", "equilibrium_json", "updated"]

ENERGY_TERMS = ("chain", "external", "skin", "gravity")


@dataclass(frozen=True)
class Equilibrium:
    """One solved shape.

    Attributes
    ----------
    positions : ndarray, shape (n, 3)
        Sphere centres (rod nodes) in m, base first.
    dipoles : ndarray, shape (n, 3)
        Unit dipole (segment) directions.
    tip : ndarray, shape (3,)
        Distal pole of the last sphere (rod's free end) in m.
    energy : dict of str to float
        Energy terms in J: ``chain``, ``external``, ``skin``, ``gravity`` and their ``total``.
    success : bool
        The solver converged (IPOPT ``Solve_Succeeded`` or an acceptable level).
    status : str
        The solver's return status.
    iterations : int
        Iterations of the final solve.
    solve_time_s : float
        Wall time of the whole solve in s (every attempt, the stability test included).
    stable : bool
        The reduced Hessian of the Lagrangian is positive definite.
    min_eigenvalue : float
        Its smallest eigenvalue, in units of E0 per scaled variable² (``nan`` if not computed).
    x, lam_g : ndarray
        Scaled decision variables and constraint multipliers (for warm starts).
    snap : bool
        Continuation found this step off the branch it started on (a fold / snap-through).
    escaped_saddle : bool
        The first stationary point was unstable; this one was found from a perturbation along
        the most negative curvature direction.
    substeps : int
        Continuation solves used for this step (1 when no subdivision was needed).
    method, model : str
        The solver method and the model rung that produced the result.
    """

    positions: NDArray[np.float64]
    dipoles: NDArray[np.float64]
    tip: NDArray[np.float64]
    energy: dict[str, float]
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    stable: bool
    min_eigenvalue: float
    x: NDArray[np.float64]
    lam_g: NDArray[np.float64]
    snap: bool = False
    escaped_saddle: bool = False
    substeps: int = 1
    method: str = "ipopt"
    model: str = "full"
    extra: dict[str, Any] = field(default_factory=dict)


def updated(eq: Equilibrium, **changes: Any) -> Equilibrium:
    """``eq`` with the fields ``changes`` changed: :func:`dataclasses.replace` without a call of
    the generated ``__init__`` (a sixth of its time; a continuation step makes one), which
    :class:`Equilibrium` does nothing in but set its fields.

    Raises
    ------
    TypeError
        A name in ``changes`` is not a field.
    """
    unknown = changes.keys() - Equilibrium.__dataclass_fields__.keys()
    if unknown:
        raise TypeError(f"Equilibrium has no field {', '.join(sorted(unknown))}")
    new = object.__new__(Equilibrium)
    new.__dict__.update(eq.__dict__)
    new.__dict__.update(changes)
    return new


def _number(v: float) -> float | None:
    """A float for JSON; a non-finite value (a failed solve's) becomes null."""
    return float(v) if np.isfinite(v) else None


def _floats(a: NDArray[np.float64]) -> list:
    arr = np.asarray(a, dtype=float)
    if np.all(np.isfinite(arr)):
        return arr.tolist()
    return np.where(np.isfinite(arr), arr, None).tolist()


def equilibrium_json(eq: Equilibrium) -> dict[str, Any]:
    """The JSON object of one step (the keys of docs/json.md first, then magchain's extensions)."""
    out: dict[str, Any] = {
        "success": bool(eq.success),
        "status": eq.status,
        "stable": bool(eq.stable),
        "positions": _floats(eq.positions),
        "dipoles": _floats(eq.dipoles),
        "tip": _floats(eq.tip),
        "energy": {k: _number(v) for k, v in eq.energy.items()},
        "iterations": int(eq.iterations),
        "solve_time_s": float(eq.solve_time_s),
        "min_eigenvalue": None if not np.isfinite(eq.min_eigenvalue) else eq.min_eigenvalue,
        "snap": bool(eq.snap),
        "escaped_saddle": bool(eq.escaped_saddle),
        "substeps": int(eq.substeps),
        "method": eq.method,
    }
    out.update(eq.extra)
    return out
