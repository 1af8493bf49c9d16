"""The build-once cache: a value per key or per live object, built once, forgotten with its
object."""

from __future__ import annotations

import gc
import threading

from magchain.cache import BuildCache


class _Owner:
    pass


def test_a_value_is_built_once_per_key():
    cache: BuildCache[list[int]] = BuildCache()
    calls = []

    def build() -> list[int]:
        calls.append(1)
        return [len(calls)]

    first = cache.get(("a", 1), build)
    assert cache.get(("a", 1), build) is first
    assert cache.get(("a", 2), build) is not first
    assert len(calls) == 2 and len(cache) == 2


def test_a_value_per_object_is_forgotten_with_the_object():
    cache: BuildCache[str] = BuildCache()
    owner = _Owner()
    assert cache.of(owner, lambda: "x", 3) == "x"
    assert cache.of(owner, lambda: "y", 3) == "x"  # built once
    assert cache.of(owner, lambda: "z", 4) == "z"  # another key of the same object
    other = _Owner()
    assert cache.of(other, lambda: "w", 3) == "w"  # another object, same key
    assert len(cache) == 3
    del owner
    gc.collect()
    assert len(cache) == 1


def test_concurrent_builders_agree_on_one_value():
    cache: BuildCache[object] = BuildCache()
    barrier = threading.Barrier(4)
    seen = []

    def work() -> None:
        barrier.wait()
        seen.append(cache.get("k", object))

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({id(v) for v in seen}) == 1


def test_same_bits_reuses_only_what_array_equal_would():
    """The kept-value test: equal bits only (never a reuse array_equal would refuse), shape and
    type included; lists and mixed inputs fall back to array_equal."""
    import numpy as np

    from magchain.cache import same_bits

    x = np.linspace(-1.0, 1.0, 7)
    assert same_bits(x, x.copy())
    y = x.copy()
    y[3] = np.nextafter(y[3], 1.0)  # one ulp
    assert not same_bits(x, y)
    assert not same_bits(np.zeros(3), -np.zeros(3))  # equal values, other bits: computed anew
    assert not same_bits(x, x.reshape(7, 1))
    assert not same_bits(np.arange(3), np.arange(3.0))
    nan = np.array([np.nan, 1.0])
    assert same_bits(nan, nan.copy())  # the same input: a function gives what it gave
    assert same_bits([1.0, 2.0], np.array([1.0, 2.0]))
    assert not same_bits([1.0, 2.0], np.array([1.0, 3.0]))
