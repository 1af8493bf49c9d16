"""Convergence of the design comparison's discretizations against independent references.

1. Rod meshes: the tip of each discretized rod (20 mm, 40 mT, the field turned 0 -> 180 deg in
   5 deg steps) against its reference (closed-form arc; scipy BVP), as the number of segments N
   grows; equal (sN) and graded (gN) segments; and at 4 mT (the paper's figure also sweeps the
   field strength down to 4 mT).
2. Workspace areas of the rods against the same polygon built from the references alone.
3. The field-angle step: areas of all three designs as the B step halves, and the C points'
   independence of the C step.

Writes figures/convergence_rods.png, figures/convergence_angle.png and
bench/workspace.convergence.json. Run: ``.venv/bin/python scripts/convergence_study.py``
(a few minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from magchain.executor import make_executor
from magchain.outputs import save_figure, write_json
from magchain.plots.workspace import convergence_figure
from magchain.references import particle_rod_bvp, tip_magnet_arc
from magchain.workspace import (
    WorkspaceSettings,
    WorkspaceStudy,
    boundary_polygon,
    load_workspace,
    polygon_area,
    robot_at_length,
    run_workspace,
    sweep,
)

ROOT = Path(__file__).resolve().parents[1]
SEGMENTS = (5, 10, 20, 40, 80, 160)


def rod_tip_errors(key, rod, strength, rungs, angle_step=5.0):
    """Largest tip error over the sweep (m) of each rung against the reference."""
    settings = WorkspaceSettings(strength, (rod.length,), angle_step)
    angles = settings.angles_deg(rod.length)
    if key == "tip_magnet_rod":
        ref = np.array([tip_magnet_arc(rod, strength, math.radians(a)).tip for a in angles])
    else:
        ref = np.array([s.tip for s in particle_rod_bvp(rod, strength, np.radians(angles))])
    out = {}
    for rung in rungs:
        res = sweep(key, rod, rod.length, settings, rung)
        assert bool(np.all(res.success)) and bool(np.all(res.stable)), rung
        out[rung] = float(np.max(np.linalg.norm(res.tips - ref, axis=1)))
    return out


def reference_polygon(key, template, settings):
    """The workspace polygon from the references only (same angles and lengths)."""
    strength = settings.field_strength
    full = robot_at_length(template, settings.full_length)
    angles = np.radians(settings.angles_deg(settings.full_length))
    c = []
    if key == "tip_magnet_rod":
        b = np.array([tip_magnet_arc(full, strength, a).tip for a in angles])
        for length in settings.lengths:
            robot = robot_at_length(template, length)
            c.append(
                [length, 0.0] if robot is None else tip_magnet_arc(robot, strength, math.pi).tip
            )
    else:
        b = np.array([s.tip for s in particle_rod_bvp(full, strength, angles)])
        for length in settings.lengths:
            path = np.radians(np.arange(0.0, 180.1, 10.0))
            c.append(particle_rod_bvp(robot_at_length(template, length), strength, path)[-1].tip)
    return boundary_polygon(b, np.array(c))[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    t0 = time.perf_counter()
    study = load_workspace(ROOT / "problems" / "design_comparison.toml")
    templates = {key: robot for key, robot, _label, _rung in study.designs}
    s = study.settings
    report: dict = {"field_strength": s.field_strength}

    # 1. tip errors in N
    series, tips = {}, {}
    for key, kinds in (("tip_magnet_rod", ("s",)), ("particle_rod", ("s", "g"))):
        rod = robot_at_length(templates[key], s.full_length)
        for strength in (0.04, 0.004):
            for kind in kinds:
                rungs = [f"{kind}{n}" for n in SEGMENTS]
                err = rod_tip_errors(key, rod, strength, rungs)
                label = f"{key} {kind}N, {1e3 * strength:g} mT"
                tips[label] = {r: e for r, e in err.items()}
                series[label] = (np.array(SEGMENTS), 1e3 * np.array(list(err.values())))
                print(label, {r: f"{1e3 * e:.2e} mm" for r, e in err.items()}, flush=True)
    report["tip_error_m"] = tips
    fig = convergence_figure(
        series,
        xlabel="flexible segments N",
        ylabel="largest tip error over 0-180° (mm)",
        title="Rods, 20 mm: discretized model vs closed-form arc / BVP",
    )
    save_figure(fig, ROOT / "figures" / "convergence_rods.png")

    # 2. workspace areas of the rods against the references' polygons
    areas = {}
    with make_executor(args.workers) as ex:
        for key in ("tip_magnet_rod", "particle_rod"):
            ref_area = polygon_area(reference_polygon(key, templates[key], s))
            rows = {"reference_mm2": 1e6 * ref_area}
            for n in (10, 20, 40, 80):
                kind = "s" if key == "tip_magnet_rod" else "g"
                one = WorkspaceStudy("c", "", s, ((key, templates[key], key, f"{kind}{n}"),))
                ws = run_workspace(one, ex).designs[0]
                rows[f"{kind}{n}_mm2"] = 1e6 * ws.area
            areas[key] = rows
            print(key, {k: round(v, 3) for k, v in rows.items()}, flush=True)
        report["rod_area_vs_reference"] = areas

        # 3. the angle step: B area as the step halves; C points against the C step
        steps = (10.0, 5.0, 2.5, 1.25)
        by_step = {}
        c_points = {}
        for step in steps:
            st = replace(study, settings=replace(s, angle_step_deg=step))
            res = run_workspace(st, ex)
            by_step[step] = {ws.key: 1e6 * ws.area for ws in res.designs}
            print("B step", step, {k: round(v, 3) for k, v in by_step[step].items()}, flush=True)
        for c_step in (5.0, 15.0, 45.0):
            st = replace(study, settings=replace(s, c_angle_step_deg=c_step))
            res = run_workspace(st, ex)
            c_points[c_step] = {ws.key: ws.c for ws in res.designs}
    report["area_mm2_by_b_step"] = {str(k): v for k, v in by_step.items()}
    keys = list(by_step[steps[0]])
    # Richardson: the chord error of the polygon is O(step^2)
    report["area_mm2_extrapolated"] = {
        k: (4 * by_step[steps[-1]][k] - by_step[steps[-2]][k]) / 3 for k in keys
    }
    report["c_point_spread_m"] = {
        k: float(max(np.max(np.abs(c_points[a][k] - c_points[5.0][k])) for a in c_points))
        for k in keys
    }
    print("extrapolated", report["area_mm2_extrapolated"])
    print("C spread over C steps 5/15/45 deg (m)", report["c_point_spread_m"])
    series = {
        k: (
            np.array(steps),
            np.abs(np.array([by_step[st][k] for st in steps]) - report["area_mm2_extrapolated"][k]),
        )
        for k in keys
    }
    fig = convergence_figure(
        series,
        xlabel="B field-angle step (deg)",
        ylabel="|area − extrapolated| (mm²)",
        title="Workspace area vs the field-angle step of boundary B",
        slopes=(),
    )
    ax = fig.axes[0]
    xs = np.array(steps)
    first = series[keys[0]][1][0]
    ax.loglog(xs, first * (xs / xs[0]) ** 2, "k:", lw=0.8, label="∝ step²")
    ax.legend(fontsize=8)
    save_figure(fig, ROOT / "figures" / "convergence_angle.png")
    report["time_s"] = time.perf_counter() - t0
    write_json(ROOT / "bench" / "workspace.convergence.json", report)
    print(json.dumps({"time_s": report["time_s"]}))


if __name__ == "__main__":
    main()
