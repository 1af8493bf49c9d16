"""The projected Newton descent of a cold solve as one compiled call (``descent.c``), an option.

:func:`magchain.solve.descent.descend` spends most of a cold solve of the validation chain in
Python around about sixty compiled calls (the projections' constraint evaluations, the line
search's energies, the Hessians). ``descent.c`` takes the same steps in C, calling the model's
compiled functions through their library and LAPACK through SciPy's pointers. Its matrix
products are plain loops, where the Python descent's are NumPy's BLAS, so its iterates differ
at the rounding level (``tests/test_descent.py`` compares the two): it runs only where
``SolverOptions.compiled_descent`` asks for it, and the default results stay the Python ones
bit for bit.
"""

from __future__ import annotations

import ctypes
import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..models.base import SymbolicModel
from .chord import ChordUnavailable, function_pointers, lapack_pointer, work_sizes
from .descent import (
    ARMIJO,
    DELTA_MIN,
    LINE_SEARCH_MAX,
    PROJECTION_MAX_ITER,
    PROJECTION_TOL,
    Descent,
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


class DescentKernel:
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
    ChordUnavailable
        A library does not load or lacks a symbol, or LAPACK's routines are not found.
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
            self._descend = step.magchain_descend
            work = step.magchain_descent_work
        except (OSError, AttributeError, KeyError) as exc:
            raise ChordUnavailable(str(exc)) from None
        self._libraries = (step, lib)
        self._pointers = np.array(addresses, dtype=np.uintp)
        self._at = int(self._pointers.ctypes.data)
        self.nx, self.ng, self.n_eq = int(nx), int(ng), int(n_eq)
        self._lbg = np.array(lbg, dtype=float)
        vp, i = ctypes.c_void_p, ctypes.c_int
        self._descend.restype = i
        self._descend.argtypes = [vp, i, i, i, vp, vp, vp, vp, i, vp, vp, vp, vp, vp, vp]
        self._sizes = work_sizes(work, self._at, self.nx, self.ng, self.n_eq)
        self._local = threading.local()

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
        buf = getattr(self._local, "buffers", None)
        if buf is None:
            n_real, n_int, n_ptr = self._sizes
            buf = (np.zeros(n_real), np.zeros(n_int, dtype=np.int64), np.zeros(n_ptr, np.uintp))
            self._local.buffers = buf
        wr, wi, wp = buf
        x = np.array(x0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        settings = np.array(
            [
                tol,
                max_step,
                slack_tol,
                PROJECTION_TOL,
                PROJECTION_MAX_ITER,
                DELTA_MIN,
                ARMIJO,
                LINE_SEARCH_MAX,
                CERTIFY_PENALTIES[0],
            ]
        )
        lam = np.zeros(self.n_eq)
        f = np.zeros(1)
        it = np.zeros(1, dtype=np.intc)
        status = self._descend(
            self._at,
            self.nx,
            self.ng,
            self.n_eq,
            x.ctypes.data,
            p.ctypes.data,
            self._lbg.ctypes.data,
            settings.ctypes.data,
            max_iter,
            lam.ctypes.data,
            f.ctypes.data,
            it.ctypes.data,
            wr.ctypes.data,
            wi.ctypes.data,
            wp.ctypes.data,
        )
        if status not in _REASONS:
            return None
        if status == 1:
            return Descent(np.array(x0, dtype=float), np.zeros(0), float("nan"), 0, _REASONS[1])
        return Descent(x, lam, float(f[0]), int(it[0]), _REASONS[status])


def descent_kernel(model: SymbolicModel, library: Path | None) -> DescentKernel | None:
    """The compiled descent of ``model`` on the compiled functions of ``library`` (None: they
    are not compiled), or None where ``descent.c`` does not compile or a library does not
    load."""
    from ..compiling import CodegenUnavailable, compile_source

    if library is None:
        return None
    try:
        step = compile_source("magchain_descent", DESCENT_SOURCE)
        ng = int(model.lbg.shape[0])
        return DescentKernel(step, library, model.nx, ng, model.n_eq, model.lbg)
    except (OSError, CodegenUnavailable, ChordUnavailable):
        return None
