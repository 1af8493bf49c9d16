"""What magchain's compiled kernels share on the Python side.

The kernels (``chord.c``: the chord iteration, prediction, Newton solve and continuation leg;
``descent.c``: the cold descent; ``second_order.c``: the stability test) are compiled into one
library (:func:`magchain.solve.codegen.solver_library`) and call other libraries through
addresses passed to them: the model's CasADi-generated functions (:func:`function_pointers`),
SciPy's LAPACK (:func:`lapack_pointer`) and NumPy's own BLAS (:func:`numpy_blas_pointers`).
Each reports the sizes of its work arrays (:func:`work_sizes`), which every thread has its own
of (:func:`per_thread`). The descent and the test give the Python code's results bit for bit
only as far as NumPy and SciPy were built as their wheels are; :class:`CheckedKernel` checks
that once.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from . import lapack

__all__ = [
    "BLAS_ROUTINES",
    "CheckedKernel",
    "KernelUnavailable",
    "Loads",
    "addresses",
    "function_pointers",
    "lapack_pointer",
    "numpy_blas_pointers",
    "per_thread",
    "work_sizes",
]

T = TypeVar("T")

_FUNCTION_SYMBOLS = ("", "_work", "_sparsity_out", "_checkout", "_release")


class KernelUnavailable(RuntimeError):
    """A compiled kernel cannot be set up (the message says why)."""


def lapack_pointer(name: str) -> int:
    """The address of SciPy's LAPACK routine ``name`` (what its own wrappers call,
    :func:`magchain.solve.lapack.pointer`)."""
    try:
        return lapack.pointer(name)
    except lapack.LapackUnavailable as exc:
        raise KernelUnavailable(str(exc)) from None


BLAS_ROUTINES = ("ddot", "dgemv", "dgemm", "dsyrk")
"""The CBLAS routines the kernels call, in the order of their addresses (``linalg.h``)."""
_BLAS_NAMES = ("scipy_cblas_{}64_", "cblas_{}64_")
"""The names NumPy's BLAS with 64-bit integers exports them under (the scipy-openblas64 of
NumPy's wheels, an ILP64 OpenBLAS)."""


def _numpy_blas_candidates() -> Iterator[str]:
    """The shared libraries that may be NumPy's BLAS, most likely first: the ones its wheels
    bundle, then the ones this process has mapped (Linux) whose name says BLAS."""
    root = Path(np.__file__).resolve().parent
    seen = set()
    for pattern in ("numpy.libs/*blas*", "numpy/.dylibs/*blas*", "numpy/.libs/*blas*"):
        for path in sorted(glob.glob(str(root.parent / pattern))):
            seen.add(path)
            yield path
    try:
        with open("/proc/self/maps") as maps:
            mapped = [line.split()[-1] for line in maps]
    except OSError:
        return
    for path in dict.fromkeys(mapped):
        if "blas" in os.path.basename(path) and path not in seen:
            yield path


@functools.cache
def numpy_blas_pointers() -> tuple[int, ...]:
    """The addresses of NumPy's own ``cblas_ddot``, ``cblas_dgemv``, ``cblas_dgemm`` and
    ``cblas_dsyrk`` (64-bit integers), what ``numpy.matmul`` calls.

    Raises
    ------
    KernelUnavailable
        No library with all four is found.
    """
    for path in _numpy_blas_candidates():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_NAMES:
            try:
                return tuple(
                    int(ctypes.cast(getattr(lib, name.format(r)), ctypes.c_void_p).value or 0)
                    for r in BLAS_ROUTINES
                )
            except AttributeError:
                continue
    raise KernelUnavailable("NumPy's BLAS (cblas_* with 64-bit integers) is not found")


class CheckedKernel:
    """A compiled kernel whose results must be the Python code's bit for bit, where that rests
    on how NumPy and SciPy were built (the compiled descent and second-order test call their
    BLAS and LAPACK as the Python code does): its first result is compared with the Python
    code's (:meth:`same`), and a kernel that differs once is never used again.

    Attributes
    ----------
    verified : bool or None
        Whether its result agreed with the Python one; None before the first comparison.
    """

    verified: bool | None = None

    @staticmethod
    def same(compiled: Any, python: Any) -> bool:
        """Whether two results are the same bit for bit (each kernel says what that means)."""
        raise NotImplementedError

    def checked(self, compiled: Callable[[], T | None], python: Callable[[], T]) -> T:
        """The kernel's result (``compiled()``, None where it refuses the call) once it has
        agreed with the Python code's; until then, and where it refuses or has differed,
        ``python()``, compared with the kernel's where there is one."""
        found = compiled() if self.verified is not False else None
        if found is not None and self.verified:
            return found
        reference = python()
        if found is not None:
            self.verified = self.same(found, reference) and self.verified is not False
        return reference


def addresses(*arrays: NDArray[Any]) -> tuple[int, ...]:
    """The data addresses of ``arrays`` (NumPy's ``ctypes`` attribute costs about 1.5 µs each:
    a kernel takes them once for the arrays it keeps)."""
    return tuple(int(a.ctypes.data) for a in arrays)


class Loads:
    """A kernel's array of a parameter vector, reused while the vector's length stays, and its
    address."""

    def __init__(self) -> None:
        self.array = np.zeros(0)
        self._at = 0

    def put(self, p: NDArray[np.float64]) -> int:
        """``p`` copied into the array (a new one for a new length); its address."""
        p = np.asarray(p, dtype=float)
        if p.shape != self.array.shape:
            self.array = np.zeros(p.shape[0])
            self._at = int(self.array.ctypes.data)
        self.array[:] = p
        return self._at


def function_pointers(library: ctypes.CDLL, *names: str) -> list[int]:
    """The addresses of each CasADi-generated function ``name`` in ``library``: its evaluation,
    work sizes, output sparsity, checkout and release, in that order (what ``chord.c`` and
    ``descent.c`` call it through, ``casadi_call.h``). Raises AttributeError for a missing
    symbol."""
    return [
        int(ctypes.cast(getattr(library, f"{n}{s}"), ctypes.c_void_p).value or 0)
        for n in names
        for s in _FUNCTION_SYMBOLS
    ]


def work_sizes(work: Any, pointers: int, *dims: int) -> tuple[int, int, int]:
    """The sizes of the work arrays (reals, integers, pointers) the C function ``work``
    reports for the problem dimensions ``dims`` (its integer arguments after the pointers)."""
    work.restype = ctypes.c_int
    work.argtypes = [ctypes.c_void_p] + [ctypes.c_int] * len(dims) + [ctypes.c_void_p] * 3
    sizes = (ctypes.c_longlong(), ctypes.c_longlong(), ctypes.c_longlong())
    work(pointers, *dims, *(ctypes.byref(s) for s in sizes))
    return int(sizes[0].value), int(sizes[1].value), int(sizes[2].value)


def per_thread(local: threading.local, name: str, make: Callable[[], T]) -> T:
    """The value ``name`` of this thread in ``local``, made by ``make`` at its first use (a
    kernel's work arrays: one set per thread, so that threads call it at once)."""
    value = getattr(local, name, None)
    if value is None:
        value = make()
        setattr(local, name, value)
    return value
