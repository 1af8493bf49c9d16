"""``magchain plan SCENE (--target X Y Z | --targets FILE.csv) [--method M] [--out FILE.json]
[--plot FILE.png]``: the magnet pose that brings the tip to a target (:func:`magchain.plan`)."""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError, SceneError
from ..outputs import Outputs, check_outputs
from ..scene import PLAN_METHODS
from ..scene_io import load_scene
from ..targets import parse_target, read_targets
from ..validate import check_scene_size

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
        help="a trajectory: one target x,y,z (m) per line, optional header x,y,z; each planned "
        "from the previous pose and shape",
    )
    p.add_argument(
        "--method", choices=PLAN_METHODS, help="planning method (default: [plan] method or outer)"
    )
    p.add_argument("--out", help="write the JSON here (default: standard output)")
    p.add_argument("--plot", help="draw the chain, the target(s) and the magnet into this image")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Plan (:func:`magchain.plan`), write JSON (and the figure); 0 if every target was
    reached, else 1."""
    from .. import api_plan as api

    if args.target is not None and args.targets is not None:
        raise InputError("--targets", "give --target or --targets, not both")
    inputs = [args.scene] + ([args.targets] if args.targets else [])
    check_outputs([("--out", args.out, "json"), ("--plot", args.plot, "figure")], inputs)
    targets = None
    if args.targets is not None:
        targets = read_targets(args.targets)
    target = parse_target(args.target) if args.target is not None else None
    scene = load_scene(args.scene)
    if targets is None and target is None and scene.plan.target is None:
        raise SceneError(
            args.scene, "plan.target", "missing: give --target X Y Z or a [plan] target"
        )
    try:
        check_scene_size(scene, args.large, 0 if targets is None else len(targets))
    except InputError as err:
        raise err if err.key == "--targets" else err.in_file(args.scene) from None
    try:
        result = api.plan(scene, target, targets=targets, method=args.method)
    except InputError as err:
        raise err.in_file(args.scene) from None
    for w in result.warnings:
        print(f"magchain: warning: {args.scene}: {w}", file=sys.stderr)
    with Outputs() as out:
        out.text(args.out, result.to_json())
        if args.plot:
            out.figure(result.plot(), args.plot)
    return 0 if result.reached else 1
