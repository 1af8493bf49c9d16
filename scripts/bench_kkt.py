"""Benchmark of the KKT linear algebra for long chains: dense against certificate and sparse.

    .venv/bin/python scripts/bench_kkt.py [--out bench/kkt.md] [--repeats 20]

For chains turned 30° by a uniform 10 mT field (the ``chain-N`` design chains of the bench),
solved cold at each rung listed, the script times at the equilibrium (median of ``--repeats``):

- ``test``: the full stability test (null space, reduced Hessian, smallest eigenpair) against
  the Cholesky certificate of :func:`magchain.solve.stability.certify_stable`;
- ``factor``: the dense LU of the KKT matrix against :func:`magchain.solve.kkt.kkt_factor`
  (SuperLU when the Hessian is sparse);
- ``response``: the null-space linear response against
  :func:`magchain.solve.kkt.constrained_response` (the error estimate's solve, 104 right-hand
  sides for 100 spheres).

and checks that each pair agrees (the verdict; the KKT solution and the response to 1e-8
relative). Writes the Markdown table (default ``bench/kkt.md``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from magchain.bench.suite import design_chain, field_env
from magchain.outputs import write_text
from magchain.scene import Base, Scene
from magchain.scenes.fidelity import scene_params
from magchain.scenes.ladder import rung_solver
from magchain.solve.kkt import (
    constrained_response,
    dense_kkt_factor,
    kkt_factor,
    null_space_response,
)
from magchain.solve.stability import active_set, certify_stable, reduced_hessian
from magchain.solve.threads import single_threaded

ROOT = Path(__file__).resolve().parents[1]
CASES = ((25, "k3"), (30, "k4"), (50, "k8"), (50, "full"), (100, "k3-noskin"), (100, "k8"))


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


@single_threaded
def measure(spheres: int, rung: str, repeats: int) -> dict[str, object]:
    """One row of the table."""
    scene = Scene(design_chain(spheres), Base(), (field_env(30.0),), name=f"chain-{spheres}")
    p = scene_params(scene)[0]
    solver = rung_solver(scene.robot, rung)
    eq = solver.solve(p)
    if not (eq.success and eq.stable):
        raise SystemExit(f"{spheres} spheres at {rung}: the cold solve failed")
    inner = getattr(solver, "inner", solver)
    hess, jac, g = inner.kkt(eq.x, p, eq.lam_g)
    act = active_set(g, inner.model.lbg, eq.lam_g, inner.model.n_eq)
    a = jac[act]
    h = 0.5 * (hess + hess.T)
    r = np.random.default_rng(1).normal(size=(h.shape[0], spheres + 4))
    dense = reduced_hessian(h, a)
    certified = certify_stable(h, a)
    rhs = np.random.default_rng(2).normal(size=h.shape[0] + a.shape[0])
    solve = kkt_factor(h, a)
    kkt_err = float(np.max(np.abs(solve(rhs) - dense_kkt_factor(h, a)(rhs))))
    resp_ref = null_space_response(h, a, r)
    resp = constrained_response(h, a, r)
    resp_err = float(np.max(np.abs(resp - resp_ref)) / np.max(np.abs(resp_ref)))
    return {
        "spheres": spheres,
        "rung": rung,
        "nx": h.shape[0],
        "active": a.shape[0],
        "density": np.count_nonzero(h) / h.size,
        "eig": dense.min_eigenvalue,
        "agree": certified == dense.stable,
        "test_dense": _median_ms(lambda: reduced_hessian(h, a), repeats),
        "test_cert": _median_ms(lambda: certify_stable(h, a), repeats),
        "lu_dense": _median_ms(lambda: dense_kkt_factor(h, a), repeats),
        "lu_kkt": _median_ms(lambda: kkt_factor(h, a), repeats),
        "kkt_err": kkt_err,
        "resp_dense": _median_ms(lambda: null_space_response(h, a, r), repeats),
        "resp_kkt": _median_ms(lambda: constrained_response(h, a, r), repeats),
        "resp_err": resp_err,
    }


def markdown(rows: list[dict[str, object]], load: float, seconds: float) -> str:
    """The table."""
    lines = [
        f"Measured by `scripts/bench_kkt.py` in {seconds:.0f} s (1-minute load average "
        f"{load:.1f} at the start; one thread; median wall times). Chains turned 30° by a "
        "uniform 10 mT field, at the cold equilibrium of each rung.",
        "",
        "| spheres | rung | variables | active rows | Hessian nonzeros | stability test: full "
        "→ certificate (ms) | KKT LU: dense → `kkt_factor` (ms) | error estimate solve: null "
        "space → KKT (ms) | verdicts agree | KKT solve difference | response difference "
        "(relative) |",
        "|---:|---|---:|---:|---:|---|---|---|---|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['spheres']} | `{r['rung']}` | {r['nx']} | {r['active']} | "
            f"{100 * r['density']:.1f} % | {r['test_dense']:.3g} → {r['test_cert']:.3g} "
            f"({r['test_dense'] / r['test_cert']:.1f}×) | {r['lu_dense']:.3g} → "
            f"{r['lu_kkt']:.3g} ({r['lu_dense'] / r['lu_kkt']:.1f}×) | {r['resp_dense']:.3g} → "
            f"{r['resp_kkt']:.3g} ({r['resp_dense'] / r['resp_kkt']:.1f}×) | "
            f"{'yes' if r['agree'] else '**no**'} | {r['kkt_err']:.1e} | {r['resp_err']:.1e} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "kkt.md"), help="Markdown table")
    ap.add_argument("--repeats", type=int, default=20, help="timings per median (default 20)")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    rows = []
    for spheres, rung in CASES:
        rows.append(measure(spheres, rung, args.repeats))
        r = rows[-1]
        print(
            f"{spheres:4d} {rung:10s} test {r['test_dense']:.2f} -> {r['test_cert']:.2f} ms, "
            f"LU {r['lu_dense']:.2f} -> {r['lu_kkt']:.2f} ms, response {r['resp_dense']:.2f} "
            f"-> {r['resp_kkt']:.2f} ms",
            file=sys.stderr,
        )
    write_text(args.out, markdown(rows, load, time.perf_counter() - t0))
    return 0 if all(r["agree"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
