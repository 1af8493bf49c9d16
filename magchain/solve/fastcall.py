"""CasADi Functions evaluated straight into NumPy arrays.

Calling a :class:`casadi.Function` from Python converts every argument and result through a
``DM``, which costs more than evaluating a small graph. :class:`DenseCall` binds preallocated
NumPy buffers to the Function's inputs and outputs once (``Function.buffer``) and only triggers the
evaluation on each call.

A sparse output (a Hessian or Jacobian of a rod or a long chain, mostly zeros) is evaluated as its
nonzeros and scattered into a dense array here: densifying it in the graph costs one instruction
per zero entry, which made such graphs several times larger (too large to compile) and slower
to interpret.
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np
from numpy.typing import NDArray

__all__ = ["DenseCall"]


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
        self._scatter: list[tuple[NDArray[np.intp], NDArray[np.intp]] | None] = []
        for i in range(function.n_out()):
            sp = function.sparsity_out(i)
            self._shapes.append(tuple(function.size_out(i)))
            if sp.is_dense():
                self._scatter.append(None)
            else:
                rows, cols = sp.get_triplet()
                self._scatter.append(
                    (np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp))
                )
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
                arr = np.zeros((c, r))  # CasADi stores column-major
                outs.append((arr, c > 1, None))
            else:
                arr = np.zeros(where[0].shape[0])  # the nonzeros, column-major order
                outs.append((arr, c > 1, (r, c, *where)))
            buf.set_res(i, memoryview(arr))
        bound = (buf, trigger, args, outs)
        self._local.bound = bound
        return bound

    def __call__(self, *args: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Evaluate at ``args`` (flat arrays of the inputs' sizes)."""
        bound = getattr(self._local, "bound", None) or self._bind()
        _, trigger, bufs, outs = bound
        if len(args) != len(bufs):
            raise TypeError(f"{self.function.name()} takes {len(bufs)} arguments")
        for buf, a in zip(bufs, args, strict=True):
            a = np.asarray(a, dtype=float).ravel()
            if a.shape[0] != buf.shape[0]:
                raise ValueError(
                    f"{self.function.name()}: argument of size {a.shape[0]}, not {buf.shape[0]}"
                )
            buf[:] = a
        trigger()
        return tuple(_dense(o, mat, where) for o, mat, where in outs)


def _dense(
    arr: NDArray[np.float64],
    mat: bool,
    where: tuple[int, int, NDArray[np.intp], NDArray[np.intp]] | None,
) -> NDArray[np.float64]:
    if where is None:
        return arr.T.copy() if mat else arr.ravel().copy()
    r, c, rows, cols = where
    out = np.zeros((r, c))
    out[rows, cols] = arr
    return out if mat else out.ravel()
