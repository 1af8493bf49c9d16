"""The cylinder's field and the point dipole's compiled (``axial.c``), where magchain compiles.

:func:`magchain.physics.cylinder.cylinder_field` evaluates the closed form of every observer
in a few dozen NumPy operations on arrays of a few hundred numbers, where each operation costs
more in NumPy's dispatch than in arithmetic. ``axial.c`` does the same operations in the same
order on each element (Bulirsch's iteration run on all elements in lockstep, as the vectorized
one is), compiled without fused multiply-adds, so its results are NumPy's to the last bit
(``tests/test_model_ladder.py``); the one matrix product, the observers' axial coordinates,
stays NumPy's (its BLAS rounds in its own way). The point dipole's field and gradient, which
the exact-field rungs subtract from the cylinder's at every sample, are compiled the same way
(their one product, r @ m, NumPy's). It is compiled once per machine into
magchain's compile cache (:func:`magchain.compiling.compile_source`) under the compile policy
(``$MAGCHAIN_COMPILE``: ``off`` keeps NumPy); without a compiler NumPy evaluates.
"""

from __future__ import annotations

import ctypes
import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..compiling import EXACT_FLAGS, CodegenUnavailable, compile_policy, compile_source

__all__ = ["AXIAL_SOURCE", "NativeField", "native_field"]

AXIAL_SOURCE = Path(__file__).with_name("axial.c")
"""The C source of the compiled field."""


def _flat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.ascontiguousarray(v, dtype=float).ravel()


class NativeField:
    """The functions of the compiled ``axial.c`` (:func:`native_field`)."""

    def __init__(self, library: ctypes.CDLL) -> None:
        vp, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self._library = library  # kept loaded as long as this lives
        self._axial = library.magchain_unit_axial
        self._axial.restype = i
        self._axial.argtypes = [i, vp, vp, vp, d, vp, vp, vp]
        self._field = library.magchain_cylinder_field
        self._field.restype = i
        self._field.argtypes = [i, vp, vp, vp, d, d, d, d, vp, vp]
        self._dipole = library.magchain_dipole_field_gradient
        self._dipole.restype = i
        self._dipole.argtypes = [i, vp, vp, vp, d, vp, vp]

    def unit_axial(
        self, z0: NDArray[np.float64], r: NDArray[np.float64], z: NDArray[np.float64], tol: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:func:`~magchain.physics.cylinder.unit_axial_field` (``tol``: Bulirsch's)."""
        args = [_flat(v) for v in (z0, r, z)]
        n = args[0].shape[0]
        b_r, b_z, work = np.empty(n), np.empty(n), np.empty(32 * n)
        out = (b_r.ctypes.data, b_z.ctypes.data, work.ctypes.data)
        self._axial(n, *(a.ctypes.data for a in args), tol, *out)
        return b_r, b_z

    def cylinder_field(
        self,
        q: NDArray[np.float64],
        z: NDArray[np.float64],
        axis: NDArray[np.float64],
        radius: float,
        half: float,
        remanence: float,
        tol: float,
    ) -> NDArray[np.float64]:
        """B (k, 3) in T at observers ``q`` (k, 3, m, relative to the centre) with axial
        coordinates ``z`` = q·axis (m), of a cylinder of ``radius`` (m), half length ``half``
        (radii) and ``remanence`` (T): :func:`~magchain.physics.cylinder.cylinder_field` from
        its axial coordinates on."""
        q, z, axis = _flat(q), _flat(z), _flat(axis)
        n = z.shape[0]
        b, work = np.empty((n, 3)), np.empty(38 * n)
        self._field(
            n,
            q.ctypes.data,
            z.ctypes.data,
            axis.ctypes.data,
            radius,
            half,
            remanence,
            tol,
            b.ctypes.data,
            work.ctypes.data,
        )
        return b

    def dipole_field_and_gradient(
        self, r: NDArray[np.float64], m: NDArray[np.float64], mr: NDArray[np.float64], km: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:func:`~magchain.physics.cylinder.dipole_field_and_gradient` from the observers'
        vectors ``r`` (k, 3, m, from the dipole) and ``mr`` = r @ m on: B (k, 3) in T and its
        gradient (k, 3, 3) in T/m of the dipole ``m`` (A m²), ``km`` = μ0/4π."""
        r, m, mr = _flat(r), _flat(m), _flat(mr)
        n = mr.shape[0]
        b, g = np.empty((n, 3)), np.empty((n, 3, 3))
        self._dipole(
            n, r.ctypes.data, m.ctypes.data, mr.ctypes.data, km, b.ctypes.data, g.ctypes.data
        )
        return b, g


_LOADED: list[NativeField | None] = []
_LOCK = threading.Lock()


def _load() -> NativeField | None:
    try:
        lib = ctypes.CDLL(str(compile_source("magchain_axial", AXIAL_SOURCE, EXACT_FLAGS)))
        return NativeField(lib)
    except (CodegenUnavailable, OSError, AttributeError):
        return None


def native_field() -> NativeField | None:
    """The compiled field (:class:`NativeField`), or None where the compile policy is ``off``,
    there is no compiler or it failed (the library is built or found once per process)."""
    if compile_policy() == "off":
        return None
    if not _LOADED:
        with _LOCK:
            if not _LOADED:
                _LOADED.append(_load())
    return _LOADED[0]
