"""Reproduce the paper's model-validation figure (Sec. IV.A): all eight predicted shapes.

Solves ``problems/validation_down.toml`` (magnet dipole +x, ψ = 0 → 90°) and
``problems/validation_up.toml`` (dipole −x, ψ = 90 → 30°) by continuation, draws them in the x–z
plane and writes the figure and a JSON of the tips.

    python scripts/validation_figure.py --out figures/validation.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from magchain.errors import InputError
from magchain.outputs import save_figure, write_json
from magchain.plots.scene import draw_robot
from magchain.scene_io import load_scene
from magchain.scenes.solve import scene_json, solve_scene

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "figures" / "validation.png"))
    ap.add_argument("--json", default=None, help="also write the solved steps here")
    ap.add_argument("--problems", default=str(ROOT / "problems"))
    args = ap.parse_args(argv)
    try:
        scenes = [
            load_scene(Path(args.problems) / f)
            for f in ("validation_down.toml", "validation_up.toml")
        ]
    except InputError as err:
        print(f"validation_figure: {err}", file=sys.stderr)
        return 2
    fig, ax = plt.subplots(figsize=(7.5, 6.0), constrained_layout=True)
    cmaps = (plt.cm.Blues, plt.cm.Oranges)
    out = {}
    ok = True
    for scene, cmap in zip(scenes, cmaps, strict=True):
        result = solve_scene(scene)
        ok &= result.success
        out[scene.name] = scene_json(result)
        shades = cmap(np.linspace(0.45, 0.95, len(result.steps)))
        for env, eq, c in zip(scene.steps, result.steps, shades, strict=True):
            tag = "" if eq.stable else " (unstable)"
            tag += " (snap)" if eq.snap else ""
            draw_robot(
                ax,
                eq,
                scene.robot,
                "side",
                color=c,
                arrows=False,
                label=f"{scene.name}: {env.label}{tag}",
            )
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.set_title("Model validation (paper Sec. IV.A): predicted shapes, side view")
    save_figure(fig, args.out)
    if args.json:
        write_json(args.json, out)
    print(f"wrote {args.out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
