"""Benchmark of wall contact: a continuation step in a lumen against the same step without one.

    .venv/bin/python scripts/bench_lumen.py        # about a minute on 2 idle cores

For each robot and load path, the same steps are solved by continuation twice with the default
method, once free and once inside a channel where the robot touches the walls (the nodes' pieces
re-checked after every step, :mod:`magchain.lumen.contact`). The
two paths are solved step by step in turn, so both see the same load on the machine; of
``REPEATS`` runs, each step's fastest time is kept. The ratio of the per-step times (median and
total) is what the table reports.
Writes ``bench/lumen.csv`` and ``bench/lumen.md``; the load average at the start is printed and
written beside the figures (absolute times on a busy machine are not comparable, ratios within
one run are).
"""

from __future__ import annotations

import io
import itertools
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magchain.lumen import Branch, Lumen
from magchain.lumen.contact import LumenStepper
from magchain.lumen.scene_solve import lumen_solver
from magchain.models.base import pack_params
from magchain.outputs import write_text
from magchain.robots import BallChain, TipMagnetRod
from magchain.scene import Base, Environment, Gravity, Scene, UniformField
from magchain.scenes.solvers import solver_for
from magchain.solve.continuation import continue_to

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 3


@dataclass(frozen=True)
class Case:
    """One robot in one lumen on one load path."""

    name: str
    robot: object
    lumen: Lumen
    steps: tuple[Environment, ...]


def _turn(strength: float, last_deg: float, gravity: bool) -> tuple[Environment, ...]:
    g = Gravity() if gravity else None
    return tuple(
        Environment(
            field=UniformField(strength, (np.cos(np.radians(a)), np.sin(np.radians(a)), 0.0)),
            gravity=g,
        )
        for a in np.arange(0.0, last_deg + 0.5, 1.0)
    )


def cases() -> list[Case]:
    chain = BallChain.from_remanence(
        10, 3.175e-3, 1.32, sphere_mass=0.13e-3, skin_youngs_modulus=42.7e3, skin_thickness=0.3e-3
    )
    straight = Lumen((Branch("main", [[-0.01, 0, 0], [0.06, 0, 0]]),), width=5e-3, height=5e-3)
    bend = Lumen(
        (Branch("main", [[-0.01, 0, 0], [0.02, 0, 0], [0.02, 0.04, 0]]),), width=8e-3, height=5e-3
    )
    rod = TipMagnetRod.from_remanence(20e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, 1.48)
    narrow = Lumen((Branch("main", [[-0.01, 0, 0], [0.03, 0, 0]]),), width=2e-3, height=2e-3)
    return [
        Case(
            "ball chain (10), 5 mm channel, 40 mT turned 0-90 deg",
            chain,
            straight,
            _turn(0.04, 90, True),
        ),
        Case(
            "ball chain (10), 90 deg bend, 40 mT turned 0-90 deg",
            chain,
            bend,
            _turn(0.04, 90, True),
        ),
        Case(
            "tip-magnet rod (s40), 2 mm channel, 40 mT turned 0-90 deg",
            rod,
            narrow,
            _turn(0.04, 90, False),
        ),
    ]


def _paths(free, walled, walls, params):
    """Both paths, step by step in turn (so that both see the same load on the machine): the
    wall time of every step, free and in the lumen, and the lumen path's contacts per step,
    re-solves and least clearance in m."""
    ef = free.solve(params[0])
    stepper = LumenStepper(walled, walls)
    el = stepper.first(params[0])
    tf, tl, snaps, contacts, rounds, worst = [], [], [], 0, 0, 0.0
    for a, b in itertools.pairwise(params):
        t0 = time.perf_counter()
        ef = continue_to(free, a, ef, b)
        t1 = time.perf_counter()
        el = stepper.step(a, el, b)
        t2 = time.perf_counter()
        assert ef.success and el.success, (ef.status, el.status)
        tf.append(t1 - t0)
        tl.append(t2 - t1)
        snaps.append(bool(el.snap or ef.snap))
        contacts += len(el.extra["contacts"])
        rounds += stepper.rounds
        pos = el.positions[list(walls.nodes)]
        clear = [walls.lumen.clearance(q, r) for q, r in zip(pos, walls.radii, strict=True)]
        worst = min(worst, float(np.min(clear)))
    return np.asarray(tf), np.asarray(tl), contacts / len(tf), rounds, worst, np.asarray(snaps)


def main() -> None:
    load = os.getloadavg()[0]
    print(f"load average at start: {load:.2f}")
    rows = []
    for case in cases():
        scene = Scene(case.robot, base=Base(), steps=case.steps, lumen=case.lumen)
        params = [pack_params(scene.base, env) for env in case.steps]
        free = solver_for(case.robot)
        walled, walls = lumen_solver(scene, "full")
        runs = [_paths(free, walled, walls, params) for _ in range(REPEATS)]
        best_free = np.min([r[0] for r in runs], axis=0)  # per step, the fastest repeat
        best_lumen = np.min([r[1] for r in runs], axis=0)
        per_step, rounds, worst, snaps = runs[0][2:]
        smooth = ~snaps
        row = {
            "case": case.name,
            "steps": len(best_free),
            "free_ms": 1e3 * float(np.median(best_free)),
            "lumen_ms": 1e3 * float(np.median(best_lumen)),
            "ratio_median": float(np.median(best_lumen) / np.median(best_free)),
            "ratio_total": float(best_lumen.sum() / best_free.sum()),
            "snap_steps": int(snaps.sum()),
            "ratio_total_without_snaps": float(best_lumen[smooth].sum() / best_free[smooth].sum()),
            "contacts_per_step": per_step,
            "re_solves": rounds,
            "min_clearance_m": worst,
        }
        rows.append(row)
        print(row)
    keys = list(rows[0])
    csv = io.StringIO()
    csv.write(",".join(keys) + "\n")
    for r in rows:
        csv.write(",".join(str(r[k]) for k in keys) + "\n")
    write_text(ROOT / "bench" / "lumen.csv", csv.getvalue())
    md = [
        f"Load average at start: {load:.2f} (2 cores, shared). Default method, continuation steps "
        f"of 1°; free and lumen steps solved in turn, each step's fastest of {REPEATS} runs. "
        "Snap steps: a fold (the walls cause one in the bend), where the continuation subdivides "
        "the step as it does at any fold; the last ratio leaves them out. Least clearance: the "
        "smallest distance from a node to the wall less its radius over all steps (negative: "
        "inside the wall by that much).",
        "",
        "| case | steps | free step (ms, median) | lumen step (ms, median) | ratio (median) "
        "| ratio (total) | snap steps | ratio (total, other steps) | contacts per step "
        "| re-solves | least clearance (m) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['case']} | {r['steps']} | {r['free_ms']:.2f} | {r['lumen_ms']:.2f} | "
            f"{r['ratio_median']:.2f} | {r['ratio_total']:.2f} | {r['snap_steps']} | "
            f"{r['ratio_total_without_snaps']:.2f} | {r['contacts_per_step']:.1f} | "
            f"{r['re_solves']} | {r['min_clearance_m']:.1e} |"
        )
    write_text(ROOT / "bench" / "lumen.md", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
