"""The paper's channel-navigation experiment (Sec. IV.B) for the three designs of Sec. III.

Runs the ball chain of the shipped channel scenes (problems/channel_*.toml) and the two rod
designs of the same outer diameter and length through the five bifurcations (turning angles
90-165 deg), in parallel (magchain.executor), and writes

- bench/navigation_study.md and .csv: design x turning angle -> entered / missed / stuck /
  failed, peak insertion force, smallest wall clearance, time;
- figures/navigation_study.png: the last shape of every case over its channel;
- with --tube, more tables of the ball chain: the tube's modulus at 1/3 and 3x the assumed
  0.3 GPa, its wall at 0.2 and 0.6 mm instead of the assumed 0.4 mm (inner diameter 2.3 and
  1.5 mm; the paper gives neither), and the insertion in 0.25 mm steps instead of 0.5 mm (how
  much a verdict depends on the step of the quasi-static insertion and its steering).

The rods follow the paper's Sec. III conventions, scaled to the ball chain's outer diameter
D = d + 2t (sphere diameter d, skin t) and its length (base sphere centre to tip):

- tip-magnet rod: an Ecoflex 00-30 rod (E = 42.7 kPa) of diameter D carrying a cylinder magnet
  of diameter d (the paper: 0.9 mm in a 1 mm rod, i.e. inside the same skin) and length D (the
  paper: 1 mm for a 1 mm rod), of the spheres' grade (Br = 1.32 T, N42; the paper gives spheres
  and tip magnet one grade, N52), magnetized along its axis;
- particle rod: Ecoflex + 150 wt% NdFeB (E = 128.2 kPa, Br = 0.59 T, the paper's Table I), of
  diameter D, magnetized along its centreline, moment per length Br·πD²/4/μ0.

Masses: the spheres' 0.13 g; the rods' Ecoflex 1070 kg/m³, the composite 2200 kg/m³, the magnet
7500 kg/m³. Both rods are meshed with 15 equal segments (about 2 mm, under half the channel
width). Usage: python scripts/navigation_study.py [--workers 2] [--tube].
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ANGLES = (90, 120, 135, 150, 165)
DESIGNS = ("ball_chain", "tip_magnet_rod", "particle_rod")
ROD_RUNG = "s15"
TUBE_MODULI = (0.1e9, 1.0e9)
TUBE_INNER_DIAMETERS = (2.3e-3, 1.5e-3)
FINE_STEP = 0.25e-3


def comparison_robot(chain: Any, design: str) -> Any:
    """The robot of ``design`` with the ball chain's outer diameter and length (module doc)."""
    from magchain.robots import ParticleRod, TipMagnetRod

    if design == "ball_chain":
        return chain
    d = chain.sphere_diameter
    od = d + 2.0 * chain.skin_thickness
    length = chain.length
    area = math.pi * od**2 / 4.0
    if design == "tip_magnet_rod":
        magnet_volume = math.pi * d**2 / 4.0 * od
        return TipMagnetRod.from_remanence(
            length,
            od,
            42.7e3,
            d,
            od,
            1.32,
            mass_per_length=1070.0 * area,
            magnet_mass=7500.0 * magnet_volume,
        )
    return ParticleRod.from_remanence(length, od, 128.2e3, 0.59, mass_per_length=2200.0 * area)


def variant_label(tube: dict[str, float], step: float | None) -> str:
    """The table header of a ball-chain variant (tube changes, insertion step)."""
    if "youngs_modulus" in tube:
        return f"Ball chain, tube E = {tube['youngs_modulus'] / 1e9:.1f} GPa"
    if "inner_diameter" in tube:
        wall = (2.7e-3 - tube["inner_diameter"]) / 2.0
        inner = 1e3 * tube["inner_diameter"]
        return f"Ball chain, tube wall {1e3 * wall:.1f} mm (inner diameter {inner:.1f} mm)"
    if step is not None:
        return f"Ball chain, insertion steps of {1e3 * step:.2f} mm"
    return "Designs (tube E = 0.3 GPa, wall 0.4 mm, steps of 0.5 mm)"


def run_case(
    design: str, angle: int, tube_change: dict[str, float] | None = None, step: float | None = None
) -> dict[str, Any]:
    """Insert one design through one channel (the tube's values changed by ``tube_change``,
    the insertion step ``step`` when given); the summary and the shapes to draw."""
    from magchain.navigation.insertion import insert
    from magchain.navigation.scene_io import load_navigation
    from magchain.scene import ModelSettings

    nav = load_navigation(ROOT / "problems" / f"channel_{angle}.toml")
    robot = comparison_robot(nav.scene.robot, design)
    scene = nav.scene
    if design != "ball_chain":
        scene = replace(scene, robot=robot, model=ModelSettings(ROD_RUNG))
    tube = replace(nav.tube, **(tube_change or {}))
    insertion = nav.insertion if step is None else replace(nav.insertion, step=step)
    nav = replace(nav, scene=scene, tube=tube, insertion=insertion)
    t0 = time.perf_counter()
    run = insert(nav)
    elapsed = time.perf_counter() - t0
    forces = [s.insertion_force for s in run.steps if np.isfinite(s.insertion_force)]
    wall = [
        float(np.linalg.norm(c["force"]))
        for s in run.steps
        for c in s.equilibrium.extra.get("contacts", [])
    ]
    last = run.steps[-1]
    pos = np.asarray(last.equilibrium.positions, dtype=float)
    return {
        "design": design,
        "angle": angle,
        "variant": variant_label(tube_change or {}, step),
        "tube_modulus": tube.youngs_modulus,
        "tube_inner_diameter": tube.inner_diameter,
        "step": insertion.step,
        "status": run.status,
        "steps": len(run.steps),
        "inserted": last.inserted,
        "peak_force": max(forces, default=float("nan")),
        "min_clearance": min(s.clearance for s in run.steps),
        "tip_branch": last.tip_branch,
        "tip_arc": last.tip_arc,
        "snaps": sum(bool(s.equilibrium.snap) for s in run.steps),
        "peak_wall_force": max(wall, default=0.0),
        "entered_at": next(
            (
                s.inserted
                for s in run.steps
                if s.tip_branch == nav.steer.target and s.tip_arc >= (nav.steer.depth or 0.0)
            ),
            float("nan"),
        ),
        "time_s": elapsed,
        "robot": pos[: run.n_robot],
        "tube": pos[run.tube_rows],
    }


def _clear(v: float) -> float:
    """A clearance for the table: the solver's tolerance (|v| < 1 nm) printed as 0."""
    return 0.0 if abs(v) < 1e-9 else v


def _table(rows: list[dict[str, Any]], header: str) -> str:
    out = [
        f"**{header}**",
        "",
        "| design | " + " | ".join(f"{a} deg" for a in ANGLES) + " |",
        "|---|" + "---|" * len(ANGLES),
    ]
    by = {(r["design"], r["angle"]): r for r in rows}
    designs = [d for d in DESIGNS if any(k[0] == d for k in by)]
    for d in designs:
        cells = []
        for a in ANGLES:
            r = by.get((d, a))
            if r is None:
                cells.append("")
                continue
            cells.append(
                f"{r['status']}; {1e3 * r['peak_force']:.0f} mN; "
                f"{1e3 * _clear(r['min_clearance']):.2f} mm; {1e3 * r['peak_wall_force']:.0f} mN"
            )
        out.append(f"| {d} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _figure(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from magchain.navigation.scene_io import load_navigation
    from magchain.outputs import save_figure
    from magchain.plots.navigation import draw_lumen

    designs = [d for d in DESIGNS if any(r["design"] == d for r in rows)]
    fig, axes = plt.subplots(
        len(designs),
        len(ANGLES),
        figsize=(3.0 * len(ANGLES), 2.9 * len(designs)),
        constrained_layout=True,
        squeeze=False,
    )
    by = {(r["design"], r["angle"]): r for r in rows}
    for j, a in enumerate(ANGLES):
        lumen = load_navigation(ROOT / "problems" / f"channel_{a}.toml").scene.lumen
        for i, d in enumerate(designs):
            ax = axes[i, j]
            draw_lumen(ax, lumen)
            r = by.get((d, a))
            if r is not None:
                rob, tube = 1e3 * r["robot"], 1e3 * r["tube"]
                if len(tube):
                    ax.plot(tube[:, 0], tube[:, 1], color="#b07a3a", lw=3, alpha=0.5)
                if d == "ball_chain":
                    for c in rob:
                        ax.add_patch(Circle(c[:2], 1.5875, fc="#4a7bb7", ec="k", lw=0.3, alpha=0.7))
                else:
                    ax.plot(
                        rob[:, 0],
                        rob[:, 1],
                        color="#4a7bb7",
                        lw=5,
                        alpha=0.8,
                        solid_capstyle="round",
                    )
                ax.set_title(f"{d}, {a} deg: {r['status']}", fontsize=8)
            ax.set_xlim(-22, 22)
            ax.set_ylim(-6, 22)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
    fig.suptitle("Channel navigation (paper Sec. IV.B): last shape of each insertion, mm")
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--tube", action="store_true", help="also the tube and insertion-step sensitivity"
    )
    parser.add_argument("--designs", nargs="*", default=list(DESIGNS))
    parser.add_argument("--angles", nargs="*", type=int, default=list(ANGLES))
    parser.add_argument("--out", default=str(ROOT / "bench" / "navigation_study"))
    parser.add_argument("--figure", default=str(ROOT / "figures" / "navigation_study.png"))
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import os

    from magchain.executor import make_executor
    from magchain.outputs import write_text

    cases: list[tuple[Any, ...]] = [(d, a) for d in args.designs for a in args.angles]
    variants: list[tuple[dict[str, float], float | None]] = []
    if args.tube:
        variants += [({"youngs_modulus": e}, None) for e in TUBE_MODULI]
        variants += [({"inner_diameter": i}, None) for i in TUBE_INNER_DIAMETERS]
        variants += [({}, FINE_STEP)]
    extra = [("ball_chain", a, t, st) for t, st in variants for a in args.angles]
    t0 = time.perf_counter()
    with make_executor(args.workers) as pool:  # the designs first, timed on their own
        rows = [f.result() for f in [pool.submit(run_case, *c) for c in cases]]
        wall_designs = time.perf_counter() - t0
        rows += [f.result() for f in [pool.submit(run_case, *c) for c in extra]]
    wall = time.perf_counter() - t0
    load = os.getloadavg()
    main_label = variant_label({}, None)
    main_rows = [r for r in rows if r["variant"] == main_label]
    text = [
        "Generated by `python scripts/navigation_study.py"
        + (" --tube" if args.tube else "")
        + f" --workers {args.workers}`: "
        f"{len(cases) + len(extra)} insertions in {wall:.1f} s wall time with {args.workers} "
        f"workers, the {len(cases)} of the designs' table in {wall_designs:.1f} s (load average "
        f"{load[0]:.1f} at the end).",
        "",
        "Each cell: status; peak insertion force; smallest wall clearance (node surface to wall, "
        "0: touching); peak wall force on one node.",
        "",
        _table(main_rows, main_label),
    ]
    for t, st in variants:
        label = variant_label(t, st)
        text += ["", _table([r for r in rows if r["variant"] == label], label)]
    write_text(Path(args.out).with_suffix(".md"), "\n".join(text) + "\n")
    keys = [
        "design",
        "angle",
        "tube_modulus",
        "tube_inner_diameter",
        "step",
        "status",
        "steps",
        "inserted",
        "entered_at",
        "peak_force",
        "min_clearance",
        "peak_wall_force",
        "tip_branch",
        "tip_arc",
        "snaps",
        "time_s",
    ]
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(keys)
    for r in rows:
        w.writerow([r[k] for k in keys])
    write_text(Path(args.out).with_suffix(".csv"), buf.getvalue())
    _figure(main_rows, Path(args.figure))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
