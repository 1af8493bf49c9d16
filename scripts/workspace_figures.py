"""The design comparison's figures, numbers and CLI timing (docs/designs.md).

- figures/workspace.png: the workspaces A → B → C of the three designs (paper, Fig. comparison)
- figures/shapes.png: sampled shapes of each design
- bench/workspace.json: ``magchain workspace`` JSON of problems/design_comparison.toml, plus the
  tip-magnet rod with Table I's printed moment (0.67 mA m²) instead of Br·V/μ0
- bench/workspace.timing.json (``--bench N``): wall time of the CLI command a user runs, N times,
  with the machine's load average before each run

Run: ``.venv/bin/python scripts/workspace_figures.py [--bench 3]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from magchain.executor import make_executor
from magchain.outputs import save_figure, write_json
from magchain.plots.workspace import shapes_figure, workspace_figure
from magchain.workspace import WorkspaceStudy, load_workspace, run_workspace, workspace_json

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "problems" / "design_comparison.toml"


def bench(runs: int) -> dict:
    """Time ``magchain workspace problems/design_comparison.toml --plot ws.png`` ``runs`` times."""
    exe = Path(sys.executable).with_name("magchain")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(runs):
            load = os.getloadavg()
            t0 = time.perf_counter()
            out = subprocess.run(
                [str(exe), "workspace", str(SCENE), "--plot", f"{tmp}/ws.png",
                 "--out", f"{tmp}/ws.json", "--quiet"],
                check=False,
            )  # fmt: skip
            rows.append(
                {
                    "wall_s": time.perf_counter() - t0,
                    "exit": out.returncode,
                    "load_average_1min_before": load[0],
                }
            )
            print(rows[-1], flush=True)
    walls = sorted(r["wall_s"] for r in rows)
    return {
        "command": "magchain workspace problems/design_comparison.toml --plot ws.png",
        "cpus": os.cpu_count(),
        "runs": rows,
        "min_s": walls[0],
        "median_s": walls[len(walls) // 2],
        "note": "shared machine: other jobs were running; see load_average_1min_before",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--bench", type=int, default=0, metavar="N", help="time the CLI N times")
    args = parser.parse_args()
    study = load_workspace(SCENE)
    with make_executor(args.workers) as ex:
        result = run_workspace(study, ex)
        key, tip, label, rung = next(d for d in study.designs if d[0] == "tip_magnet_rod")
        table_tip = replace(tip, magnet_moment=0.67e-3)
        variant = run_workspace(
            WorkspaceStudy("table-moment", "", study.settings, ((key, table_tip, label, rung),)),
            ex,
        ).designs[0]
    save_figure(workspace_figure(result), ROOT / "figures" / "workspace.png")
    save_figure(shapes_figure(result), ROOT / "figures" / "shapes.png")
    data = workspace_json(result)
    data["tip_magnet_rod_with_table_moment"] = {
        "magnet_moment": 0.67e-3,
        "area_mm2": 1e6 * variant.area,
        "volume_mm3": 1e9 * variant.volume,
        "min_turning_radius_mm": 1e3 * variant.min_turning_radius,
        "u_turn_radius_mm": 1e3 * variant.u_turn_radius,
    }
    write_json(ROOT / "bench" / "workspace.json", data)
    for k, d in data["designs"].items():
        r_min, u_turn = d["min_turning_radius_mm"], d["u_turn_radius_mm"]
        print(f"{k:16s} {d['area_mm2']:7.1f} mm2 {d['volume_mm3']:8.0f} mm3", end=" ")
        print(f"r_min {r_min:.3f} mm  U-turn {u_turn:.3f} mm")
    print("tip magnet with 0.67 mA m2:", data["tip_magnet_rod_with_table_moment"])
    if args.bench:
        write_json(ROOT / "bench" / "workspace.timing.json", bench(args.bench))


if __name__ == "__main__":
    main()
