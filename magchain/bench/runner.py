"""Running the (model, method) grid of the bench suite and writing ``results.csv``.

For each case of :func:`magchain.bench.suite.bench_suite`:

1. the reference: the case's reference rung, IPOPT at ``tol = 1e-12`` (the exact field
   re-sampled to 1e-11 m), cold from straight;
2. for every model rung and method: build the solver (``build_s``), solve cold from straight
   ``repeats`` times (``time_s``, the median), then the warm step — the nearby load from the cold
   solution — ``repeats`` times (``warm_s``, the median); ``error_m`` is the largest sphere (node)
   position error of the cold solution against the reference (for rods, against the reference
   centerline at the same arclength, :func:`shape_error`), ``stable_ok`` whether its
   stability verdict matches the reference's, ``estimated_error`` the model ladder's estimate at
   the solution (:func:`magchain.scenes.fidelity.estimate_rungs`; ball chains only).
   ``reference_ok`` (not a CSV column) whether the case's reference solve converged.

Timings depend on the machine and its load; the CSV records them as measured.
"""

from __future__ import annotations

import csv
import io
import math
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..designs.registry import design_of
from ..models.ball_chain import ChainRung
from ..results import Equilibrium
from ..scenes.fidelity import estimate_rungs
from ..scenes.ladder import MagnetShape, rung_solver
from ..solve.forward import SolverOptions
from ..solve.methods import BASELINES, METHODS
from .suite import COMPILED_METHODS, EXPENSIVE_METHODS, BenchCase

__all__ = [
    "COLUMNS",
    "BenchRow",
    "csv_text",
    "reference_solution",
    "reference_solver",
    "rows_csv",
    "run_case",
    "run_suite",
    "shape_error",
]

COLUMNS = (
    "scene",
    "model",
    "method",
    "time_s",
    "error_m",
    "success",
    "stable_ok",
    "warm_s",
    "build_s",
    "size",
    "iterations",
    "stable",
    "estimated_error",
)
"""Columns of ``results.csv``: the issue's seven first, then magchain's extensions."""

REFERENCE_OPTIONS = SolverOptions(tol=1e-12)
REFERENCE_RESAMPLE_TOL = 1e-11


@dataclass(frozen=True)
class BenchRow:
    """One (scene, model, method) measurement (see the module doc; NaN where undefined)."""

    scene: str
    model: str
    method: str
    time_s: float
    error_m: float
    success: bool
    stable_ok: bool
    warm_s: float
    build_s: float
    size: int
    iterations: int
    stable: bool
    estimated_error: float
    reference_ok: bool = True


def reference_solver(robot: Any, rung: str, magnet: MagnetShape) -> Any:
    """IPOPT at ``tol = 1e-12`` on ``rung`` (the exact field re-sampled to 1e-11 m)."""
    return rung_solver(
        robot, rung, "ipopt", magnet, REFERENCE_OPTIONS, resample_tol=REFERENCE_RESAMPLE_TOL
    )


def reference_solution(case: BenchCase) -> Equilibrium | None:
    """The case's reference equilibrium (None when it has no reference)."""
    if case.reference is None:
        return None
    return reference_solver(case.robot, case.reference, case.magnet).solve(case.params)


def shape_error(eq: Equilibrium, ref: Equilibrium) -> float:
    """Largest distance in m between the spheres (nodes) of ``eq`` and the reference.

    When the two have different numbers of nodes (rods at different segment counts), each node
    of ``eq`` is compared with the reference centerline at the same arclength from the base.
    """
    a, b = np.asarray(eq.positions, float), np.asarray(ref.positions, float)
    if a.shape == b.shape:
        return float(np.max(np.linalg.norm(a - b, axis=1)))
    sa = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(a, axis=0), axis=1))])
    sb = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(b, axis=0), axis=1))])
    on_ref = np.column_stack([np.interp(sa, sb, b[:, k]) for k in range(3)])
    return float(np.max(np.linalg.norm(a - on_ref, axis=1)))


def _estimate(case: BenchCase, solver: Any, eq: Equilibrium, model: str) -> float:
    if not design_of(case.robot).rung_ladder or not eq.success:
        return math.nan
    rung = ChainRung.parse(model)
    return estimate_rungs(case.robot, solver, eq, case.params, [rung], case.magnet)[rung.name]


def run_case(
    case: BenchCase,
    methods: Sequence[str],
    repeats: int = 3,
    progress: Callable[[str], None] | None = None,
) -> list[BenchRow]:
    """Every (model, method) row of one case (module doc)."""
    ref = reference_solution(case)
    rows: list[BenchRow] = []
    for model in case.models:
        for method in methods:
            if case.methods is not None and method not in case.methods:
                continue
            if method in EXPENSIVE_METHODS and model not in case.expensive:
                continue
            if method in COMPILED_METHODS and model not in case.compiled:
                continue
            t0 = time.perf_counter()
            solver = rung_solver(case.robot, model, method, case.magnet)
            build = time.perf_counter() - t0
            reps = 1 if method in BASELINES else max(1, repeats)
            cold_times, warm_times = [], []
            for _ in range(reps):
                t0 = time.perf_counter()
                eq = solver.solve(case.params)
                cold_times.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                warm = solver.solve(case.warm_params, eq.x, eq.lam_g)
                warm_times.append(time.perf_counter() - t0)
            error = shape_error(eq, ref) if (ref is not None and eq.success) else math.nan
            rows.append(
                BenchRow(
                    scene=case.name,
                    model=model,
                    method=method,
                    time_s=statistics.median(cold_times),
                    error_m=error,
                    success=bool(eq.success and warm.success),
                    stable_ok=bool(ref is not None and eq.stable == ref.stable),
                    warm_s=statistics.median(warm_times),
                    build_s=build,
                    size=case.size,
                    iterations=int(eq.iterations),
                    stable=bool(eq.stable),
                    estimated_error=_estimate(case, solver, eq, model),
                    reference_ok=ref is None or bool(ref.success),
                )
            )
            if progress is not None:
                r = rows[-1]
                progress(
                    f"{case.name:18s} {model:14s} {method:19s} cold {1e3 * r.time_s:9.2f} ms  "
                    f"warm {1e3 * r.warm_s:8.2f} ms  error {r.error_m:9.3g} m"
                )
    return rows


def run_suite(
    cases: Iterable[BenchCase],
    methods: Sequence[str] | None = None,
    repeats: int = 3,
    progress: Callable[[str], None] | None = None,
) -> list[BenchRow]:
    """:func:`run_case` over ``cases`` (``methods``: default every registered one)."""
    names = list(METHODS) if methods is None else list(methods)
    rows: list[BenchRow] = []
    for case in cases:
        rows += run_case(case, names, repeats, progress)
    return rows


def csv_text(rows: Iterable[Any], columns: Sequence[str], cell: Callable[[Any], Any]) -> str:
    """CSV text: a header of ``columns``, then per row its attributes of those names, each
    through ``cell`` (None is written as empty)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([cell(getattr(r, k)) for k in columns] for r in rows)
    return buf.getvalue()


def rows_csv(rows: Iterable[BenchRow]) -> str:
    """The rows as CSV text with the :data:`COLUMNS` header (NaN written as empty, an
    infinite estimate as ``inf``)."""

    def cell(v: Any) -> Any:
        return ("" if math.isnan(v) else f"{v:.6g}") if isinstance(v, float) else v

    return csv_text(rows, COLUMNS, cell)
