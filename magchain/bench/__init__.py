"""``magchain bench``: speed against accuracy over the model and method ladders, and where
methods fail (:mod:`.suite`, :mod:`.runner`, :mod:`.charts`, :mod:`.failures`, :mod:`.auto`)."""

from .failures import HardCase, HardOutcome, failure_cases, run_failures
from .runner import COLUMNS, BenchRow, run_case, run_suite
from .suite import BenchCase, bench_suite

__all__ = [
    "COLUMNS",
    "BenchCase",
    "BenchRow",
    "HardCase",
    "HardOutcome",
    "bench_suite",
    "failure_cases",
    "run_case",
    "run_failures",
    "run_suite",
]
