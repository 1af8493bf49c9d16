"""How solve costs grow with chain length: log-log slopes from ``magchain bench``'s results.csv.

For each model rung asked for (default ``full``, the paper's model with all pairs, and ``k4``,
the banded rung the suite runs up to 100 spheres) and each method, the rows of the ``chain-N``
scenes that succeeded are fitted by least squares in log-log,

    log t = a + b·log n,

for the cold solve (``time_s``), the cold solve per iteration (``time_s / iterations``), the
warm continuation step (``warm_s``) and the solver build (``build_s``); ``b`` is the growth
exponent (t ∝ nᵇ) over the chain lengths that have data. A
method run on fewer than two lengths of a rung gets no fit (it is named under the table).
Prints the table and writes it as Markdown (default ``bench/scaling.md``). Reads only the CSV,
never solves.

Run: ``.venv/bin/python scripts/cost_scaling.py [--csv bench/results.csv] [--out bench/scaling.md]
[--models full k4]``.

With ``--measure [N ...]`` it measures instead (default 5 10 20 50 100 200 spheres, the all-pairs
rung ``full``, the default method interpreted): the chain of the design comparison (0.9 mm N52
spheres in a 0.05 mm skin) in a uniform 10 mT field at 30° from its axis, then turned to 31°.
*Build* is the symbolic model, its Hessian and the solver; *cold* the solve from the straight
chain; *warm* the continuation step (subdivided where a sphere lands more than a quarter
diameter from the tangent prediction). It writes the table, the fitted exponents and the graph
sizes to ``--out`` (default ``bench/cost_scaling.md``).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magchain.outputs import write_text

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODELS = ("full", "k4")
TIMES = ("time_s", "per_iteration", "warm_s", "build_s")
"""The series fitted: cold solve, cold solve per iteration, warm continuation step, solver build
(``per_iteration`` is ``time_s / iterations``, the others are columns of the CSV)."""


@dataclass(frozen=True)
class Fit:
    """The growth of one (model, method) over the chain lengths it was run on.

    Attributes
    ----------
    model, method : str
    sizes : tuple of int
        Chain lengths (spheres) with a successful row, ascending.
    slopes : dict
        Series of :data:`TIMES` -> fitted exponent b (NaN: fewer than two lengths with a
        positive time).
    first, last : dict
        Series -> time in s at the shortest and the longest chain, and ``"iterations"`` ->
        the cold solve's iterations there.
    """

    model: str
    method: str
    sizes: tuple[int, ...]
    slopes: dict[str, float]
    first: dict[str, float]
    last: dict[str, float]


def read_rows(path: Path) -> list[dict[str, str]]:
    """The CSV's rows as dicts of strings."""
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _number(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _series(row: dict[str, str], name: str) -> float:
    if name == "per_iteration":
        its = _number(row.get("iterations", ""))
        return _number(row.get("time_s", "")) / its if its > 0 else math.nan
    return _number(row.get(name, ""))


def loglog_slope(sizes: Sequence[float], times: Sequence[float]) -> float:
    """Least-squares slope of log(times) against log(sizes) (NaN below two valid points)."""
    pts = [
        (math.log(n), math.log(t))
        for n, t in zip(sizes, times, strict=True)
        if n > 0 and math.isfinite(t) and t > 0.0
    ]
    if len({x for x, _ in pts}) < 2:
        return math.nan
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def fits(rows: Iterable[dict[str, str]], models: Sequence[str]) -> list[Fit]:
    """One :class:`Fit` per (model, method) of the ``chain-N`` scenes, models in the order
    given, methods in the order of the CSV."""
    chains = [
        r
        for r in rows
        if r["scene"].startswith("chain-") and r["model"] in models and r["success"] == "True"
    ]
    out = []
    for model in models:
        methods = dict.fromkeys(r["method"] for r in chains if r["model"] == model)
        for method in methods:
            sel = sorted(
                (r for r in chains if r["model"] == model and r["method"] == method),
                key=lambda r: int(r["size"]),
            )
            sizes = [int(r["size"]) for r in sel]
            slopes, first, last = {}, {}, {}
            for col in (*TIMES, "iterations"):
                vals = [_series(r, col) for r in sel]
                slopes[col] = loglog_slope(sizes, vals)
                first[col], last[col] = vals[0], vals[-1]
            out.append(Fit(model, method, tuple(sizes), slopes, first, last))
    return out


def _exp(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{v:.2f}"


def _ms(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{1e3 * v:.3g}"


def _int(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{v:.0f}"


def markdown(table: Sequence[Fit], source: str) -> str:
    """The fits as a Markdown table with a one-paragraph legend."""
    lines = [
        "| model | method | spheres n | cold solve ∝ nᵇ | per iteration ∝ nᵇ | warm step ∝ nᵇ "
        "| build ∝ nᵇ | cold (ms), shortest → longest | cold iterations | warm (ms) |",
        "|---|---|---|---:|---:|---:|---:|---|---|---|",
    ]
    single = [f for f in table if len(f.sizes) < 2]
    for f in table:
        if len(f.sizes) < 2:
            continue
        sizes = ", ".join(str(n) for n in f.sizes)
        lines.append(
            f"| `{f.model}` | {f.method} | {sizes} | {_exp(f.slopes['time_s'])} "
            f"| {_exp(f.slopes['per_iteration'])} | {_exp(f.slopes['warm_s'])} "
            f"| {_exp(f.slopes['build_s'])} "
            f"| {_ms(f.first['time_s'])} → {_ms(f.last['time_s'])} "
            f"| {_int(f.first['iterations'])} → {_int(f.last['iterations'])} "
            f"| {_ms(f.first['warm_s'])} → {_ms(f.last['warm_s'])} |"
        )
    lines += [
        "",
        f"Exponents b of least-squares fits log t = a + b·log n over the successful rows of the "
        f"`chain-N` scenes of `{source}` (design-comparison chains, 0.9 mm spheres, 40 mT at 90°): "
        "*cold solve* `time_s` (median, from straight, stability test included), *per "
        "iteration* `time_s / iterations` (the cold solve's iterations), *warm step* `warm_s` "
        "(median continuation step to 91°), *build* `build_s` (the rung's symbolic model, its "
        "Hessian and the method's solver). Columns to the right: the values at the shortest → "
        "the longest chain. Written by `scripts/cost_scaling.py`; a fit over two or three "
        "lengths is a local exponent, not an asymptote.",
    ]
    if single:
        runs = ", ".join(f"{f.method} (`{f.model}`, n = {f.sizes[0]})" for f in single)
        lines[-1] += f" Run on one length only, no fit: {runs}."
    return "\n".join(lines) + "\n"


MEASURE_SIZES = (5, 10, 20, 50, 100, 200)


def measure_one(n: int) -> dict[str, float]:
    """Build, cold and warm wall times (s) of the default method, interpreted, on ``n`` spheres
    of the design-comparison chain, and the size of its graphs (module doc)."""
    os.environ["MAGCHAIN_COMPILE"] = "off"
    # what a long chain's first solves import (SciPy's sparse and dense linear algebra, a few
    # tenths of a second), imported before the timings: they time the solves, not imports
    import scipy.linalg
    import scipy.sparse.csgraph
    import scipy.sparse.linalg  # noqa: F401

    from magchain.models.base import pack_params
    from magchain.models.factory import build_model
    from magchain.robots import BallChain
    from magchain.scene import Base, Environment, UniformField
    from magchain.solve.codegen import graph_size
    from magchain.solve.continuation import continue_to
    from magchain.solve.forward import model_functions
    from magchain.solve.methods import make_method

    def params(deg: float) -> np.ndarray:
        a = math.radians(deg)
        return pack_params(
            Base(), Environment(field=UniformField(0.01, (math.cos(a), 0, math.sin(a))))
        )

    robot = BallChain.from_remanence(
        n, 0.9e-3, 1.48, skin_youngs_modulus=42.7e3, skin_thickness=0.05e-3
    )
    t0 = time.perf_counter()
    model = build_model(robot)
    t1 = time.perf_counter()
    funcs = model_functions(model)
    t2 = time.perf_counter()
    solver = make_method("newton", model)
    solver.prepare()  # IPOPT's solvers too (otherwise built at their first use)
    t3 = time.perf_counter()
    cold = solver.solve(params(30.0))
    t4 = time.perf_counter()
    warm = continue_to(solver, params(30.0), cold, params(31.0))
    t5 = time.perf_counter()
    return {
        "n": n,
        "model_s": t1 - t0,
        "functions_s": t2 - t1,
        "build_s": t3 - t0,
        "cold_s": t4 - t3,
        "warm_s": t5 - t4,
        "cold_iterations": cold.iterations,
        "cold_status": cold.status,
        "warm_solves": warm.substeps,
        "ok": cold.success and warm.success and cold.stable and warm.stable,
        "kkt_instructions": graph_size(funcs["kkt"]),
    }


SOLVE_SERIES = ("cold_s", "warm_s")
"""The series of :func:`measured_markdown` that only a converged solve measures."""


def measured_markdown(rows: Sequence[dict], header: str) -> str:
    """The measured table and the log-log slopes of build, cold and warm."""
    lines = [
        header,
        "",
        "| spheres n | model (s) | Hessian and functions (s) | build (s) | cold (s) "
        "| cold iterations | warm step (s) | solves / step | KKT graph (instructions) | ok |",
        "|---:|---:|---:|---:|---:|---|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n']} | {r['model_s']:.3g} | {r['functions_s']:.3g} | {r['build_s']:.3g} "
            f"| {r['cold_s']:.3g} | {r['cold_iterations']} ({r['cold_status']}) "
            f"| {r['warm_s']:.3g} | {r['warm_solves']} | {r['kkt_instructions']} "
            f"| {'yes' if r['ok'] else 'NO'} |"
        )
    lines += ["", "| series | exponent b (t ∝ nᵇ), all n | from n = 20 on |", "|---|---:|---:|"]
    for key in ("build_s", "functions_s", "cold_s", "warm_s", "kkt_instructions"):
        # a solve that did not converge (a time bound) says nothing of how its cost grows
        fit = [r for r in rows if r["ok"] or key not in SOLVE_SERIES]
        sizes = [r["n"] for r in fit]
        tail = [(r["n"], r[key]) for r in fit if r["n"] >= 20]
        b_tail = loglog_slope([n for n, _ in tail], [v for _, v in tail]) if tail else math.nan
        b_all = loglog_slope(sizes, [r[key] for r in fit])
        lines.append(f"| {key} | {_exp(b_all)} | {_exp(b_tail)} |")
    failed = [r for r in rows if not r["ok"]]
    if failed:
        which = ", ".join(f"n = {r['n']} ({r['cold_status']})" for r in failed)
        lines += [
            "",
            f"Not converged, and left out of the cold and warm fits: {which}; the build "
            "series take every length.",
        ]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--csv", type=Path, default=ROOT / "bench" / "results.csv")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS), metavar="RUNG")
    ap.add_argument("--measure", nargs="*", type=int, metavar="N", help="measure (module doc)")
    args = ap.parse_args(argv)
    if args.measure is not None:
        sizes = args.measure or list(MEASURE_SIZES)
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        measure_one(3)  # untimed: first calls load libraries and allocate
        rows = []
        for n in sizes:
            rows.append(measure_one(n))
            print(rows[-1], flush=True)
        header = (
            f"Measured by `scripts/cost_scaling.py --measure {' '.join(map(str, sizes))}` in "
            f"{time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores (1-minute load average "
            f"{load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; wall times). The "
            "default method, interpreted, all pairs (`full`): 0.9 mm N52 spheres in a 0.05 mm "
            "skin, uniform 10 mT field at 30° from the axis (cold), then turned to 31° (warm)."
        )
        text = measured_markdown(rows, header)
        print(text, end="")
        write_text(args.out or ROOT / "bench" / "cost_scaling.md", text)
        return 0
    table = fits(read_rows(args.csv), args.models)
    try:
        source = args.csv.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        source = args.csv.name
    text = markdown(table, source)
    print(text, end="")
    write_text(args.out or ROOT / "bench" / "scaling.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
