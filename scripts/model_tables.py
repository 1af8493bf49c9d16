"""The model-validation tables of docs/model.md: the dipole model's range and the skin wall.

Writes two Markdown tables into ``bench/`` (copied into the docs by ``scripts/docs_tables.py``):

- ``bench/dipole_range.md``: the largest relative error of the point-dipole field of the
  validation magnet against its exact cylinder field, over all directions from its centre, at
  distances of 1 … 4 magnet diameters.
- ``bench/validation.md``: the predicted tips of the shipped validation scenes for three assumed
  skin walls, and how far the paper's dipole model (``fidelity = "full"``) puts the spheres from
  the exact field's shapes.

    python scripts/model_tables.py            # about half a minute on 2 cores
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from magchain.errors import InputError
from magchain.physics.cylinder import dipole_error
from magchain.scene_io import parse_scene
from magchain.scenes.solve import solve_scene

ROOT = Path(__file__).resolve().parent.parent
SCENES = ("validation_down.toml", "validation_up.toml")
WALLS_M = (0.3e-3, 0.5e-3, 0.8e-3)
"""Skin walls compared (m); 0.5 mm is the shipped scenes' assumption."""
DISTANCES_D = (1.0, 1.5, 2.0, 3.0, 4.0)
"""Distances from the magnet's centre, in magnet diameters."""


def dipole_range_table(magnet: dict[str, Any], polar_samples: int = 721) -> str:
    """The dipole model's largest relative field error at each of :data:`DISTANCES_D`.

    The cylinder is axially symmetric, so the error depends only on the polar angle from its
    axis: ``polar_samples`` angles in [0, π] in one plane through the axis.
    """
    d, length, br = magnet["diameter"], magnet["length"], magnet["remanence"]
    theta = np.linspace(0.0, np.pi, polar_samples)
    dirs = np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)])
    out = [
        f"Validation magnet: cylinder {1e3 * d:.1f} mm × {1e3 * length:.1f} mm, Br = {br} T "
        f"(`scripts/model_tables.py`, {polar_samples} directions from its axis).",
        "",
        "| distance from the centre | largest dipole error | on the axis | in the mid-plane |",
        "|---|---:|---:|---:|",
    ]
    for k in DISTANCES_D:
        err = dipole_error(k * d * dirs, d, length, br, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
        mid = err[np.argmin(np.abs(theta - np.pi / 2))]
        out.append(
            f"| {k:g} D ({1e3 * k * d:.1f} mm) | {100 * err.max():.1f} % | "
            f"{100 * err[0]:.1f} % | {100 * mid:.1f} % |"
        )
    return "\n".join(out)


def _solve(data: dict[str, Any], name: str, **robot: Any) -> Any:
    """Solve the scene ``data`` with ``robot`` keys and the ``[model]`` table replaced."""
    data = {**data, "robot": {**data["robot"], **robot.pop("robot_keys", {})}}
    if "fidelity" in robot:
        data["model"] = {**data.get("model", {}), "fidelity": robot.pop("fidelity")}
    return solve_scene(parse_scene(data, default_name=name))


def validation_table(problems: Path) -> str:
    """Tips (x, z) in mm for each assumed skin wall, and the dipole model's shape error."""
    rows: list[list[str]] = []
    moves: list[float] = []
    dipole_moves: list[tuple[str, float]] = []
    for file in SCENES:
        data = tomllib.loads((problems / file).read_text(encoding="utf-8"))
        name = file.removesuffix(".toml")
        by_wall = [_solve(data, name, robot_keys={"skin_thickness": t}) for t in WALLS_M]
        full = _solve(data, name, fidelity="full")
        shipped = by_wall[WALLS_M.index(0.5e-3)]
        dipole_moves.append(
            (
                name,
                max(
                    float(np.max(np.linalg.norm(a.positions - b.positions, axis=1)))
                    for a, b in zip(full.steps, shipped.steps, strict=True)
                ),
            )
        )
        for i, label in enumerate(env.label for env in shipped.scene.steps):
            cells = []
            tips = []
            for result in by_wall:
                eq = result.steps[i]
                tips.append(eq.tip)
                flag = "" if eq.stable and eq.success else " (not stable)"
                flag += " snap" if eq.snap else ""
                cells.append(f"({1e3 * eq.tip[0]:.2f}, {1e3 * eq.tip[2]:.2f}){flag}")
            if not any(r.steps[i].snap for r in by_wall):
                moves.append(max(float(np.linalg.norm(a - tips[0])) for a in tips))
            rows.append([f"{name.removeprefix('validation_')}, {label or i}", *cells])
    walls = " | ".join(
        f"wall {1e3 * t:.1f} mm" + (" (shipped)" if t == 0.5e-3 else "") for t in WALLS_M
    )
    out = [
        "Predicted tips (x, z) in mm, `fidelity` as shipped (`auto`: the exact cylinder field), "
        "for three skin walls (`scripts/model_tables.py`).",
        "",
        f"| scene, step | {walls} |",
        "|---|" + "---|" * len(WALLS_M),
        *("| " + " | ".join(r) + " |" for r in rows),
        "",
        f"Over walls of {1e3 * WALLS_M[0]:.1f}–{1e3 * WALLS_M[-1]:.1f} mm the tip moves by up to "
        f"{1e3 * max(moves):.2f} mm on the steps that do not snap. With the paper's dipole "
        'model (`fidelity = "full"`) '
        "instead of the exact field, the spheres of the shipped scenes move by up to "
        + ", ".join(f"{1e3 * m:.2f} mm ({n})" for n, m in dipole_moves)
        + ".",
    ]
    return "\n".join(out)


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, path)
    print(f"model_tables: wrote {path}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=Path, default=ROOT / "problems")
    ap.add_argument("--out", type=Path, default=ROOT / "bench")
    args = ap.parse_args(argv)
    try:
        data = tomllib.loads((args.problems / SCENES[0]).read_text(encoding="utf-8"))
        _write(args.out / "dipole_range.md", dipole_range_table(data["magnet"]))
        _write(args.out / "validation.md", validation_table(args.problems))
    except InputError as err:
        print(f"model_tables: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
