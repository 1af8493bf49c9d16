"""What the exact-field realization's speed-ups save: a trajectory point with and without each.

    .venv/bin/python scripts/bench_exact_leg.py        # about a minute

The exact-field planner (``problems/plan_validation.toml``, the circle of ``scripts/
bench_plan.py``, 40 points, each planned from the previous) three ways, taking turns in one
process over ``--passes`` passes, each way's fastest pass and its median point reported:

- *as shipped*: the compiled chord iteration, prediction and cylinder field, and a
  realization leg's tangent prediction from the parameters its start was solved with;
- *field sampled again at the start*: each leg's prediction samples the field at the start's
  shape for both loads (:meth:`magchain.scenes.ladder.RungSolver.solved_params` not used);
- *field in NumPy*: the cylinder's field evaluated by NumPy (the compiled field switched off;
  the same values to the last bit, checked).

Writes ``bench/exact_leg.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from bench_plan import (  # the circle and the timing of the planning benchmark (scripts/)
    circle_targets,
    exact_targets,
    timed,
)

from magchain.outputs import write_text
from magchain.physics import cylinder
from magchain.plan.exact import ExactFieldPlanner, ExactStart
from magchain.plan.planner import Planner
from magchain.plan.problem import PlanConstraints, PlanOptions
from magchain.scene_io import load_scene
from magchain.scenes.ladder import RungSolver, rung_solver
from magchain.scenes.solvers import solver_for

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "problems" / "plan_validation.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=40)
    ap.add_argument("--passes", type=int, default=8)
    ap.add_argument("--out", default=str(ROOT / "bench" / "exact_leg.md"))
    args = ap.parse_args()
    os.environ.setdefault("MAGCHAIN_COMPILE", "on")
    scene = load_scene(SCENE)
    env = scene.steps[0]
    planner = Planner(
        solver_for(scene.robot),
        scene.base,
        env,
        PlanConstraints.from_settings(scene.plan, env.magnet),
        PlanOptions("outer"),
    )
    start = planner.start_state()
    mag = env.magnet
    exact_solver = rung_solver(scene.robot, "exact", magnet=(mag.diameter, mag.length))
    exact = ExactFieldPlanner(planner, exact_solver)
    first = ExactStart(start, exact_solver.solve(start.p))
    targets = exact_targets(exact, first.exact, circle_targets(planner, start, args.points), True)

    kept, native = RungSolver.solved_params, cylinder.native_field

    def way(keep: bool, compiled: bool):
        def run() -> tuple[float, list]:
            RungSolver.solved_params = kept if keep else (lambda self, p, x: None)
            cylinder.native_field = native if compiled else (lambda: None)
            try:
                results, times = timed(exact.plan, targets, first, chained=True)
                return 1e3 * float(np.median(times)), results
            finally:
                RungSolver.solved_params, cylinder.native_field = kept, native

        return run

    ways = {
        "as shipped": way(True, True),
        "field sampled again at the start": way(False, True),
        "field in NumPy": way(True, False),
    }
    if native() is None:
        del ways["field in NumPy"]  # no compiler: as shipped is NumPy already
    best: dict[str, float] = {}
    results: dict[str, list] = {}
    for _ in range(max(args.passes, 1)):
        for name, run in ways.items():
            median, res = run()
            best[name] = min(best.get(name, np.inf), median)
            results[name] = res
    shipped = results["as shipped"]
    if "field in NumPy" in results:  # the compiled field is NumPy's to the last bit
        same = all(
            np.array_equal(a.tip, b.tip)
            for a, b in zip(shipped, results["field in NumPy"], strict=True)
        )
        assert same
    resampled = results["field sampled again at the start"]
    tip_diff = max(
        float(np.max(np.abs(a.tip - b.tip))) for a, b in zip(shipped, resampled, strict=True)
    )
    lines = [
        "| exact-field trajectory point | median (ms), fastest pass | reached |",
        "|---|---:|---:|",
    ]
    for name in ways:
        got = sum(r.status == "reached" for r in results[name])
        lines.append(f"| {name} | {best[name]:.2f} | {got}/{len(targets)} |")
    lines += [
        "",
        f"Largest difference of a planned exact-field tip, sampled again against as shipped: "
        f"{tip_diff:.1e} m (the field's resampling stops within 1e-7 m of sphere motion); "
        "the NumPy field's tips are the shipped ones to the last bit.",
        "",
        f"Measured by `scripts/bench_exact_leg.py` on {os.cpu_count()} cores (1-minute load "
        f"average {os.getloadavg()[0]:.1f} at the end): `problems/plan_validation.toml`, "
        f"{len(targets)} points round the circle of `scripts/bench_plan.py`, each planned from "
        f"the previous; {max(args.passes, 1)} passes, the ways taking turns.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    write_text(args.out, text)


if __name__ == "__main__":
    main()
