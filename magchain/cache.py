"""One helper for the values magchain builds once and reuses: CasADi functions, solvers,
sensitivities, QPs, per model, per robot or per problem size.

:class:`BuildCache` keeps a value per key (:meth:`BuildCache.get`) or per live object and key
(:meth:`BuildCache.of`: keyed by the object's identity, dropped when the object is garbage
collected, so an identity never stands for another object). Building runs outside the lock:
two threads asking for the same missing value may both build it; the first stored wins.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

__all__ = ["BuildCache"]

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
