"""One helper for the values magchain builds once and reuses: CasADi functions, solvers,
sensitivities, QPs, per model, per robot or per problem size.

:class:`BuildCache` keeps a value per key (:meth:`BuildCache.get`) or per live object and key
(:meth:`BuildCache.of`: keyed by the object's identity, dropped when the object is garbage
collected, so an identity never stands for another object). Building runs outside the lock:
two threads asking for the same missing value may both build it; the first stored wins.
:func:`same_bits` is the test of a value kept for the arrays it was computed at.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Hashable
from typing import Any, Generic, TypeVar

import numpy as np

__all__ = ["BuildCache", "same_bits"]

V = TypeVar("V")


class BuildCache(Generic[V]):
    """Values built on first use and kept (thread-safe)."""

    def __init__(self) -> None:
        self._items: dict[Hashable, V] = {}
        self._lock = threading.Lock()

    def get(self, key: Hashable, build: Callable[[], V]) -> V:
        """The value under ``key``, ``build()`` on first use."""
        with self._lock:
            if key in self._items:
                return self._items[key]
        value = build()
        with self._lock:
            return self._items.setdefault(key, value)

    def of(self, owner: object, build: Callable[[], V], *key: Hashable) -> V:
        """The value for the object ``owner`` (by identity) and ``key``, ``build()`` on first
        use; forgotten when ``owner`` is garbage collected."""
        full = (id(owner), *key)
        with self._lock:
            if full in self._items:
                return self._items[full]
        value = build()
        with self._lock:
            stored = self._items.setdefault(full, value)
        if stored is value:
            weakref.finalize(owner, self._forget, full)
        return stored

    def _forget(self, key: Hashable) -> None:
        with self._lock:
            self._items.pop(key, None)

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


def same_bits(a: Any, b: Any) -> bool:
    """Whether ``a`` and ``b`` are arrays of the same shape, type and bits: the test of a kept
    value computed at ``a`` for reuse at ``b``, ten times faster than ``numpy.array_equal`` on
    the short vectors of a solve. It is stricter (-0.0 and 0.0 differ), so it never reuses a
    value ``array_equal`` would not; it takes equal the bits of a NaN, at which a function
    gives what it gave before. Anything but two ndarrays is compared by ``array_equal``."""
    if type(a) is np.ndarray and type(b) is np.ndarray:
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    return bool(np.array_equal(a, b))
