"""CasADi Functions evaluated straight into NumPy arrays.

Calling a :class:`casadi.Function` from Python converts every argument and result through a
``DM``, which costs more than evaluating a small graph. :class:`DenseCall` binds preallocated
NumPy buffers to the Function's inputs and outputs once (``Function.buffer``) and only triggers the
evaluation on each call.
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
        Every output must be dense (use ``casadi.densify``); inputs are column vectors.

    Notes
    -----
    A call returns copies, shape (r, c) for a matrix output and (r,) for a column vector.
    Each thread gets its own buffers, so an instance can be shared between threads.
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._n_in = [int(function.numel_in(i)) for i in range(function.n_in())]
        self._shapes: list[tuple[int, int]] = []
        for i in range(function.n_out()):
            if not function.sparsity_out(i).is_dense():
                raise ValueError(f"output {i} of {function.name()} is not dense")
            self._shapes.append(tuple(function.size_out(i)))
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
            arr = np.zeros((c, r))  # CasADi stores column-major
            buf.set_res(i, memoryview(arr))
            outs.append((arr, c > 1))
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
        return tuple(o.T.copy() if mat else o.ravel().copy() for o, mat in outs)
