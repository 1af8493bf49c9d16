"""CasADi Functions evaluated straight into NumPy arrays.

Calling a :class:`casadi.Function` from Python converts every argument and result through a
``DM``, which costs more than evaluating a small graph. :class:`DenseCall` binds preallocated
NumPy buffers to the Function's inputs and outputs once (``Function.buffer``) and only triggers the
evaluation on each call.

A sparse output (a Hessian or Jacobian of a rod or a long chain, mostly zeros) is evaluated as its
nonzeros and scattered into a dense array here: densifying it in the graph costs one instruction
per zero entry, which made such graphs several times larger (too large to compile) and slower
to interpret. The scatter goes through precomputed flat indices, several times faster than
indexing by row and column (``bench/calls.md``, from ``scripts/bench_calls.py``).

:class:`NamedCall` does the same for a Function called with keyword arguments, such as a QP
solver (``ca.conic``), a fraction of the cost of CasADi's keyword call for the planners' QP
(``bench/calls.md``).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

import casadi as ca
import numpy as np
from numpy.typing import NDArray

__all__ = ["DenseCall", "NamedCall"]


class DenseCall:
    """Evaluate a Function with dense outputs into NumPy arrays.

    Parameters
    ----------
    function : casadi.Function
        Inputs are column vectors; outputs are returned dense (a sparse one scattered from its
        nonzeros).

    Notes
    -----
    A call returns copies, shape (r, c) for a matrix output and (r,) for a column vector.
    Each thread gets its own buffers, so an instance can be shared between threads.
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._n_in = [int(function.numel_in(i)) for i in range(function.n_in())]
        self._shapes: list[tuple[int, int]] = []
        self._scatter: list[NDArray[np.intp] | None] = []
        for i in range(function.n_out()):
            sp = function.sparsity_out(i)
            r, c = function.size_out(i)
            self._shapes.append((r, c))
            if sp.is_dense():
                self._scatter.append(None)
            else:  # where each nonzero goes in the row-major dense array
                rows, cols = sp.get_triplet()
                flat = np.asarray(rows, dtype=np.intp) * c + np.asarray(cols, dtype=np.intp)
                self._scatter.append(flat)
        self._local = threading.local()

    def _bind(self) -> tuple:
        buf, trigger = self.function.buffer()
        args = []
        for i, n in enumerate(self._n_in):
            a = np.zeros(n)
            buf.set_arg(i, memoryview(a))
            args.append(a)
        outs = []
        for i, (r, c) in enumerate(self._shapes):
            where = self._scatter[i]
            if where is None:
                arr = np.zeros((c, r)) if c > 1 else np.zeros(r)  # CasADi stores column-major
                outs.append(arr.T.copy if c > 1 else arr.copy)
            else:
                arr = np.zeros(where.shape[0])  # the nonzeros, column-major order
                outs.append(_scatter(arr, r, c, where))
            buf.set_res(i, memoryview(arr))
        bound = (buf, trigger, args, outs)
        self._local.bound = bound
        return bound

    def __call__(self, *args: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Evaluate at ``args`` (flat arrays of the inputs' sizes)."""
        try:
            _, trigger, bufs, outs = self._local.bound
        except AttributeError:
            _, trigger, bufs, outs = self._bind()
        if len(args) != len(bufs):
            raise TypeError(f"{self.function.name()} takes {len(bufs)} arguments")
        for buf, a in zip(bufs, args, strict=True):
            if type(a) is not np.ndarray or a.ndim != 1:
                a = np.asarray(a, dtype=float).ravel()
            if a.shape != buf.shape:
                raise ValueError(
                    f"{self.function.name()}: argument of size {a.shape[0]}, not {buf.shape[0]}"
                )
            buf[:] = a
        trigger()
        return tuple([out() for out in outs])


def _references(arrays: list[NDArray[np.float64]]) -> list[int]:
    """The reference counts of ``arrays`` as this function sees them."""
    return [sys.getrefcount(a) for a in arrays]


_FREE = _references([np.zeros(1)])[0]
"""What :func:`_references` counts for an array only its list refers to (measured, not
assumed: interpreters count the references of their own frames differently)."""

REUSED_MIN = 1 << 17
"""Entries (1 MiB) from which a sparse output's dense arrays are reused (:func:`_scatter`)."""


def _scatter(
    arr: NDArray[np.float64], r: int, c: int, flat: NDArray[np.intp]
) -> Callable[[], NDArray[np.float64]]:
    """A function returning the nonzeros ``arr`` as a dense array, (r, c) or (r,) for a
    column, each at its row-major index in ``flat``: a new array, or from
    :data:`REUSED_MIN` entries on a read-only view of one of this output's own arrays that no
    earlier result refers to any more.

    The zeros of a sparse output are the same every call, so an array whose nonzeros are
    written again is the new result. Allocating and zeroing a new one each call cost more than
    the evaluation for a long chain's constraint Jacobian (5148 × 594, 24 MB at 100 spheres,
    4.4 of the KKT function's 15.7 ms). Read-only, a result cannot be changed in place, which
    would leave its changes in the next one; a view of it, or a copy of the reference, keeps
    its array from being reused."""
    size, mat = r * c, c > 1
    if size < REUSED_MIN:

        def dense() -> NDArray[np.float64]:
            out = np.zeros(size)
            out[flat] = arr
            return out.reshape(r, c) if mat else out

        return dense
    pool: list[NDArray[np.float64]] = []

    def reused() -> NDArray[np.float64]:
        counts = _references(pool)
        buf = next((b for b, k in zip(pool, counts, strict=True) if k <= _FREE), None)
        if buf is None:
            buf = np.zeros(size)
            pool.append(buf)
        buf[flat] = arr
        out = buf.reshape(r, c) if mat else buf[:]
        out.flags.writeable = False
        return out

    return reused


class NamedCall:
    """Evaluate a Function called by keyword, such as a QP solver, into NumPy arrays.

    ``call(h=..., g=..., a=...)`` sets the named inputs (a matrix in any shape NumPy
    reshapes to the input's, stored column-major as CasADi does), leaves the others at the
    Function's defaults, and returns every output by name, flat (column-major).
    :meth:`stats` is the statistics of the last call in this thread (a Function evaluated
    through its buffers does not update its own ``stats()``).

    Parameters
    ----------
    function : casadi.Function
        Dense inputs and outputs.
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._names = {name: i for i, name in enumerate(function.name_in())}
        n = range(function.n_in())
        self._sizes = [int(function.numel_in(i)) for i in n]
        self._defaults = [float(function.default_in(i)) for i in n]
        self._local = threading.local()

    def _bind(self) -> tuple:
        f = self.function
        buf, trigger = f.buffer()
        args = []
        for i, (size, default) in enumerate(zip(self._sizes, self._defaults, strict=True)):
            a = np.full(size, default)
            buf.set_arg(i, memoryview(a))
            args.append(a)
        outs = {}
        for i, name in enumerate(f.name_out()):
            arr = np.zeros(int(f.numel_out(i)))
            buf.set_res(i, memoryview(arr))
            outs[name] = arr
        bound = (buf, trigger, args, outs, set())
        self._local.bound = bound
        return bound

    def __call__(self, **inputs: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Evaluate with ``inputs`` by name (the others at their defaults); copies of the
        outputs by name."""
        f = self.function
        values = {}
        for name, value in inputs.items():  # all checked before any is written
            i = self._names.get(name)
            if i is None:
                raise TypeError(f"{f.name()} has no input {name!r}")
            a = np.asarray(value, dtype=float).ravel(order="F")
            if a.shape[0] != self._sizes[i]:
                raise ValueError(f"{f.name()}: {name} of size {a.shape[0]}, not {self._sizes[i]}")
            values[i] = a
        bound = getattr(self._local, "bound", None) or self._bind()
        _, trigger, bufs, outs, given = bound
        for i, a in values.items():
            bufs[i][:] = a
        for i in given - values.keys():  # given last time, not now: back to the default
            bufs[i][:] = self._defaults[i]
        given.clear()
        given.update(values)
        trigger()
        return {name: arr.copy() for name, arr in outs.items()}

    def stats(self) -> dict:
        """The solver statistics of this thread's last call (``{}`` before any: its buffers
        are bound at its first call, once the inputs are checked)."""
        bound = getattr(self._local, "bound", None)
        return {} if bound is None else dict(bound[0].stats())
