"""``magchain plan SCENE (--target X Y Z | --targets FILE.csv) [--method M] [--out FILE.json]
[--plot FILE.png]``: the magnet pose that brings the tip to a target (:func:`magchain.plan`)."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError, SceneError
from ..outputs import check_writable, save_figure, write_text
from ..scene import PLAN_METHODS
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


def run(args: argparse.Namespace) -> int:
    """Plan (:func:`magchain.plan`), write JSON (and the figure); 0 if every target was
    reached, else 1."""
    from .. import api

    if args.target is not None and args.targets is not None:
        raise InputError("--targets", "give --target or --targets, not both")
    targets = None
    if args.targets is not None:
        targets = read_targets(args.targets)
    target = _target_arg(args.target) if args.target is not None else None
    scene = load_scene(args.scene)
    if targets is None and target is None and scene.plan.target is None:
        raise SceneError(
            args.scene, "plan.target", "missing: give --target X Y Z or a [plan] target"
        )
    check_writable(args.out, "--out")
    check_writable(args.plot, "--plot")
    try:
        result = api.plan(scene, target, targets=targets, method=args.method)
    except InputError as err:
        raise err.in_file(args.scene) from None
    for w in result.warnings:
        print(f"magchain: warning: {args.scene}: {w}", file=sys.stderr)
    write_text(args.out, result.to_json())
    if args.plot:
        save_figure(result.plot(), args.plot)
    return 0 if result.reached else 1
