"""``magchain plan SCENE (--target X Y Z | --targets FILE.csv) [--method M] [--out FILE.json]
[--plot FILE.png]``: the magnet pose that brings the tip to a target (docs/cli.md)."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..designs.registry import design_of
from ..errors import InputError, SceneError
from ..outputs import check_writable, save_figure, write_json
from ..scene import PLAN_METHODS, Scene
from ..scene_io import load_scene

__all__ = ["read_targets", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plan`` subcommand."""
    p = sub.add_parser(
        "plan",
        help="magnet pose that brings the tip to a target (or a sequence of targets)",
        description="Plan the external magnet's pose (centre and dipole direction) that brings "
        "the tip of the scene's robot to a target, then move the magnet there from the scene's "
        "[magnet] pose and report the equilibrium the chain reaches.",
    )
    p.add_argument("scene", help="scene file (TOML) with a [magnet] table and optionally [plan]")
    p.add_argument(
        "--target",
        nargs="+",
        metavar="X",
        help="tip target X Y Z in m, world frame (overrides [plan] target)",
    )
    p.add_argument(
        "--targets",
        metavar="FILE.csv",
        help="a trajectory: one target x,y,z (m) per row, header optional; each planned from "
        "the previous pose and shape",
    )
    p.add_argument(
        "--method", choices=PLAN_METHODS, help="planning method (default: [plan] method or outer)"
    )
    p.add_argument("--out", help="write the JSON here (default: standard output)")
    p.add_argument("--plot", help="draw the chain, the target(s) and the magnet into this image")
    p.set_defaults(run=run)


def _target_arg(values: list[str]) -> NDArray[np.float64]:
    if len(values) != 3:
        raise InputError("--target", f"needs 3 numbers X Y Z in m; instead received {len(values)}")
    out = []
    for v in values:
        try:
            x = float(v)
        except ValueError:
            raise InputError("--target", f"must be numbers; instead received {v!r}") from None
        if not math.isfinite(x):
            raise InputError("--target", f"must be finite; instead received {v!r}")
        out.append(x)
    return np.asarray(out)


def read_targets(path: str | Path) -> NDArray[np.float64]:
    """Targets from a CSV file: columns x, y, z in m, one target per row.

    A first row that is not numeric is a header; blank rows and lines starting with ``#`` are
    skipped. Raises :class:`InputError` naming the file and the row (counted without them).

    Returns
    -------
    ndarray, shape (k, 3)
        Targets in m (k >= 1).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(str(path), f"cannot be read ({err})") from None
    lines = [ln for ln in text.splitlines() if not ln.lstrip().startswith("#")]
    rows = [r for r in csv.reader(lines) if any(c.strip() for c in r)]
    out = []
    for k, row in enumerate(rows, start=1):
        cells = [c.strip() for c in row]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if k == 1 and len(rows) > 1:
                continue  # a header
            raise InputError(
                f"{path}: row {k}", f"must hold 3 numbers x,y,z in m; instead received {row!r}"
            ) from None
        if len(values) != 3:
            raise InputError(
                f"{path}: row {k}", f"must have 3 columns x,y,z; instead received {len(values)}"
            )
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{path}: row {k}", f"must be finite; instead received {row!r}")
        out.append(values)
    if not out:
        raise InputError(str(path), "holds no targets")
    return np.asarray(out, dtype=float)


PLAN_FIDELITIES = ("full", "exact", "auto")
"""``[model] fidelity`` values planning supports: the dipole model, or (``exact``, ``auto``)
planning on it with the realized shape on the exact field (:mod:`magchain.plan.exact`)."""


def _planner(scene: Scene, path: str, method: str | None) -> Any:
    """The planner for ``scene``: a :class:`Planner` on the dipole model (``fidelity =
    "full"``), or an :class:`ExactFieldPlanner` around it (``"exact"``, ``"auto"``)."""
    from ..plan.exact import ExactFieldPlanner
    from ..plan.planner import Planner
    from ..plan.problem import DEFAULT_METHOD, PlanConstraints, PlanOptions
    from ..scenes.ladder import rung_solver
    from ..scenes.solvers import solver_for

    env = scene.steps[0]
    if env.magnet is None:
        raise SceneError(path, "magnet", "planning needs a [magnet] table (the magnet to move)")
    if not design_of(scene.robot).plannable:
        raise SceneError(path, "robot.design", "planning is implemented for ball chains only")
    requested = scene.model.fidelity
    if requested not in PLAN_FIDELITIES:
        raise SceneError(
            path,
            "model.fidelity",
            f"planning supports {', '.join(map(repr, PLAN_FIDELITIES))} (the dipole model, or "
            f"planning on it with the shape realized on the exact field); instead received "
            f"{requested!r}",
        )
    settings = scene.plan
    opts: dict[str, Any] = {"method": method or settings.method or DEFAULT_METHOD}
    if settings.regularization is not None:
        opts["regularization"] = settings.regularization
    planner = Planner(
        solver_for(scene.robot, "full"),
        scene.base,
        env,
        PlanConstraints.from_settings(settings, env.magnet),
        PlanOptions(**opts),
    )
    if requested == "full":
        return planner
    shape = (env.magnet.diameter, env.magnet.length)
    return ExactFieldPlanner(planner, rung_solver(scene.robot, "exact", magnet=shape))


def _model_json(scene: Scene, results: list[Any], corrections: list[int] | None) -> dict:
    """The ``"model"`` object of the plan JSON: which field the realized shapes used, and the
    dipole model's largest relative field error at them."""
    from ..physics.cylinder import DIPOLE_ERROR_LIMIT
    from ..scenes.fidelity import dipole_range

    mag = scene.steps[0].magnet
    worst = 0.0
    for r in results:
        if r.equilibrium.success:
            at_pose = mag.moved(r.pose.position, r.pose.direction)
            worst = max(worst, dipole_range(at_pose, r.equilibrium.positions)[0])
    exact = corrections is not None
    warnings = []
    if not exact and worst > DIPOLE_ERROR_LIMIT:
        warnings.append(
            f"the dipole model of the magnet is off by {100 * worst:.1f} % at the chain "
            f'(> {100 * DIPOLE_ERROR_LIMIT:.0f} %; use fidelity = "auto" or "exact")'
        )
    out: dict[str, Any] = {
        "name": "exact" if exact else "full",
        "planning_model": "full",
        "requested": scene.model.fidelity,
        "dipole_error": worst,
        "warnings": warnings,
    }
    if exact:
        out["corrections"] = corrections
    return out


def run(args: argparse.Namespace) -> int:
    """Plan, write JSON (and the figure); 0 if every target was reached, else 1."""
    from ..plan.exact import ExactFieldPlanner
    from ..plan.output import plan_json, trajectory_json

    if args.target is not None and args.targets is not None:
        raise InputError("--targets", "give --target or --targets, not both")
    targets = None
    if args.targets is not None:
        targets = read_targets(args.targets)
    target = _target_arg(args.target) if args.target is not None else None
    scene = load_scene(args.scene)
    if targets is None and target is None:
        if scene.plan.target is None:
            raise SceneError(
                args.scene, "plan.target", "missing: give --target X Y Z or a [plan] target"
            )
        target = np.asarray(scene.plan.target)
    check_writable(args.out, "--out")
    check_writable(args.plot, "--plot")
    planner = _planner(scene, args.scene, args.method)
    exact = isinstance(planner, ExactFieldPlanner)
    start = planner.start_state()
    corrections: list[int] | None = None
    try:
        if exact and targets is None:
            res, _, c = planner.plan(target, start)
            results, corrections = [res], [c]
        elif exact:
            results, corrections = planner.plan_trajectory(targets, start)
        elif targets is None:
            results = [planner.plan(target, start)]
        else:
            results = planner.plan_trajectory(targets, start)
    except InputError as err:
        raise err.in_file(args.scene) from None
    if targets is None:
        out = {**plan_json(results[0]), "scene": scene.name}
    else:
        out = trajectory_json(results, scene.name)
    out["model"] = _model_json(scene, results, corrections)
    for w in out["model"]["warnings"]:
        print(f"magchain: warning: {args.scene}: {w}", file=sys.stderr)
    write_json(args.out, out)
    if args.plot:
        from ..plots.plan import plan_figure

        start_eq = start.exact if exact else start.eq
        save_figure(plan_figure(scene, results, start_eq), args.plot)
    return 0 if all(r.reached for r in results) else 1
