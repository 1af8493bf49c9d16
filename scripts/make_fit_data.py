"""Write problems/validation_measured.csv: synthetic measured centrelines for validation_fit.toml.

The shapes of problems/validation_fit.toml are solved at the "true" values in :data:`TRUTH`
(instead of the scene's), then tracked as a webcam would (magchain.fitting.synthetic.WEBCAM:
0.15 mm per coordinate in the x-z image plane, correlated over 1 mm along the curve, a point
every 0.1 mm), with a fixed seed::

    python scripts/make_fit_data.py [--seed 7] [--out problems/validation_measured.csv]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from magchain.fitting.estimate import FitProblem  # noqa: E402
from magchain.fitting.measured import write_measured  # noqa: E402
from magchain.fitting.synthetic import camera_centreline  # noqa: E402
from magchain.outputs import write_text  # noqa: E402
from magchain.scene_io import load_scene  # noqa: E402

SCENE = ROOT / "problems" / "validation_fit.toml"
TRUTH = {
    "robot.skin_thickness": [0.65e-3],
    "magnet.remanence": [1.43],
    "magnet.offset": [0.0, 0.0, -0.002],
}
"""The values the synthetic shapes are solved at, SI."""


def true_shapes(scene, truth):
    """Every step's equilibrium of ``scene`` at the parameter values ``truth``."""
    placeholder = [np.zeros((2, 3)) for _ in scene.steps]
    problem = FitProblem(scene, placeholder, scene.fit.parameters)
    theta = np.concatenate(
        [np.asarray(truth[p.name], dtype=float)[p.free] for p in problem.map.parameters]
    )
    sweep = problem.sweep(theta)
    if not sweep.ok:
        raise SystemExit("make_fit_data: the true shapes did not solve")
    return sweep.steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default=str(ROOT / "problems" / "validation_measured.csv"))
    args = ap.parse_args(argv)
    scene = load_scene(SCENE)
    scene = replace(scene, fit=replace(scene.fit, measured=None))
    rng = np.random.default_rng(args.seed)
    lines = [camera_centreline(eq.positions, eq.tip, rng) for eq in true_shapes(scene, TRUTH)]
    write_text(args.out, write_measured(lines))
    print(f"wrote {args.out}: {sum(len(x) for x in lines)} points, {len(lines)} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
