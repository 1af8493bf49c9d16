"""The second-order test compiled (``second_order.c``): the full test of
:func:`magchain.solve.stability.reduced_hessian` as one C call, the same eigenvalue and
direction bit for bit.

The Python test is a QR factorization and an eigensolve in SciPy's LAPACK and three products in
NumPy's BLAS, with Python between them: about 0.16 ms on the validation chain, a quarter of a
continuation step. ``second_order.c`` makes the same calls with the same arguments (LAPACK
through SciPy's pointers with its wrappers' work sizes, the products through NumPy's own BLAS as
``numpy.matmul`` calls it, :func:`~magchain.solve.kernels.numpy_blas_pointers`). As with the
compiled descent, that its results are the Python test's is checked, not assumed: the kernel's
first test also runs in Python (:class:`~magchain.solve.kernels.CheckedKernel`), and a kernel
that differs once is not used again. It serves the compiled default method
(:mod:`magchain.solve.codegen`); the interpreted path runs the Python test.
"""

from __future__ import annotations

import ctypes
import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..cache import same_bits
from .kernels import (
    CheckedKernel,
    KernelUnavailable,
    addresses,
    lapack_pointer,
    numpy_blas_pointers,
    per_thread,
    work_sizes,
)

__all__ = ["SECOND_ORDER_SOURCE", "SecondOrderKernel"]

SECOND_ORDER_SOURCE = Path(__file__).with_name("second_order.c")
"""The C source of the compiled second-order test."""


class _TestArrays:
    """One thread's arrays for ``magchain_reduced_hessian`` on ``nx`` variables and their
    addresses, taken once: the eigenvalue, the direction and the work arrays (``sizes``: reals,
    integers, as ``magchain_test_work`` reports them)."""

    def __init__(self, nx: int, sizes: tuple[int, int, int]) -> None:
        self.w = np.zeros(1)
        self.direction = np.zeros(nx)
        self._work = (np.zeros(sizes[0]), np.zeros(sizes[1], dtype=np.intc))
        self.at = addresses(self.w, self.direction, *self._work)


class SecondOrderKernel(CheckedKernel):
    """The full second-order test as one C call (module doc).

    Parameters
    ----------
    library : Path
        ``second_order.c`` compiled.

    Raises
    ------
    KernelUnavailable
        The library does not load or lacks a symbol, or SciPy's LAPACK or NumPy's BLAS
        routines are not found.
    """

    def __init__(self, library: Path) -> None:
        try:
            lib = ctypes.CDLL(str(library))
            self._test = lib.magchain_reduced_hessian
            work = lib.magchain_test_work
        except (OSError, AttributeError) as exc:
            raise KernelUnavailable(str(exc)) from None
        addresses = [lapack_pointer(n) for n in ("dgeqrf", "dorgqr", "dsyevr")]
        addresses += numpy_blas_pointers()
        self._library = lib
        self._pointers = np.array(addresses, dtype=np.uintp)
        self._at = int(self._pointers.ctypes.data)
        vp, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self._test.restype = i
        self._test.argtypes = [vp, i, i, vp, vp, d, vp, vp, vp, vp]
        self._work = work
        self._local = threading.local()

    def _buffers(self, nx: int) -> _TestArrays:
        """This thread's arrays for ``nx`` variables."""
        made = per_thread(self._local, "buffers", dict)
        if nx not in made:
            made[nx] = _TestArrays(nx, work_sizes(self._work, self._at, nx))
        return made[nx]

    def __call__(
        self, hess: NDArray[np.float64], a: NDArray[np.float64], rank_tol: float
    ) -> tuple[float, NDArray[np.float64]] | None:
        """The smallest eigenvalue of the reduced Hessian of ``hess`` (nx, nx) on the null
        space of the rows ``a`` (na, nx), and the direction of its eigenvector, as
        :func:`~magchain.solve.stability.reduced_hessian` computes them (``rank_tol``: its
        test of dependent rows); None where the call refuses (module doc of
        ``second_order.c``)."""
        nx, na = hess.shape[0], a.shape[0]
        h = np.ascontiguousarray(hess, dtype=float)
        rows = np.ascontiguousarray(a, dtype=float)
        if rows.shape != (na, nx) or h.shape != (nx, nx):
            return None
        b = self._buffers(nx)
        b.w[0] = 0.0
        b.direction[:] = 0.0
        status = self._test(self._at, nx, na, h.ctypes.data, rows.ctypes.data, rank_tol, *b.at)
        return (float(b.w[0]), b.direction.copy()) if status == 0 else None

    @staticmethod
    def same(
        compiled: tuple[float, NDArray[np.float64]], python: tuple[float, NDArray[np.float64]]
    ) -> bool:
        """Whether two tests (eigenvalue, direction) are the same bit for bit."""
        return same_bits(np.array(compiled[0]), np.array(python[0])) and same_bits(
            compiled[1], python[1]
        )
