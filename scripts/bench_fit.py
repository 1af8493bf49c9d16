"""Benchmark of the fit: the shipped two-parameter fit of the eight validation shapes, with the
Jacobian from implicit-function sensitivities against a finite-difference least squares of the
same problem in the same run.

    python scripts/bench_fit.py [--out bench/fit.md]

Both fits solve problems/validation_fit.toml against problems/validation_measured.csv for the
skin wall and the magnet's remanence, from the scene's values, with the same residuals, bounds,
trust-region reflective least squares (scipy) and continuation from the best evaluation so far;
the finite-difference one lets scipy difference the residuals (``jac="2-point"``, relative step
1e-6: each Jacobian is two more sweeps over the eight steps). The work unit, a *forward sweep*,
is the first evaluation: the scene solved step by step from the straight chain as ``magchain
solve`` would, shared by both fits (solved once, before the timing, for each).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.optimize

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from magchain.fitting.estimate import RESIDUAL_SCALE, FitProblem, estimate  # noqa: E402
from magchain.fitting.measured import read_measured  # noqa: E402
from magchain.outputs import write_text  # noqa: E402
from magchain.scene_io import load_scene, parse_fit  # noqa: E402

PARAMS = {
    "robot.skin_thickness": {"lower": 0.2e-3, "upper": 1.0e-3},
    "magnet.remanence": {"lower": 1.2, "upper": 1.6},
}


def problem():
    scene = load_scene(ROOT / "problems" / "validation_fit.toml")
    lines = read_measured(scene.fit.measured, len(scene.steps))
    bounds = parse_fit({"parameters": PARAMS}).parameters
    return FitProblem(replace(scene, fit=None), lines, bounds)


def first_sweep(pr):
    t0 = time.perf_counter()
    sw = pr.sweep(pr.map.start)
    return time.perf_counter() - t0, pr.forward_solves, sw


def ift_fit():
    pr = problem()
    t_first, solves_first, _ = first_sweep(pr)
    t0 = time.perf_counter()
    res = estimate(pr)
    return pr, res, t_first, solves_first, time.perf_counter() - t0


def fd_fit():
    pr = problem()
    t_first, solves_first, _ = first_sweep(pr)
    pm = pr.map
    scale = (pm.upper - pm.lower) / 2.0

    def fun(z):
        sw = pr.sweep(np.clip(pm.start + scale * z, pm.lower, pm.upper))
        return sw.residual / RESIDUAL_SCALE if sw.ok else np.full(sw.residual.shape, np.inf)

    t0 = time.perf_counter()
    ls = scipy.optimize.least_squares(
        fun,
        np.zeros(pm.size),
        jac="2-point",
        diff_step=1e-6,
        bounds=((pm.lower - pm.start) / scale, (pm.upper - pm.start) / scale),
        method="trf",
        xtol=1e-10,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=40,
    )
    elapsed = time.perf_counter() - t0
    theta = np.clip(pm.start + scale * ls.x, pm.lower, pm.upper)
    return pr, ls, theta, t_first, solves_first, elapsed


def command_line_fit() -> tuple[float, dict]:
    """Wall time and JSON of ``magchain fit`` on the shipped example, in a new process."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fit.json"
        cmd = [sys.executable, "-m", "magchain.cli", "fit", "problems/validation_fit.toml"]
        env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
        t0 = time.perf_counter()
        subprocess.run([*cmd, "--out", str(out), "--quiet"], cwd=ROOT, env=env, check=True)
        return time.perf_counter() - t0, json.loads(out.read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "fit.md"))
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    t_run = time.perf_counter()
    pr, res, t_first, solves_first, t_ift = ift_fit()
    pr_fd, ls, theta_fd, t_first_fd, _, t_fd = fd_fit()
    t_cli, cli = command_line_fit()
    ift_iters = res.iterations
    ift_sweeps = pr.evaluations - 1  # after the first
    fd_sweeps = pr_fd.evaluations - 1
    fd_iters = int(ls.njev or 0)
    thick, br = res.value("robot.skin_thickness")[0], res.value("magnet.remanence")[0]
    rows = [
        "| Jacobian | iterations | sweeps, the first included | forward solves after the "
        "first | fit after the first sweep (s) | per iteration (s) | total (s) | "
        "skin wall (mm) | magnet Br (T) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        f"| implicit function (IFT) | {ift_iters} | {ift_sweeps + 1} | "
        f"{pr.forward_solves - solves_first} | {t_ift:.2f} | {t_ift / max(ift_iters, 1):.3f} | "
        f"{t_first + t_ift:.2f} | {1e3 * thick:.4f} | {br:.4f} |",
        f"| finite differences | {fd_iters} | {fd_sweeps + 1} | "
        f"{pr_fd.forward_solves - solves_first} | {t_fd:.2f} | {t_fd / max(fd_iters, 1):.3f} | "
        f"{t_first_fd + t_fd:.2f} | {1e3 * theta_fd[0]:.4f} | {theta_fd[1]:.4f} |",
    ]
    text = "\n".join(
        [
            f"Measured by `scripts/bench_fit.py` in {time.perf_counter() - t_run:.0f} s on 2 "
            f"shared cores (1-minute load average {load:.1f} at the start; wall times).",
            "",
            "Two-parameter fit (skin wall, magnet remanence) of the eight validation shapes "
            "(problems/validation_fit.toml against problems/validation_measured.csv), from the "
            "scene's values (0.5 mm, 1.48 T; the data were made at 0.65 mm, 1.43 T). "
            f"The first sweep, the scene solved step by step as `magchain solve` does, took "
            f"{t_first:.2f} s and {solves_first} forward solves (IFT run; "
            f"{t_first_fd:.2f} s in the finite-difference run), the model's build included; "
            "in its up, psi = 30 deg step the chain falls off the upward branch (a snap, found "
            "by continuation's subdivision, left by the saddle escape). Every later sweep "
            "continues each "
            "step from the best shapes so far and costs a fraction of it: a *sweep* below is "
            "one evaluation of all eight steps. Per iteration: the fit's time after the first "
            "sweep over its least-squares iterations (Jacobian evaluations).",
            "",
            *rows,
            "",
            f"The shipped four-parameter example as a user runs it, `magchain fit "
            f"problems/validation_fit.toml` (start to exit, a new process): {t_cli:.2f} s, "
            f"{cli['iterations']} iterations, {cli['evaluations']} sweeps, status "
            f"`{cli['status']}`.",
            "",
            f"IFT estimate: skin wall {1e3 * thick:.4f} ± "
            f"{1e3 * res.std('robot.skin_thickness')[0]:.4f} mm, magnet remanence {br:.4f} ± "
            f"{res.std('magnet.remanence')[0]:.4f} T; mean sphere error "
            f"{1e3 * res.before.mean:.3f} → {1e3 * res.after.mean:.3f} mm. Two of the three "
            "values the data were made at are estimated here, so the third (the magnet 2 mm "
            "lower) biases them: this is a speed benchmark; the shipped example estimates all "
            "three.",
            "",
        ]
    )
    write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
