"""What the C compiler's optimization level buys: the validation chain compiled at each level.

    .venv/bin/python scripts/bench_opt_levels.py                  # -O0 -Og -O1, about 2 minutes
    .venv/bin/python scripts/bench_opt_levels.py --levels -O0 -Og

For each level the default method's functions of the validation chain (``problems/
validation_down.toml``, the magnet on the gimbal path of :func:`magchain.bench.loads.
validation_path`) are compiled in an empty cache directory (each function one object file, in
parallel, :mod:`magchain.solve.codegen`), timed, and loaded into one solver per level. The
solvers then take turns in one process: a pass of 90 continuation steps of 1° and 12 cold
solves each, ``--rounds`` times, so that every level sees the same machine. Reported: the
first compile, and the fastest and median pass's median warm step and median cold solve.
Writes ``bench/opt_levels.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from magchain.bench.loads import validation_path
from magchain.models.factory import build_model
from magchain.outputs import write_text
from magchain.solve import codegen
from magchain.solve.continuation import continue_to
from magchain.solve.forward import model_functions
from magchain.solve.methods import make_method

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "problems" / "validation_down.toml"


def _compiled(model, level: str) -> tuple[object, float]:
    """The default method with its functions compiled at ``level`` in an empty cache (the
    solver, the compile's wall time in s)."""
    default = codegen.OPT_LEVEL
    codegen.OPT_LEVEL = level
    os.environ[codegen.COMPILE_ENV] = "on"
    try:
        t = time.perf_counter()
        solver = make_method("newton", model)
        secs = time.perf_counter() - t
    finally:
        codegen.OPT_LEVEL = default
    if solver.codegen != "compiled":
        raise SystemExit(f"{level}: not compiled ({solver.codegen})")
    return solver, secs


def _pass(solver, params: list[np.ndarray]) -> tuple[float, float]:
    """Median warm step and median cold solve (ms) of one pass."""
    eq = solver.solve(params[0])
    warm = []
    for a in range(90):
        t = time.perf_counter()
        eq = continue_to(solver, params[a], eq, params[a + 1])
        warm.append(time.perf_counter() - t)
    cold = []
    for a in (0, 30, 60, 90):
        for _ in range(3):
            t = time.perf_counter()
            solver.solve(params[a])
            cold.append(time.perf_counter() - t)
    return 1e3 * float(np.median(warm)), 1e3 * float(np.median(cold))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", nargs="+", default=["-O0", "-Og", "-O1"])
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--out", default=str(ROOT / "bench" / "opt_levels.md"))
    args = ap.parse_args()
    if codegen.compiler() is None:
        raise SystemExit("no C compiler")
    load = os.getloadavg()[0]
    path = validation_path(SCENE)
    model = build_model(path.robot)
    funcs = [model_functions(model)[n] for n in codegen.NEWTON_FUNCTIONS]
    sizes = ", ".join(f"{f.name()} {codegen.graph_size(f)}" for f in funcs)
    params = [path.params(float(a)) for a in range(91)]
    solvers, compile_s = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MAGCHAIN_CACHE_DIR"] = tmp
        for level in args.levels:
            solvers[level], compile_s[level] = _compiled(model, level)
            print(f"{level}: first compile {compile_s[level]:.2f} s")
        runs: dict[str, list[tuple[float, float]]] = {k: [] for k in solvers}
        for r in range(args.rounds):
            for level, solver in solvers.items():
                runs[level].append(_pass(solver, params))
            print(f"round {r + 1}/{args.rounds}")
    lines = [
        f"Measured by `scripts/bench_opt_levels.py` on {os.cpu_count()} cores (1-minute load "
        f"average {load:.1f} at the start; wall times). The validation chain's functions "
        f"({sizes} instructions, each kernel once), compiled at each level; the solvers took "
        f"turns, {args.rounds} passes each of 90 continuation steps of 1° and 12 cold solves.",
        "",
        "| level | first compile (s) | warm step, fastest / median pass (ms) "
        "| cold solve, fastest / median pass (ms) |",
        "|---|---:|---:|---:|",
    ]
    for level, rs in runs.items():
        w, c = np.array([r[0] for r in rs]), np.array([r[1] for r in rs])
        lines.append(
            f"| `{level}` | {compile_s[level]:.2f} | {w.min():.3f} / {np.median(w):.3f} "
            f"| {c.min():.2f} / {np.median(c):.2f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    write_text(args.out, text)


if __name__ == "__main__":
    main()
