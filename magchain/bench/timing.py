"""Timing of small operations for the benchmark scripts: variants taking turns in one process."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

import numpy as np
from scipy.linalg import lu_factor

__all__ = ["machine_reference", "per_call"]


def per_call(
    variants: Mapping[str, Callable[[], object]], calls: int, rounds: int
) -> dict[str, float]:
    """The fastest round's wall time per call, in µs, of each variant: ``rounds`` rounds, in
    each of which every variant runs ``calls`` times in turn (so that a slow minute of a shared
    machine does not fall on one variant alone)."""
    best = dict.fromkeys(variants, float("inf"))
    for _ in range(rounds):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls)
    return {k: 1e6 * v for k, v in best.items()}


def machine_reference(rounds: int = 5) -> str:
    """How fast this machine is now, for a benchmark's header: the fastest of ``rounds``
    timings of a pure-Python loop (10⁶ additions) and of SciPy's LU of a fixed 72-row matrix
    (the validation chain's KKT matrix size). The same machine has been seen to run both
    twice as slowly from one hour to the next; runs of different days compare through these
    two numbers, not through their absolute times."""
    a = np.random.default_rng(0).random((72, 72)) + 72.0 * np.eye(72)

    def python_loop() -> None:
        total = 0
        for k in range(1_000_000):
            total += k

    def lu() -> None:
        for _ in range(200):
            lu_factor(a, check_finite=False)

    loop = lu_us = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        python_loop()
        t1 = time.perf_counter()
        lu()
        t2 = time.perf_counter()
        loop, lu_us = min(loop, t1 - t0), min(lu_us, (t2 - t1) / 200)
    return (
        f"machine reference: a Python loop of 10⁶ additions {1e3 * loop:.0f} ms,"
        f" SciPy's LU of a 72-row matrix {1e6 * lu_us:.0f} µs"
    )
