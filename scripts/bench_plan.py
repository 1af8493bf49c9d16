"""Benchmark of the inverse planner: both methods on the validation chain with the N52 magnet.

    .venv/bin/python scripts/bench_plan.py               # about 3 minutes on 2 idle cores
    .venv/bin/python scripts/bench_plan.py --targets 20 --trajectory 10   # a quick look

Scene: ``problems/plan_validation.toml`` (ten 3.175 mm spheres, 0.5 mm Ecoflex skin, gravity,
the 76.2 × 38.1 mm N52 magnet; magnet centre below z = 0 in a box, spheres at least one magnet
diameter from it). Reachable targets: the tips the chain reaches when the magnet moves from the
scene's starting pose straight to random poses in the box (0.15–0.35 m from the base, random
dipole direction), each realized by continuation. Trajectory: the tips produced by the magnet
going once round a circle of 6 cm radius in the y-z plane (centre at (0.25, 0, −0.12) m, dipole
along +x), realized by continuation, planned point by point.

For each method: the share of targets reached (realized tip within 0.1 mm, stable, on the branch
the plan assumed), median and worst wall time of a cold plan (from the starting equilibrium, which
is solved once and timed separately) and of a trajectory point. Method "kkt" is timed as shipped
(its failures repaired by outer iterations) and reported raw (reached without repair). The
trajectories are planned ``--passes`` times (default 3), the methods taking turns, and each
method's fastest pass is reported.

Writes ``bench/plan.json`` (every number) and ``bench/plan.md`` (the table in docs/planning.md).
``--step-fallback on --out bench/plan_step_fallback`` runs the planners with
``PlanOptions(step_fallback=True)`` (IPOPT for a path step Newton gives up on) instead, for the
comparison in docs/planning.md; ``--carry-defect off --out bench/plan_aim_target`` the
exact-field planner with ``PlanOptions(carry_defect=False)`` (its first aim the target itself,
not the target less the start's defect).
Times depend on the machine's load: the script prints the load average it started with.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections import Counter
from pathlib import Path

import numpy as np

from magchain.bench.timing import machine_reference
from magchain.outputs import write_json, write_text
from magchain.plan.exact import ExactFieldPlanner, ExactStart
from magchain.plan.planner import Planner
from magchain.plan.problem import PlanConstraints, PlanOptions, Pose
from magchain.scene_io import load_scene
from magchain.scenes.ladder import rung_solver
from magchain.scenes.solvers import solver_for
from magchain.solve.codegen import COMPILE_ENV, POLICIES

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "problems" / "plan_validation.toml"


def random_targets(planner: Planner, start, n: int, seed: int) -> list[tuple[np.ndarray, list]]:
    """Tips realized by moving the magnet from ``start`` to random poses in the box, with the
    path of poses that realized each."""
    rng = np.random.default_rng(seed)
    c = planner.constraints
    out: list[tuple[np.ndarray, list]] = []
    while len(out) < n:
        centre = rng.uniform(c.lower, c.upper)
        if not 0.15 < np.linalg.norm(centre) < 0.35:
            continue
        u = rng.normal(size=3)
        st, snap, path = planner.walk(start, Pose(centre, u / np.linalg.norm(u)))
        if not snap and st.eq.stable:
            out.append((st.eq.tip, path))
    return out


def circle_targets(planner: Planner, start, n: int) -> list[tuple[np.ndarray, list]]:
    """Tips realized by the magnet going round a circle in the y-z plane (continuation), with
    each leg's path of poses."""
    out = []
    st = start
    for a in np.linspace(0.0, 2.0 * np.pi, n, endpoint=False):
        centre = np.array([0.25, 0.06 * np.sin(a), -0.12 + 0.06 * np.cos(a)])
        st, _, path = planner.walk(st, Pose(centre, np.array([1.0, 0.0, 0.0])))
        out.append((st.eq.tip, path))
    return out


def exact_targets(planner: ExactFieldPlanner, start, legs, chained: bool) -> list[np.ndarray]:
    """The exact-field tips of the same magnet paths: what the chain really reaches (legs that
    snap or end unstable on the exact field are left out)."""
    out = []
    eq = start
    for _, path in legs:
        got, snap, _, _ = planner.realize(eq if chained else start, path)
        if got.success and got.stable and not snap:
            out.append(got.tip)
        if chained:
            eq = got
    return out


def timed(plan, targets, start, chained: bool) -> tuple[list, list[float]]:
    """Plan every target (from ``start``, or each from the previous result when ``chained``);
    the results and their wall times. ``plan(target, state)`` returns the result, whose
    ``state`` the next plan starts from."""
    results, times, st = [], [], start
    for tgt in targets:
        t0 = time.perf_counter()
        res = plan(tgt, st)
        times.append(time.perf_counter() - t0)
        results.append(res)
        if chained:
            st = res.state
    return results, times


def summary(results, times) -> dict:
    reached = [r.reached for r in results]
    raw = [r.reached and not r.repaired for r in results]
    t = 1e3 * np.asarray(times)
    its = [r.iterations for r in results]
    solves = [r.forward_solves for r in results]
    return {
        "count": len(results),
        "reached": int(sum(reached)),
        "reached_without_repair": int(sum(raw)),
        "median_ms": float(np.median(t)),
        "worst_ms": float(np.max(t)),
        "mean_ms": float(np.mean(t)),
        "median_iterations": float(np.median(its)),
        "median_forward_solves": float(np.median(solves)),
        "worst_tip_error_reached_m": float(
            max((r.tip_error for r in results if r.reached), default=float("nan"))
        ),
        "first_attempt_failures": dict(
            Counter(r.message.split(";")[0] for r in results if r.repaired or not r.reached)
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=60, help="reachable targets (cold plans)")
    ap.add_argument("--trajectory", type=int, default=40, help="points of the trajectory")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument(
        "--step-fallback",
        choices=("on", "off"),
        default="off",
        help="PlanOptions.step_fallback: IPOPT for a path step Newton gives up on (default off)",
    )
    ap.add_argument(
        "--carry-defect",
        choices=("on", "off"),
        default="on",
        help="PlanOptions.carry_defect: the exact-field planner's first aim is the target less "
        "the start's defect (default on)",
    )
    ap.add_argument(
        "--passes",
        type=int,
        default=8,
        help="passes over the trajectories, the methods taking turns (each: its fastest)",
    )
    ap.add_argument("--out", default=str(ROOT / "bench" / "plan"), help="output stem")
    ap.add_argument(
        "--compile",
        choices=POLICIES,
        default="on",
        help="the forward solvers' functions (default on: compiled before the timings)",
    )
    args = ap.parse_args()
    os.environ[COMPILE_ENV] = args.compile
    extra = {
        "step_fallback": args.step_fallback == "on",
        "carry_defect": args.carry_defect == "on",
    }
    load = os.getloadavg()[0]
    print(f"load average at start: {load:.2f} on {os.cpu_count()} cores")
    reference = machine_reference()

    scene = load_scene(SCENE)
    env = scene.steps[0]
    cons = PlanConstraints.from_settings(scene.plan, env.magnet)
    t0 = time.perf_counter()
    solver = solver_for(scene.robot)
    build_forward = time.perf_counter() - t0
    t0 = time.perf_counter()
    planners = {
        "outer": Planner(solver, scene.base, env, cons, PlanOptions("outer", **extra)),
        "kkt": Planner(solver, scene.base, env, cons, PlanOptions("kkt", **extra)),
    }
    build_sens = time.perf_counter() - t0
    t0 = time.perf_counter()
    start = planners["outer"].start_state()
    start_s = time.perf_counter() - t0
    # build the KKT NLP once outside the timings (it is cached per model and active set)
    t0 = time.perf_counter()
    planners["kkt"].plan(start.eq.tip, start)
    build_kkt = time.perf_counter() - t0

    mag = env.magnet
    t0 = time.perf_counter()
    exact_solver = rung_solver(scene.robot, "exact", magnet=(mag.diameter, mag.length))
    exact = ExactFieldPlanner(planners["outer"], exact_solver)
    xstart = ExactStart(start, exact_solver.solve(start.p))
    build_exact = time.perf_counter() - t0

    legs = random_targets(planners["outer"], start, args.targets, args.seed)
    circle = circle_targets(planners["outer"], start, args.trajectory)
    targets = [t for t, _ in legs]
    path = [t for t, _ in circle]
    xtargets = exact_targets(exact, xstart.exact, legs, chained=False)
    xpath = exact_targets(exact, xstart.exact, circle, chained=True)
    out: dict = {
        "scene": str(SCENE.relative_to(ROOT)),
        "machine": {
            "load_average": load,
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "reference": reference,
        },
        "build_s": {
            "forward_solver": build_forward,
            "sensitivities": build_sens,
            "kkt_nlp": build_kkt,
            "exact_field_solver_and_start": build_exact,
        },
        "start_equilibrium_s": start_s,
        "codegen": {
            "dipole": getattr(solver, "codegen", "interpreted"),
            "exact": getattr(getattr(exact_solver, "inner", None), "codegen", "see rung solver"),
        },
        "methods": {},
    }
    runs = [(name, planner.plan, targets, path, start) for name, planner in planners.items()]
    # the shipped default (fidelity = "auto"): outer on the dipole model, realized and corrected
    # on the exact field, on targets the exact field reaches
    runs.append(("outer, exact field", exact.plan, xtargets, xpath, xstart))
    for name, plan, cold_targets, _, first in runs:
        cold = summary(*timed(plan, cold_targets, first, chained=False))
        out["methods"][name] = {"cold": cold}
        print(f"{name}: cold {cold}")
    # the trajectories (a fraction of a second each) in turns, pass after pass: each method's
    # fastest pass, so that a minute of a slow machine does not fall on one method alone
    for k in range(max(args.passes, 1)):
        for name, plan, _, traj_targets, first in runs:
            traj = summary(*timed(plan, traj_targets, first, chained=True))
            best = out["methods"][name].get("trajectory")
            if best is None or traj["median_ms"] < best["median_ms"]:
                out["methods"][name]["trajectory"] = traj
            print(f"{name}: trajectory, pass {k + 1}: {traj}")
    out["trajectory_passes"] = max(args.passes, 1)
    out["step_fallback"] = extra["step_fallback"]
    out["carry_defect"] = extra["carry_defect"]

    write_json(f"{args.out}.json", out)
    write_text(f"{args.out}.md", table(out))
    print(table(out))


def _first_aim(out: dict) -> str:
    if out.get("carry_defect", False):
        return "the target less the start pose's defect, exact less dipole tip"
    return "the target"


def table(out: dict) -> str:
    m = out["machine"]
    lines = [
        f"Validation chain + N52 magnet (`{out['scene']}`); load average {m['load_average']:.1f} "
        f"on {m['cores']} cores at the start of the run"
        + (f" ({m['reference']})" if "reference" in m else "")
        + ". Forward solver functions: "
        f"{out['codegen']['dipole']}; path steps Newton gives up on: "
        f"{'solved by IPOPT' if out.get('step_fallback', True) else 'refused'}. "
        "Trajectories: the fastest of "
        f"{out.get('trajectory_passes', 1)} passes, the methods taking turns.",
        "",
        "| method | targets reached (cold) | without repair | cold plan median / worst (ms) "
        "| trajectory points reached | trajectory point median / worst (ms) "
        "| median iterations (cold) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in out["methods"].items():
        c, t = r["cold"], r["trajectory"]
        lines.append(
            f"| {name} | {c['reached']}/{c['count']} | {c['reached_without_repair']}/{c['count']} "
            f"| {c['median_ms']:.0f} / {c['worst_ms']:.0f} "
            f"| {t['reached']}/{t['count']} | {t['median_ms']:.1f} / {t['worst_ms']:.0f} "
            f"| {c['median_iterations']:.0f} |"
        )
    for name, r in out["methods"].items():
        fails = r["cold"]["first_attempt_failures"]
        if fails:
            what = "; ".join(f"{v} × {k}" for k, v in sorted(fails.items(), key=lambda kv: -kv[1]))
            lines += ["", f"Cold plans of {name} not reached at the first attempt: {what}."]
    b = out["build_s"]
    lines += [
        "",
        f"Built once: forward solver {b['forward_solver']:.2f} s, sensitivity functions "
        f"{b['sensitivities']:.2f} s, KKT NLP (and its first plan) {b['kkt_nlp']:.2f} s; the "
        f"starting equilibrium (cold, from straight) {1e3 * out['start_equilibrium_s']:.0f} ms. "
        "Iterations: outer steps (method outer), IPOPT iterations of the NLP plus outer steps "
        'of a repair (method kkt). *outer, exact field* (what `fidelity = "auto"` runs, the '
        "shipped scene's setting): outer plans on the dipole model, each realized on the exact "
        "cylinder field and its aim corrected until the exact-field tip is within 0.1 mm (the "
        f"first aim: {_first_aim(out)}); its "
        "targets are the exact-field tips of the same magnet paths (those that stay stable), "
        f"{out['methods']['outer, exact field']['cold']['count']} cold and "
        f"{out['methods']['outer, exact field']['trajectory']['count']} on the circle; "
        "exact-field solver and start built in "
        f"{b['exact_field_solver_and_start']:.2f} s.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
