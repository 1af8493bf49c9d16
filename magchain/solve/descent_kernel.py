"""The projected Newton descent of a cold solve as one compiled call (``descent.c``).

:func:`magchain.solve.descent.descend` spends most of a cold solve of the validation chain in
Python around about sixty compiled calls (the projections' constraint evaluations, the line
search's energies, the Hessians). ``descent.c`` takes the same steps in C: it calls the model's
compiled functions through their library, LAPACK through SciPy's pointers, and every matrix
product through NumPy's own BLAS (:func:`~magchain.solve.kernels.numpy_blas_pointers`) with the
arguments ``numpy.matmul`` passes for the Python descent's arrays. Its iterates are then the
Python descent's bit for bit.

That rests on NumPy's build (a BLAS with ``cblas_*`` symbols and 64-bit integers, as its
wheels have) and on ``matmul`` choosing the same BLAS call for these shapes. Neither is
promised, so it is checked: a kernel's first descent also runs in Python
(:class:`~magchain.solve.kernels.CheckedKernel`), and where the two differ, or NumPy's BLAS is
not found, the Python descent runs. ``SolverOptions(compiled_descent=False)`` always runs it.
"""

from __future__ import annotations

import ctypes
import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..cache import same_bits
from ..models.base import SymbolicModel
from .descent import (
    ARMIJO,
    DELTA_MIN,
    LINE_SEARCH_MAX,
    PROJECTION_MAX_ITER,
    PROJECTION_TOL,
    Descent,
)
from .kernels import (
    CheckedKernel,
    KernelUnavailable,
    Loads,
    addresses,
    function_pointers,
    lapack_pointer,
    numpy_blas_pointers,
    per_thread,
    work_sizes,
)
from .stability import CERTIFY_PENALTIES

__all__ = ["DESCENT_SOURCE", "DescentKernel", "descent_kernel"]

DESCENT_SOURCE = Path(__file__).with_name("descent.c")
"""The C source of the compiled descent."""

_REASONS = {
    0: "",
    1: "start point cannot be made feasible",
    2: "non-finite gradient",
    3: "Hessian cannot be regularized",
    4: "non-finite step",
    5: "an inequality becomes active",
    6: "line search failed",
    7: "no convergence",
}
"""The reasons of :func:`~magchain.solve.descent.descend`, by the C function's status."""


class DescentKernel(CheckedKernel):
    """The compiled descent on one model's compiled ``constraints``, ``objective`` and ``kkt``.

    Parameters
    ----------
    library : Path
        ``descent.c`` compiled.
    model_library : Path
        The compiled library the model's functions were loaded from.
    nx, ng, n_eq : int
        The model's variables, constraints and equalities (the equalities first).
    lbg : ndarray, shape (ng,)
        The constraints' lower bounds.

    Raises
    ------
    KernelUnavailable
        A library does not load or lacks a symbol, or LAPACK's or NumPy's BLAS routines are
        not found.
    """

    def __init__(
        self,
        library: Path,
        model_library: Path,
        nx: int,
        ng: int,
        n_eq: int,
        lbg: NDArray[np.float64],
    ) -> None:
        try:
            step = ctypes.CDLL(str(library))
            lib = ctypes.CDLL(str(model_library))
            addresses = function_pointers(lib, "constraints", "objective", "kkt")
            addresses += [lapack_pointer(n) for n in ("dposv", "dpotrf", "dpotrs")]
            addresses += numpy_blas_pointers()
            self._descend = step.magchain_descend
            work = step.magchain_descent_work
        except (OSError, AttributeError) as exc:
            raise KernelUnavailable(str(exc)) from None
        self._libraries = (step, lib)
        self._pointers = np.array(addresses, dtype=np.uintp)
        self._at = int(self._pointers.ctypes.data)
        self.nx, self.ng, self.n_eq = int(nx), int(ng), int(n_eq)
        self._lbg = np.array(lbg, dtype=float)
        self._lbg_at = int(self._lbg.ctypes.data)
        vp, i = ctypes.c_void_p, ctypes.c_int
        self._descend.restype = i
        self._descend.argtypes = [vp, i, i, i, vp, vp, vp, vp, i, vp, vp, vp, vp, vp, vp]
        self._sizes = work_sizes(work, self._at, self.nx, self.ng, self.n_eq)
        self._local = threading.local()

    def _arrays(self) -> _DescentArrays:
        return _DescentArrays(self.nx, self.n_eq, self._sizes)

    def __call__(
        self,
        x0: NDArray[np.float64],
        p: NDArray[np.float64],
        *,
        tol: float,
        max_iter: int,
        max_step: float,
        slack_tol: float,
    ) -> Descent | None:
        """:func:`~magchain.solve.descent.descend` from ``x0`` at the loads ``p`` (its keyword
        arguments), or None when the call is refused (wrong sizes, a function that fails to
        evaluate)."""
        if x0.shape[0] != self.nx:
            return None
        b = per_thread(self._local, "arrays", self._arrays)
        b.x[:] = x0
        b.settings[:3] = (tol, max_step, slack_tol)
        b.lam[:] = 0.0
        b.f[0] = 0.0
        b.it[0] = 0
        status = self._descend(
            self._at,
            self.nx,
            self.ng,
            self.n_eq,
            b.at[0],
            b.p.put(p),
            self._lbg_at,
            b.at[1],
            max_iter,
            *b.at[2:],
        )
        if status not in _REASONS:
            return None
        if status == 1:
            return Descent(np.array(x0, dtype=float), np.zeros(0), float("nan"), 0, _REASONS[1])
        return Descent(b.x.copy(), b.lam.copy(), float(b.f[0]), int(b.it[0]), _REASONS[status])

    @staticmethod
    def same(compiled: Descent, python: Descent) -> bool:
        """Whether two descents from the same start are the same bit for bit."""
        return (
            compiled.reason == python.reason
            and compiled.iterations == python.iterations
            and same_bits(compiled.x, python.x)
            and (not python.converged or same_bits(compiled.lam, python.lam))
            and same_bits(np.array(compiled.f), np.array(python.f))
        )


class _DescentArrays:
    """One thread's arrays for ``magchain_descend`` and their addresses, taken once: the point,
    the settings (the first three set at each call, the others the descent's constants), the
    multipliers, the energy, the iteration count, the loads and the work arrays (``sizes``:
    reals, integers, pointers, as ``magchain_descent_work`` reports them)."""

    def __init__(self, nx: int, n_eq: int, sizes: tuple[int, int, int]) -> None:
        n_real, n_int, n_ptr = sizes
        self.x = np.zeros(nx)
        self.settings = np.array(
            [
                0.0,
                0.0,
                0.0,
                PROJECTION_TOL,
                PROJECTION_MAX_ITER,
                DELTA_MIN,
                ARMIJO,
                LINE_SEARCH_MAX,
                CERTIFY_PENALTIES[0],
            ]
        )
        self.lam = np.zeros(n_eq)
        self.f = np.zeros(1)
        self.it = np.zeros(1, dtype=np.intc)
        work = (np.zeros(n_real), np.zeros(n_int, dtype=np.int64), np.zeros(n_ptr, np.uintp))
        self._work = work
        self.p = Loads()
        self.at = addresses(self.x, self.settings, self.lam, self.f, self.it, *work)
        """Addresses of x, settings, λ, f, the iteration count and the work arrays."""


def descent_kernel(
    model: SymbolicModel, library: Path | None, step: Path | None
) -> DescentKernel | None:
    """The compiled descent of ``model`` on the compiled functions of ``library`` (None: they
    are not compiled) and ``descent.c`` compiled into ``step``
    (:func:`~magchain.solve.codegen.solver_library`; None: it did not compile), or None where a
    library does not load, NumPy's BLAS is not found, or the model has fewer than two
    equalities (``numpy.matmul`` multiplies by a single row in loops of its own, which
    ``descent.c`` does not repeat)."""
    if library is None or step is None or model.n_eq < 2:
        return None
    try:
        ng = int(model.lbg.shape[0])
        return DescentKernel(step, library, model.nx, ng, model.n_eq, model.lbg)
    except (OSError, KernelUnavailable):
        return None
