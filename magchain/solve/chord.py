"""The chord Newton iteration of a continuation step as one compiled call (``chord.c``).

:meth:`magchain.solve.newton.NewtonSolver._newton_on` iterates in Python: each iteration is a
residual evaluation, a solve with the chord's LU factors and now and then a fresh KKT matrix and
its factorization, a few µs of compiled work apiece with tens of µs of Python around them. Where
the model's functions are compiled, the default method runs the iteration in C instead
(``chord.c``, shipped with the package and compiled once per machine into the cache of
:mod:`magchain.solve.codegen`, a fraction of a second). It is the same iteration operation for
operation: the same compiled functions (called through the library they were loaded from), the
same LAPACK routines (SciPy's, through the pointers :mod:`scipy.linalg.cython_lapack` exports)
and the same order of arithmetic, so its iterates are the Python loop's bit for bit
(``tests/test_chord.py``). It applies where the KKT matrix is factorized dense
(:class:`~magchain.solve.kkt.DenseLU`); band and sparse factorizations stay in Python.

Two larger calls are built on it. :meth:`ChordKernel.newton` is the whole of ``_newton_on`` on
one active set: the iteration, the checks of the active set, and the KKT function and the
shape at the solution, whose second-order test the caller makes. :meth:`ChordKernel.leg` is a
whole continuation leg of :func:`~magchain.solve.continuation.continue_to` that is accepted at
once: the tangent prediction from the start's KKT matrix (kept from the previous leg), the
iteration, the checks and the jump test, and either the same outputs for the caller's test or
the Cholesky certificate of :func:`~magchain.solve.stability.certify_stable` as the verdict.
Both return anything else (a changing active set, a jump, a failed test) to the Python code,
which then takes the same decision it would have taken; their results are the Python code's
bit for bit (``tests/test_compiled_leg.py``).
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .kernels import (
    KernelUnavailable,
    Loads,
    addresses,
    function_pointers,
    lapack_pointer,
    per_thread,
    work_sizes,
)
from .kkt import DenseLU

__all__ = [
    "CHORD_SOURCE",
    "LEG_SETTINGS",
    "ChordKernel",
    "LegOutcome",
    "NewtonOutcome",
]

CHORD_SOURCE = Path(__file__).with_name("chord.c")
"""The C source of the compiled iteration."""

_REASONS = {
    1: "non-finite residual",
    2: "no convergence",
    3: "singular KKT matrix",
    4: "step too long",
}
"""The reasons :meth:`NewtonSolver._newton_on` gives up with, by the C function's status."""
_OPENS, _VIOLATED = 6, 7
_NEWTON_REASONS = {
    _OPENS: "active set changed (a contact opens)",
    _VIOLATED: "active set changed (a constraint is violated)",
}
"""The reasons ``magchain_newton`` converged on an active set that does not hold."""
LEG_SETTINGS = (
    "tol",
    "max_step",
    "ratio",
    "feasibility_tol",
    "jump",
    "active_gap",
    "active_multiplier",
    "stable_eigenvalue",
    "certify_margin",
    "penalty_1",
    "penalty_2",
    "certify",
)
"""The settings of ``magchain_leg``, in the order it reads them (``chord.c``)."""
_CERTIFY = LEG_SETTINGS.index("certify")
LEG_DONE = 0
"""``magchain_leg``'s status of a leg converged, accepted and certified stable."""
LEG_REASONS = {
    1: "singular KKT matrix at the start",
    2: "active set changes",
    3: "Newton gave up",
    4: "not certified stable",
    5: "too far from the prediction",
}
"""Why ``magchain_leg`` returned a leg to its caller, by status."""


@dataclass(frozen=True)
class LegOutcome:
    """A leg :meth:`ChordKernel.leg` took: x and λ (scaled) of the solution, its Newton
    iterations, the largest distance of a sphere from where the prediction put it (m), the
    active rows Newton solved on, the outputs of the model's ``shape`` function there, and
    without the certificate those of its ``kkt`` function (Hessian, Jacobian, g; else None),
    all as :class:`~magchain.solve.fastcall.DenseCall` returns them."""

    x: NDArray[np.float64]
    lam: NDArray[np.float64]
    iterations: int
    moved: float
    rows: NDArray[np.intp]
    shape: tuple[NDArray[np.float64], ...]
    kkt: tuple[NDArray[np.float64], ...] | None


@dataclass(frozen=True)
class NewtonOutcome:
    """What :meth:`ChordKernel.newton` found: why it gave up (empty when it converged on a
    set that holds), x, λ and g where it ended when it converged on a set that turned out wrong
    (else None), the iterations, and at a solution the outputs of the model's ``shape`` and
    ``kkt`` functions there (as :class:`~magchain.solve.fastcall.DenseCall` returns them)."""

    reason: str
    x: NDArray[np.float64] | None
    lam: NDArray[np.float64] | None
    g: NDArray[np.float64] | None
    iterations: int
    shape: tuple[NDArray[np.float64], ...] | None
    kkt: tuple[NDArray[np.float64], ...] | None


class _Arrays:
    """One thread's arrays for a C call of ``chord.c`` and their addresses: the point (x, λ),
    two parameter vectors, the chord's LU factors, the iteration count and the work arrays
    (``sizes``: reals, integers, pointers, as the C function's ``*_work`` reports them)."""

    def __init__(self, nx: int, ng: int, sizes: tuple[int, int, int]) -> None:
        n_real, n_int, n_ptr = sizes
        self.x = np.zeros(nx)
        self.lam = np.zeros(ng)
        self.p = [Loads(), Loads()]
        self.lu = np.zeros((nx + ng) ** 2)
        self.piv = np.zeros(nx + ng, dtype=np.intc)
        self.iterations = np.zeros(1, dtype=np.intc)
        self.wr = np.zeros(n_real)
        self.wi = np.zeros(n_int, dtype=np.int64)
        self.wp = np.zeros(n_ptr, dtype=np.uintp)
        self.addr: dict[str, int] = {}

    def _address(self, *names: str) -> None:
        """Record the addresses of these arrays and of the common ones."""
        keys = ("x", "lam", "lu", "piv", "iterations", "wr", "wi", "wp", *names)
        self.addr = dict(zip(keys, addresses(*(getattr(self, k) for k in keys)), strict=True))

    def params(self, p: NDArray[np.float64], which: int = 0) -> int:
        """``p`` copied into the parameter array ``which`` (0 or 1); its address."""
        return self.p[which].put(p)

    def factors(self, lu: DenseLU) -> None:
        """The chord's LU factors ``lu`` copied in, column-major with LAPACK's 1-based
        pivots."""
        n = lu.lu.shape[0]
        self.lu[: n * n] = lu.lu.ravel(order="F")
        self.piv[:n] = lu.piv
        self.piv[:n] += 1


class _LegBuffers(_Arrays):
    """The arrays of ``magchain_leg`` and ``magchain_newton``; between calls they hold the KKT
    matrix of the last leg's solution (``at``: the bytes of its x, λ and loads)."""

    def __init__(
        self, nx: int, ng: int, sizes: tuple[int, int, int], shapes: tuple[tuple[int, int], ...]
    ) -> None:
        super().__init__(nx, ng, sizes)
        shapes = (*shapes, (nx, nx), (ng, nx), (ng, 1))  # and the KKT function's
        self.settings = np.zeros(len(LEG_SETTINGS))
        self.moved = np.zeros(1)
        self.rows = np.zeros(ng, dtype=np.intc)
        self.n_rows = np.zeros(1, dtype=np.intc)
        self.g_end = np.zeros(ng)
        self.outs = [np.zeros((c, r)) for r, c in shapes]  # column-major, as CasADi's
        self.matrix = [c > 1 for _, c in shapes]
        self.out_at = np.array(addresses(*self.outs), dtype=np.uintp)
        self.at: tuple[bytes, ...] | None = None
        self._address("settings", "moved", "rows", "n_rows", "g_end", "out_at")

    def outputs(self, count: int) -> list[NDArray[np.float64]]:
        """The first ``count`` outputs the call wrote (the shape function's five, then the KKT
        function's three), as :class:`~magchain.solve.fastcall.DenseCall` returns them."""
        pairs = zip(self.outs[:count], self.matrix[:count], strict=True)
        return [o.T.copy() if mat else o.ravel().copy() for o, mat in pairs]


class _Buffers(_Arrays):
    """The arrays of ``magchain_chord`` and ``magchain_predict``."""

    def __init__(self, nx: int, ng: int, sizes: tuple[int, int, int]) -> None:
        super().__init__(nx, ng, sizes)
        self.idx = np.zeros(ng, dtype=np.intc)
        self.grad = np.zeros(nx)
        self.g = np.zeros(ng)
        self.step = np.zeros(nx + ng)
        self.g_to = np.zeros(ng)
        self._address("idx", "grad", "g", "step", "g_to")


class ChordKernel:
    """The compiled chord iteration for one model's compiled ``kkt`` and ``residual``.

    Parameters
    ----------
    step_library : Path
        ``chord.c`` compiled.
    model_library : Path
        The compiled library the model's ``kkt`` and ``residual`` functions were loaded from.
    nx, ng : int
        The model's variables and constraints.
    lbg : ndarray, shape (ng,)
        The constraints' lower bounds (the active rows' right sides).

    Raises
    ------
    KernelUnavailable
        A library does not load or lacks a symbol, or LAPACK's routines are not found.
    """

    def __init__(
        self,
        step_library: Path,
        model_library: Path,
        nx: int,
        ng: int,
        lbg: NDArray[np.float64],
    ) -> None:
        try:
            step = ctypes.CDLL(str(step_library))
            lib = ctypes.CDLL(str(model_library))
            addresses = function_pointers(lib, "kkt", "residual")
            addresses += [lapack_pointer("dgetrf"), lapack_pointer("dgetrs")]
            addresses += function_pointers(lib, "shape")
            addresses += [lapack_pointer("dpotrf")]
            self._chord = step.magchain_chord
            self._predict = step.magchain_predict
            self._leg = step.magchain_leg
            self._newton = step.magchain_newton
            work = step.magchain_work
            shape_sparsity = lib.shape_sparsity_out
        except (OSError, AttributeError) as exc:
            raise KernelUnavailable(str(exc)) from None
        self._libraries = (step, lib)  # kept loaded as long as the kernel lives
        self._pointers = np.array(addresses, dtype=np.uintp)
        self._pointers_at = int(self._pointers.ctypes.data)
        self.nx, self.ng = int(nx), int(ng)
        self._lbg = np.array(lbg, dtype=float)  # read only: one copy for every thread
        self._lbg_at = int(self._lbg.ctypes.data)
        vp, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self._chord.restype = i
        self._chord.argtypes = [vp, i, i, i, vp, vp, vp, vp, vp, vp, vp]
        self._chord.argtypes += [d, i, d, d, vp, vp, vp, vp, vp, vp]
        self._predict.restype = i
        self._predict.argtypes = [vp, i, i, i] + [vp] * 14
        self._leg.restype = i
        self._leg.argtypes = [vp, i, i, i, vp, vp, vp, vp, vp, vp, i, i] + [vp] * 8
        self._newton.restype = i
        self._newton.argtypes = [vp, i, i, i, i] + [vp] * 8 + [i] + [vp] * 6
        self._sizes = work_sizes(work, self._pointers_at, self.nx, self.ng)
        shape_sparsity.restype = ctypes.POINTER(ctypes.c_longlong)
        shape_sparsity.argtypes = [ctypes.c_longlong]
        self._shape_sizes = tuple(
            (int(sp[0]), int(sp[1])) for sp in (shape_sparsity(k) for k in range(5))
        )
        self._local = threading.local()

    def _buffers(self) -> _Buffers:
        """This thread's arrays of the iteration and the prediction."""
        return per_thread(self._local, "buffers", lambda: _Buffers(self.nx, self.ng, self._sizes))

    def predict(
        self,
        hess: NDArray[np.float64],
        jac: NDArray[np.float64],
        idx: NDArray[np.intp],
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        p_from: NDArray[np.float64],
        p_to: NDArray[np.float64],
    ) -> tuple[DenseLU | None, NDArray[np.float64], NDArray[np.float64]] | None:
        """The linear algebra of :meth:`~magchain.solve.forward.ForwardSolver.predict`: the KKT
        matrix of ``hess`` and the rows ``idx`` of ``jac`` factorized (None when singular), its
        solution for the change of the KKT conditions at (``x``, ``lam``) from ``p_from`` to
        ``p_to``, and g at ``p_to``; None when the call is refused (as :meth:`__call__`)."""
        nx, na = self.nx, int(idx.shape[0])
        n = nx + na
        if hess.shape != (nx, nx) or jac.shape != (self.ng, nx) or na > nx:
            return None
        if x.shape[0] != nx or lam.shape[0] != self.ng:
            return None
        buf = self._buffers()
        hess = np.ascontiguousarray(hess, dtype=float)
        jac = np.ascontiguousarray(jac, dtype=float)
        buf.x[:] = x
        buf.lam[:] = lam
        buf.idx[:na] = idx
        lu = np.empty((n, n), order="F")
        piv = np.empty(n, dtype=np.intc)
        a = buf.addr
        status = self._predict(
            self._pointers_at,
            nx,
            self.ng,
            na,
            a["idx"],
            hess.ctypes.data,
            jac.ctypes.data,
            a["x"],
            a["lam"],
            buf.params(p_from, 0),
            buf.params(p_to, 1),
            lu.ctypes.data,
            piv.ctypes.data,
            a["step"],
            a["g_to"],
            a["wr"],
            a["wi"],
            a["wp"],
        )
        if status == 3:
            return None, buf.step[:n].copy(), buf.g_to.copy()
        if status != 0:
            return None
        piv -= 1  # SciPy's 0-based pivots
        return DenseLU(lu, piv), buf.step[:n].copy(), buf.g_to.copy()

    def __call__(
        self,
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        p: NDArray[np.float64],
        idx: NDArray[np.intp],
        lu: DenseLU,
        tol: float,
        max_iter: int,
        max_step: float,
        ratio: float,
    ) -> tuple[str, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int] | None:
        """The iteration alone (the solver calls :meth:`newton`, which runs it and more;
        ``scripts/bench_calls.py`` and the tests compare it with the Python loop) from (``x``,
        ``lam``) on the active rows ``idx`` with the chord's factors ``lu`` (the arguments of
        the Python loop; none is modified): (why it gave up,
        empty when it converged; x, λ and g where it ended; the iterations), or None when the
        call is refused (an argument out of range, a function that failed to evaluate: the
        Python loop then runs and says why)."""
        nx, na = self.nx, int(idx.shape[0])
        n = nx + na
        if x.shape[0] != nx or lam.shape[0] != self.ng or lu.lu.shape != (n, n) or na > nx:
            return None
        buf = self._buffers()
        buf.x[:] = x
        buf.lam[:] = lam
        buf.idx[:na] = idx
        buf.factors(lu)
        a = buf.addr
        status = self._chord(
            self._pointers_at,
            nx,
            self.ng,
            na,
            a["idx"],
            a["x"],
            a["lam"],
            buf.params(p, 0),
            self._lbg_at,
            a["lu"],
            a["piv"],
            tol,
            max_iter,
            max_step,
            ratio,
            a["grad"],
            a["g"],
            a["iterations"],
            a["wr"],
            a["wi"],
            a["wp"],
        )
        if status not in (0, *_REASONS):
            return None
        reason = _REASONS.get(status, "")
        return reason, buf.x.copy(), buf.lam.copy(), buf.g.copy(), int(buf.iterations[0])

    def _leg_buffers(self) -> _LegBuffers:
        """This thread's arrays of the leg and the Newton solve."""
        return per_thread(
            self._local,
            "legs",
            lambda: _LegBuffers(self.nx, self.ng, self._sizes, self._shape_sizes),
        )

    def leg(
        self,
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        p_from: NDArray[np.float64],
        p_to: NDArray[np.float64],
        n_eq: int,
        settings: NDArray[np.float64],
        max_iter: int,
    ) -> LegOutcome | int:
        """A continuation leg from the equilibrium (``x``, ``lam``) at ``p_from`` to ``p_to``
        taken at once (``chord.c``, ``magchain_leg``): its outcome, or the status (a key of
        :data:`LEG_REASONS`, 6 for a refused call) when it is not one the default method
        accepts at once with a certified verdict. ``settings``: the values of
        :data:`LEG_SETTINGS`."""
        nx, ng = self.nx, self.ng
        if x.shape[0] != nx or lam.shape[0] != ng or settings.shape[0] != len(LEG_SETTINGS):
            return 6
        buf = self._leg_buffers()
        buf.x[:] = x
        buf.lam[:] = lam
        p_from_at = buf.params(p_from, 0)  # compared by its bytes
        at, buf.at = buf.at, None
        fresh = at != (buf.x.tobytes(), buf.lam.tobytes(), buf.p[0].array.tobytes())
        buf.settings[:] = settings
        a = buf.addr
        status = self._leg(
            self._pointers_at,
            nx,
            ng,
            n_eq,
            a["x"],
            a["lam"],
            p_from_at,
            buf.params(p_to, 1),
            self._lbg_at,
            a["settings"],
            max_iter,
            int(fresh),
            a["iterations"],
            a["moved"],
            a["rows"],
            a["n_rows"],
            a["out_at"],
            a["wr"],
            a["wi"],
            a["wp"],
        )
        if status != LEG_DONE:
            return int(status)
        buf.at = (buf.x.tobytes(), buf.lam.tobytes(), buf.p[1].array.tobytes())
        x_new, lam_new = buf.x.copy(), buf.lam.copy()
        outs = buf.outputs(5 if settings[_CERTIFY] else 8)
        rows = buf.rows[: int(buf.n_rows[0])].astype(np.intp)
        kkt = tuple(outs[5:]) if len(outs) == 8 else None
        iterations, moved = int(buf.iterations[0]), float(buf.moved[0])
        return LegOutcome(x_new, lam_new, iterations, moved, rows, tuple(outs[:5]), kkt)

    def newton(
        self,
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        p: NDArray[np.float64],
        idx: NDArray[np.intp],
        lu: DenseLU,
        n_eq: int,
        settings: NDArray[np.float64],
        max_iter: int,
    ) -> NewtonOutcome | None:
        """:meth:`~magchain.solve.newton.NewtonSolver._newton_on`'s iteration, checks and
        evaluations at the solution as one call (``chord.c``, ``magchain_newton``): from
        (``x``, ``lam``) on the active rows ``idx`` with the chord's factors ``lu``
        (``settings`` as :meth:`leg`'s, none of the arguments modified). None when the call is
        refused (as :meth:`__call__`)."""
        nx, ng, na = self.nx, self.ng, int(idx.shape[0])
        n = nx + na
        if x.shape[0] != nx or lam.shape[0] != ng or lu.lu.shape != (n, n) or na > nx:
            return None
        if settings.shape[0] != len(LEG_SETTINGS):
            return None
        buf = self._leg_buffers()
        buf.at = None  # the work arrays no longer hold the last leg's KKT matrix
        buf.x[:] = x
        buf.lam[:] = lam
        buf.rows[:na] = idx
        buf.factors(lu)
        buf.settings[:] = settings
        a = buf.addr
        status = self._newton(
            self._pointers_at,
            nx,
            ng,
            n_eq,
            na,
            a["rows"],
            a["x"],
            a["lam"],
            buf.params(p, 0),
            self._lbg_at,
            a["lu"],
            a["piv"],
            a["settings"],
            max_iter,
            a["iterations"],
            a["g_end"],
            a["out_at"],
            a["wr"],
            a["wi"],
            a["wp"],
        )
        it = int(buf.iterations[0])
        if status in _REASONS:
            return NewtonOutcome(_REASONS[status], None, None, None, it, None, None)
        if status in (_OPENS, _VIOLATED):
            ended = (buf.x.copy(), buf.lam.copy(), buf.g_end.copy())
            return NewtonOutcome(_NEWTON_REASONS[status], *ended, it, None, None)
        if status != 0:
            return None
        outs = buf.outputs(8)
        x_new, lam_new = buf.x.copy(), buf.lam.copy()
        return NewtonOutcome("", x_new, lam_new, None, it, tuple(outs[:5]), tuple(outs[5:]))
