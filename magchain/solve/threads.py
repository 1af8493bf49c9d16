"""One BLAS thread while solving.

The forward solvers factorize many small dense matrices (tens to a few hundred rows). A threaded
BLAS (OpenBLAS, as numpy and scipy ship it) splits such factorizations across threads, which on a
machine whose cores are busy with other work costs far more than it saves: an LU factorization of
a 150×150 KKT matrix, 0.2 ms on one thread, took 5–50 ms with two threads on the shared 2-core
machine the benchmarks ran on (a continuation step of the 20-sphere chain: 4 ms against 260 ms).

:func:`single_threaded` limits every BLAS library loaded in the process to one thread while a
solve runs and restores the previous limits when the last concurrent solve ends (a reference
count, so that solves in several threads do not undo each other's limit). It uses
``threadpoolctl`` when it is installed and does nothing otherwise: the libraries it found at the
first solve are set directly (OpenBLAS's own ``openblas_set_num_threads``, else threadpoolctl's
``set_num_threads``), not through threadpoolctl's ``limit``, which queries every library again on
each entry (``bench/calls.md``, from ``scripts/bench_calls.py``). SciPy's LAPACK is loaded
before that first look (:func:`magchain.solve.lapack.cython_lapack`): a solve may call it long
after its first, and a BLAS loaded later would keep its threads (and round differently).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

from .lapack import cython_lapack

__all__ = ["single_threaded", "single_threaded_blas"]

try:  # optional: without it solves run with the BLAS's own thread count
    from threadpoolctl import ThreadpoolController
except ImportError:  # pragma: no cover - depends on the environment
    ThreadpoolController = None

_lock = threading.Lock()
_state: dict[str, Any] = {"depth": 0, "restore": [], "blas": None}

F = TypeVar("F", bound=Callable[..., Any])


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Context in which BLAS libraries use one thread (re-entrant and thread-safe)."""
    if ThreadpoolController is None:
        yield
        return
    with _lock:
        if _state["depth"] == 0:
            if _state["blas"] is None:
                cython_lapack()  # SciPy's BLAS, loaded before its first call (module doc)
                found = ThreadpoolController().lib_controllers
                _state["blas"] = [_accessors(lib) for lib in found if lib.user_api == "blas"]
            counts = ((put, get()) for get, put in _state["blas"])
            _state["restore"] = [(put, n) for put, n in counts if n != 1]
            for put, _ in _state["restore"]:
                put(1)
        _state["depth"] += 1
    try:
        yield
    finally:
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                for put, n in _state["restore"]:
                    put(n)
                _state["restore"] = []


def _accessors(lib: Any) -> tuple[Callable[[], int], Callable[[int], Any]]:
    """``(get, set)`` of a BLAS library's thread count: for an OpenBLAS with its own threads,
    its two C functions, looked up once (threadpoolctl looks them up again at every call, 2 µs
    each, ``bench/calls.md``); otherwise threadpoolctl's methods."""
    if getattr(lib, "internal_api", "") == "openblas" and lib.threading_layer == "pthreads":
        try:
            get = lib._get_symbol("openblas_get_num_threads")
            put = lib._get_symbol("openblas_set_num_threads")
        except AttributeError:  # another threadpoolctl
            get = put = None
        if get is not None and put is not None:
            return get, put
    return lib.get_num_threads, lib.set_num_threads


def single_threaded(func: F) -> F:
    """Decorator: run ``func`` inside :func:`single_threaded_blas`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with single_threaded_blas():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
