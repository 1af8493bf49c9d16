"""Benchmark of the forward methods: build, cold solve, continuation step, accuracy, chain length.

    .venv/bin/python scripts/bench_forward.py            # full: about 5 minutes on 2 idle cores
    .venv/bin/python scripts/bench_forward.py --quick    # about 1 minute

Writes ``bench/forward.csv`` (one row per method and load path), ``bench/forward.md`` (the tables
of docs/methods.md) and ``figures/forward_scaling.png`` (time against chain length
per method, log-log). Everything of one table comes from the same run, so its ratios are
meaningful even on a busy machine; the absolute times are not (the script prints the load
average it started with).

The validation chain's methods take turns over ``--passes`` passes (default 3), and each of
their rows keeps its fastest pass: the machine's speed may change by a factor of two from one
minute to the next, and taking turns gives every method the same chances.

The default method ``newton`` is run twice, interpreted (``MAGCHAIN_COMPILE=off``) and compiled
(``newton (compiled)``, where :mod:`magchain.solve.codegen` compiles it): its first compile is
timed in an empty cache directory (the fastest of :data:`COMPILE_TRIES`), and the row's build is
then the start with that cache warm.
The explicit ``*-codegen`` methods, which compile IPOPT's functions too (minutes for the
validation chain), run only when named with ``--methods``.
"""

from __future__ import annotations

import argparse
import io
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path

from magchain.bench.loads import SpeedRow, measure, reference_path, uniform_path, validation_path
from magchain.bench.runner import csv_text
from magchain.bench.timing import machine_reference
from magchain.models.factory import build_model
from magchain.outputs import save_figure, write_text
from magchain.solve.codegen import COMPILE_ENV, NEWTON_FUNCTIONS, cache_dir, graph_size
from magchain.solve.continuation import ContinuationOptions
from magchain.solve.forward import SolverOptions, model_functions
from magchain.solve.methods import METHODS, make_method

ROOT = Path(__file__).resolve().parents[1]
SLOW = {"scipy-slsqp", "scipy-trust-constr", "ipopt-lbfgs"}
EXPLICIT = {"ipopt-codegen", "newton-codegen"}
COMPILED = "newton (compiled)"
VERDICTS = "newton (compiled, verdicts only)"
DESCENT = "newton (compiled, Python descent)"


@dataclass(frozen=True)
class Case:
    """What to measure for one method on one path (``compiled``: the default method's compiled
    path, :data:`COMPILED`; otherwise interpreted; ``verdicts``: continuation steps that need
    only the stability verdicts, ``ContinuationOptions(eigenvalue=False)``, :data:`VERDICTS`;
    ``descent``: cold solves by the Python descent around the compiled functions,
    ``SolverOptions(compiled_descent=False)``, :data:`DESCENT`, the same results as the
    default compiled descent)."""

    method: str
    cold: tuple[float, ...]
    warm: tuple[float, ...]
    repeats: int = 3
    compiled: bool = False
    verdicts: bool = False
    descent: bool = False

    @property
    def label(self) -> str:
        """The row's name."""
        if self.verdicts:
            return VERDICTS
        if self.descent:
            return DESCENT
        return COMPILED if self.compiled else self.method


def _steps(last: int) -> tuple[float, ...]:
    return tuple(float(a) for a in range(last + 1))


def plan(quick: bool, only: set[str] | None = None) -> list[tuple[str, int, list[Case]]]:
    """(family, spheres, cases) to run."""
    cold4 = (0.0, 30.0, 60.0, 90.0)
    if quick:
        v10 = [
            Case("newton", cold4, _steps(90)),
            Case("newton", cold4, _steps(90), compiled=True),
            Case("newton", (), _steps(90), compiled=True, verdicts=True),
            Case("newton", cold4, (), compiled=True, descent=True),
            Case("ipopt", cold4, _steps(90)),
            Case("sqp", cold4, _steps(30)),
            Case("ipopt-lbfgs", cold4, ()),
            Case("scipy-slsqp", cold4, ()),
        ]
        return [("validation", 10, v10), ("uniform", 20, [Case("newton", (30.0,), _steps(10))])]
    v10 = [Case(m, cold4, _steps(90)) for m in METHODS if m not in SLOW | EXPLICIT]
    v10.insert(1, Case("newton", cold4, _steps(90), compiled=True))
    v10.insert(2, Case("newton", (), _steps(90), compiled=True, verdicts=True))
    v10.insert(3, Case("newton", cold4, (), compiled=True, descent=True))
    v10 += [Case(m, cold4, _steps(90)) for m in sorted(EXPLICIT & (only or set()))]
    v10 += [
        Case("ipopt-lbfgs", cold4, _steps(10)),
        Case("scipy-slsqp", cold4, _steps(10)),
        Case("scipy-trust-constr", (30.0,), ()),
    ]
    runs = [("validation", 10, v10)]
    for n, last in ((5, 30), (10, 30), (20, 30), (50, 10)):
        cases = [Case(m, (30.0,), _steps(last)) for m in ("newton", "ipopt")]
        if n <= 10:  # larger graphs are above the size the default method compiles
            cases.insert(1, Case("newton", (30.0,), _steps(last), compiled=True))
        if n <= 20:  # sqp: one cold solve of 50 spheres ran for minutes (dense QPs)
            cases.append(Case("sqp", (30.0,), _steps(last)))
            cases.append(Case("scipy-slsqp", (30.0,), ()))
            cases.append(Case("ipopt-lbfgs", (30.0,), ()))
        runs.append(("uniform", n, cases))
    return runs


COMPILE_TRIES = 2
"""First compiles timed per model (each in an empty cache), the fastest kept: one compile is a
few seconds, long enough for a slow minute of the machine to fall on it alone."""


def first_compile(model) -> tuple[float, str, int]:
    """Build the compiled default method in an empty cache, :data:`COMPILE_TRIES` times: (the
    fastest wall s, its codegen, the compiled functions' instructions,
    :func:`~magchain.solve.codegen.graph_size`). The first build's libraries go into the
    run's cache: compiled once per run."""
    size = sum(graph_size(model_functions(model)[n]) for n in NEWTON_FUNCTIONS)
    times = []
    for attempt in range(COMPILE_TRIES):
        with tempfile.TemporaryDirectory() as tmp:
            secs, solver = _build_in(model, tmp)
            times.append(secs)
            if attempt == 0:
                _keep_libraries(Path(tmp))
    return min(times), solver.codegen, size


def _build_in(model, cache: str) -> tuple[float, object]:
    """The wall time of building the compiled default method with the cache directory
    ``cache`` (compiling now and waiting: ``auto`` would queue larger graphs), and the solver."""
    old = os.environ.get("MAGCHAIN_CACHE_DIR")
    os.environ["MAGCHAIN_CACHE_DIR"] = cache
    os.environ[COMPILE_ENV] = "on"
    try:
        t = time.perf_counter()
        solver = make_method("newton", model)
        return time.perf_counter() - t, solver
    finally:
        os.environ[COMPILE_ENV] = "auto"
        if old is None:
            del os.environ["MAGCHAIN_CACHE_DIR"]
        else:
            os.environ["MAGCHAIN_CACHE_DIR"] = old


def _keep_libraries(built: Path) -> None:
    """The libraries in ``built`` copied into the run's cache, never over one there (this
    process may have mapped it)."""
    cache_dir().mkdir(parents=True, exist_ok=True)
    for lib in built.glob("*.so"):
        dest = cache_dir() / lib.name
        if not dest.exists():
            shutil.copy2(lib, dest.with_suffix(".part"))
            os.replace(dest.with_suffix(".part"), dest)


def _fastest(rows: list[SpeedRow]) -> SpeedRow:
    """One case's passes as one row: the first pass's build (later passes find the compiled
    library loaded in this process already), the fastest cold and warm times, the largest
    error, converged and stable only if every pass was."""

    def low(name: str) -> float:
        vals = [getattr(r, name) for r in rows if math.isfinite(getattr(r, name))]
        return min(vals) if vals else float("nan")

    return replace(
        rows[0],
        build_s=rows[0].build_s,
        cold_ms=low("cold_ms"),
        warm_ms=low("warm_ms"),
        error_m=max(r.error_m for r in rows),
        success=all(r.success for r in rows),
        stable=all(r.stable for r in rows),
        fallbacks=max(r.fallbacks for r in rows),
    )


def run(
    quick: bool, only: set[str] | None, passes: int = 1
) -> tuple[list[SpeedRow], dict[tuple[str, int], float], dict[tuple[str, int], tuple]]:
    rows: list[SpeedRow] = []
    model_build: dict[tuple[str, int], float] = {}
    compiles: dict[tuple[str, int], tuple] = {}
    for family, n, cases in plan(quick, only):
        cases = [c for c in cases if only is None or c.method in only or c.label in only]
        if not cases:
            continue
        scene = ROOT / "problems" / "validation_down.toml"
        path = validation_path(scene, n) if family == "validation" else uniform_path(scene, n)
        t0 = time.perf_counter()
        model = build_model(path.robot)
        model_functions(model)  # the Hessian and KKT functions every method shares
        model_build[(family, n)] = time.perf_counter() - t0
        last = max(max(c.warm, default=0.0) for c in cases)
        angles = sorted({*_steps(int(last)), *(a for c in cases for a in c.cold)})
        ref = dict(zip(angles, reference_path(model, path, angles), strict=True))
        # the validation chain's methods take turns, pass after pass, so that each sees the
        # machine's fast and slow minutes alike; each row keeps its fastest pass
        done: dict[str, list[SpeedRow]] = {c.label: [] for c in cases}
        for k in range(passes if family == "validation" else 1):
            for c in cases:
                t = time.perf_counter()
                repeats = 1 if c.method in SLOW or n > 20 else c.repeats
                os.environ[COMPILE_ENV] = "auto" if c.compiled else "off"
                variant = c.verdicts or c.descent
                if c.compiled and k == 0 and not variant:  # first compile in an empty cache
                    compiles[(family, n)] = first_compile(model)
                continuation = ContinuationOptions(eigenvalue=False) if c.verdicts else None
                options = SolverOptions(compiled_descent=False) if c.descent else None
                row = measure(
                    c.method, model, path, ref, c.cold, c.warm, options=options,
                    repeats=repeats, continuation=continuation,
                )  # fmt: skip
                os.environ[COMPILE_ENV] = "off"
                row = replace(row, method=c.label)
                done[c.label].append(row)
                print(
                    f"{family:10s} n={n:3d} {c.label:19s} build {row.build_s:6.2f} s  "
                    f"cold {row.cold_ms:9.2f} ms  warm {row.warm_ms:8.3f} ms  "
                    f"err {row.error_m:.1e} m  ({time.perf_counter() - t:.1f} s, pass {k + 1})",
                    file=sys.stderr,
                    flush=True,
                )
        rows += [_fastest(done[c.label]) for c in cases]
    return rows, model_build, compiles


def _times(v: float) -> str:
    """A speed-up, or a dash where there is none."""
    return f"{_fmt(v)}×" if math.isfinite(v) else "—"


def _fmt(v: float, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}g}"


def markdown(rows: list[SpeedRow], model_build: dict, header: str, compiles: dict) -> str:
    out = io.StringIO()
    out.write(header)
    if compiles:
        out.write(
            "\nFirst compile of the default method's functions (empty cache; generating, compiling"
            f" and loading the C code; the fastest of {COMPILE_TRIES}), then a start with the cache"
            " warm is the row's build:\n\n"
        )
        for (family, n), (secs, how, size) in sorted(compiles.items()):
            start = next(
                (
                    r.build_s
                    for r in rows
                    if r.family == family and r.spheres == n and r.method == COMPILED
                ),
                float("nan"),
            )
            out.write(
                f"- {family}, {n} spheres: {size} instructions (each kernel once), first compile"
                f" {secs:.2f} s"
                f" ({how}); cached start {1e3 * start:.0f} ms\n"
            )
    val = [r for r in rows if r.family == "validation"]
    if val:
        by = {r.method: r for r in val}
        slsqp = by.get("scipy-slsqp")
        ipopt = by.get("ipopt")
        out.write(
            "\n### Validation chain (10 spheres, magnet on the gimbal path, ψ 0 → 90°)\n\n"
            "Model graph and its Hessian, built once and shared by every method:"
            f" {model_build.get(('validation', 10), float('nan')):.2f} s; build: what each"
            " method adds (its solver instances, compiling for the codegen methods)."
            " Cold: median of solves from the straight chain (ψ = 0, 30, 60, 90° unless"
            " fewer are listed); warm: median continuation step of 1° in ψ; both include the"
            " stability test (trust-constr: ψ = 30° only). Error: largest sphere position"
            " error against IPOPT at tol = 1e-12, over every solve timed.\n\n"
            "| method | build (s) | cold (ms) | cold iters | warm step (ms) | steps |"
            " error (m) | cold speed-up vs SLSQP | warm speed-up vs IPOPT | converged, stable |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|\n"
        )
        for r in val:
            vs_slsqp = slsqp.cold_ms / r.cold_ms if slsqp else float("nan")
            vs_ipopt = ipopt.warm_ms / r.warm_ms if ipopt else float("nan")
            iters = f"{_fmt(r.cold_iterations)} ({r.cold_solves})" if r.cold_solves else "—"
            out.write(
                f"| {r.method} | {_fmt(r.build_s)} | {_fmt(r.cold_ms)} |"
                f" {iters} | {_fmt(r.warm_ms)} |"
                f" {r.warm_steps} | {_fmt(r.error_m, 2)} | {_times(vs_slsqp)} |"
                f" {_times(vs_ipopt)} | {'yes' if r.success and r.stable else 'NO'} |\n"
            )
    uni = [r for r in rows if r.family == "uniform"]
    if uni:
        out.write(
            "\n### Chain length (uniform 10 mT field turned from the axis, gravity)\n\n"
            "Cold at ψ = 30°; warm: median step of 1° (continuation subdivides a step where a"
            " sphere lands more than 0.25 d from the tangent prediction).\n\n"
            "| spheres | method | model + Hessian (s) | build (s) | cold (ms) | warm step (ms) |"
            " solves / step | error (m) |\n|---:|---|---:|---:|---:|---:|---:|---:|\n"
        )
        for r in sorted(uni, key=lambda r: (r.spheres, r.method)):
            out.write(
                f"| {r.spheres} | {r.method} | {_fmt(model_build[('uniform', r.spheres)])} |"
                f" {_fmt(r.build_s)} | {_fmt(r.cold_ms)} | {_fmt(r.warm_ms)} |"
                f" {_fmt(r.warm_solves)} | {_fmt(r.error_m, 2)} |\n"
            )
    return out.getvalue()


def figure(rows: list[SpeedRow], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    uni = [r for r in rows if r.family == "uniform"]
    methods = sorted({r.method for r in uni})
    colours = {m: f"C{i}" for i, m in enumerate(methods)}
    sizes = sorted({r.spheres for r in uni})
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for method in methods:
        rs = sorted((r for r in uni if r.method == method), key=lambda r: r.spheres)
        axes[0].plot(
            [r.spheres for r in rs], [r.cold_ms for r in rs], "o-", c=colours[method], label=method
        )
        warm = [(r.spheres, r.warm_ms) for r in rs if math.isfinite(r.warm_ms)]
        if warm:
            axes[1].plot(*zip(*warm, strict=True), "o-", c=colours[method], label=method)
    titles = ("cold solve from the straight chain", "continuation step of 1° (with subdivisions)")
    for ax, title in zip(axes, titles, strict=True):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.minorticks_off()
        ax.set_xlabel("spheres")
        ax.set_ylabel("wall time (ms)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Forward methods against chain length (uniform 10 mT field, gravity)", fontsize=10)
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a subset, about 1 minute")
    ap.add_argument("--out-dir", type=Path, default=ROOT / "bench", help="CSV and Markdown")
    ap.add_argument("--figure", type=Path, default=ROOT / "figures" / "forward_scaling.png")
    ap.add_argument("--methods", nargs="*", help="only these methods")
    ap.add_argument(
        "--passes",
        type=int,
        default=3,
        help="passes over the validation chain's methods, taking turns (each row: its fastest)",
    )
    args = ap.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    reference = machine_reference()
    t0 = time.perf_counter()
    only = set(args.methods) if args.methods else None
    rows, model_build, compiles = run(args.quick, only, max(args.passes, 1))
    wall = time.perf_counter() - t0
    header = (
        f"Measured by `scripts/bench_forward.py{' --quick' if args.quick else ''}` in"
        f" {wall:.0f} s on {os.cpu_count()} cores (1-minute load average {load:.1f} at the"
        f" start; {reference}; wall times). The validation chain's methods took turns over"
        f" {max(args.passes, 1)} passes; each of its rows gives the fastest pass's cold and warm"
        " times, the first pass's build and the largest error.\n"
    )
    suffix = "_quick" if args.quick else ""
    columns = [f.name for f in fields(SpeedRow)] if rows else []
    text = csv_text(rows, columns, lambda v: f"{v:.6g}" if isinstance(v, float) else v)
    write_text(args.out_dir / f"forward{suffix}.csv", text)
    write_text(args.out_dir / f"forward{suffix}.md", markdown(rows, model_build, header, compiles))
    if any(r.family == "uniform" for r in rows):
        fig_path = args.figure
        if args.quick:
            fig_path = fig_path.with_name(fig_path.stem + "_quick" + fig_path.suffix)
        figure(rows, fig_path)
    print(markdown(rows, model_build, header, compiles))
    return 0 if all(r.success for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
