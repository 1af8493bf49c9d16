"""Timing of small operations for the benchmark scripts: variants taking turns in one process."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

__all__ = ["per_call"]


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
