"""Build cost of the constraint Jacobian of an all-pairs chain: differentiated against assembled.

    .venv/bin/python scripts/bench_build.py                  # 10 … 100 spheres, about a minute
    .venv/bin/python scripts/bench_build.py --spheres 10 30

For each chain length (the validation chain's spheres, ``problems/validation_down.toml``, all
pairs) the symbolic ∂g/∂x is built twice, by ``casadi.jacobian(g, x)`` and from the constraint
kernels (:func:`magchain.models.assembly.constraint_jacobian`), each ``--repeats`` times (the
fastest is reported); both are then evaluated at a random point and compared entry by entry.
:data:`magchain.models.ball_chain.KERNEL_JACOBIAN_MIN_ROWS` is where the second takes over.
Writes ``bench/build.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

from magchain.models import ball_chain
from magchain.models.ball_chain import KERNEL_JACOBIAN_MIN_ROWS, build_ball_chain
from magchain.outputs import write_text
from magchain.scene_io import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "problems" / "validation_down.toml"


def _fastest(build, repeats: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = build()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spheres", type=int, nargs="+", default=[10, 20, 30, 50, 100])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "build.md"))
    args = ap.parse_args()
    robot = load_scene(SCENE).robot
    rows = []
    for n in args.spheres:
        m = build_ball_chain(replace(robot, spheres=n))
        t_ad, j_ad = _fastest(lambda m=m: ca.jacobian(m.g, m.x), args.repeats)
        # assembled whatever the threshold (the model reads it when asked)
        saved, ball_chain.KERNEL_JACOBIAN_MIN_ROWS = ball_chain.KERNEL_JACOBIAN_MIN_ROWS, 0
        try:
            t_k, j_k = _fastest(m.kernel_jacobian, args.repeats)
        finally:
            ball_chain.KERNEL_JACOBIAN_MIN_ROWS = saved
        f = ca.Function("j", [m.x, m.p], [j_k, j_ad])
        rng = np.random.default_rng(n)
        a, b = f(rng.normal(size=m.nx), rng.normal(size=m.p.numel()))
        same = j_k.sparsity() == j_ad.sparsity() and np.array_equal(
            np.asarray(a.nonzeros()), np.asarray(b.nonzeros())
        )
        rows.append((n, int(m.g.numel()), int(j_ad.nnz()), t_ad, t_k, same))
        print(
            f"{n:4d} spheres  {m.g.numel():5d} rows  differentiated {t_ad:.3f} s  "
            f"assembled {t_k:.3f} s  identical {same}"
        )
    lines = [
        "| spheres | constraint rows | nonzeros | `ca.jacobian(g, x)` (s) | assembled (s) "
        "| the same entries, bit for bit |",
        "|---:|---:|---:|---:|---:|---|",
    ]
    for n, ng, nnz, t_ad, t_k, same in rows:
        lines.append(f"| {n} | {ng} | {nnz} | {t_ad:.3f} | {t_k:.3f} | {'yes' if same else 'NO'} |")
    lines += [
        "",
        f"Fastest of {args.repeats} builds of the symbolic ∂g/∂x of the validation chain's "
        "spheres with all pairs (`scripts/bench_build.py`). The model assembles it from the "
        f"constraint kernels from {KERNEL_JACOBIAN_MIN_ROWS} rows on "
        "(`KERNEL_JACOBIAN_MIN_ROWS`), and differentiates g below.",
        "",
    ]
    write_text(args.out, "\n".join(lines))


if __name__ == "__main__":
    main()
