"""The unit cylinder's field compiled (``axial.c``), where magchain compiles.

:func:`magchain.physics.cylinder.unit_axial_field` evaluates the closed form of every observer
in a few dozen NumPy operations on arrays of a few hundred numbers, where each operation costs
more in NumPy's dispatch than in arithmetic. ``axial.c`` does the same operations in the same
order on each element (Bulirsch's iteration run on all elements in lockstep, as the vectorized
one is), compiled without fused multiply-adds, so its results are NumPy's to the last bit
(``tests/test_model_ladder.py``). It is compiled once per machine into magchain's compile
cache (:func:`magchain.compiling.compile_source`) under the compile policy
(``$MAGCHAIN_COMPILE``: ``off`` keeps NumPy); without a compiler NumPy evaluates.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..compiling import CodegenUnavailable, compile_policy, compile_source

__all__ = ["AXIAL_SOURCE", "native_unit_axial"]

AXIAL_SOURCE = Path(__file__).with_name("axial.c")
"""The C source of the compiled field."""
AXIAL_FLAGS = "-O2 -ffp-contract=off"
"""Its compiler flags: no contraction of a product and a sum into one rounding."""

UnitAxial = Callable[
    [NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float],
    tuple[NDArray[np.float64], NDArray[np.float64]],
]
_LOADED: list[UnitAxial | None] = []
_LOCK = threading.Lock()


def _load() -> UnitAxial | None:
    try:
        lib = ctypes.CDLL(str(compile_source("magchain_axial", AXIAL_SOURCE, AXIAL_FLAGS)))
        fn = lib.magchain_unit_axial
    except (CodegenUnavailable, OSError, AttributeError):
        return None
    vp = ctypes.c_void_p
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, vp, vp, vp, ctypes.c_double, vp, vp, vp]

    def unit_axial(
        z0: NDArray[np.float64], r: NDArray[np.float64], z: NDArray[np.float64], tol: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        args = [np.ascontiguousarray(v, dtype=float).ravel() for v in (z0, r, z)]
        n = args[0].shape[0]
        b_r, b_z, work = np.empty(n), np.empty(n), np.empty(32 * n)
        fn(
            n,
            *(a.ctypes.data for a in args),
            tol,
            b_r.ctypes.data,
            b_z.ctypes.data,
            work.ctypes.data,
        )
        return b_r, b_z

    unit_axial.library = lib  # type: ignore[attr-defined]  # kept loaded with the function
    return unit_axial


def native_unit_axial() -> UnitAxial | None:
    """The compiled unit-cylinder field ``f(z0, r, z, tol) -> (B_r, B_z)`` (observers' arrays
    of one size, as :func:`~magchain.physics.cylinder.unit_axial_field`; ``tol`` Bulirsch's
    tolerance), or None where the compile policy is ``off``, there is no compiler or it failed
    (the library is built or found once per process)."""
    if compile_policy() == "off":
        return None
    if not _LOADED:
        with _LOCK:
            if not _LOADED:
                _LOADED.append(_load())
    return _LOADED[0]
