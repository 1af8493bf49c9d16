"""``magchain solve SCENE [--out FILE.json] [--plot FILE.png]``: :func:`magchain.solve`."""

from __future__ import annotations

import argparse
import os
import sys

from ..errors import InputError
from ..outputs import Outputs, check_outputs
from ..validate import check_scene_size

__all__ = ["register", "run"]

COMPILE_CHOICES = ("auto", "on", "off")
"""``--compile``: the policies of :func:`magchain.solve.codegen.compile_policy`."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``solve`` subcommand."""
    p = sub.add_parser("solve", help="static shape of a scene's robot, step by step")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", help="write the JSON here (default: standard output)")
    p.add_argument("--plot", help="draw side and top views into this image file")
    p.add_argument(
        "--compile",
        choices=COMPILE_CHOICES,
        help="compiled solver functions: auto (default: where a C compiler exists), on, off "
        "(interpreted); overrides $MAGCHAIN_COMPILE",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Solve, write JSON (and the figure); 0 if every step converged, else 1."""
    from .. import api
    from ..scene_io import load_scene
    from ..solve.codegen import COMPILE_ENV, compile_policy

    if args.compile:
        os.environ[COMPILE_ENV] = args.compile
    compile_policy()  # a bad $MAGCHAIN_COMPILE is bad input, named before any work
    check_outputs([("--out", args.out, "json"), ("--plot", args.plot, "figure")], [args.scene])
    scene = load_scene(args.scene)
    try:
        check_scene_size(scene, args.large)
        result = api.solve(scene)
    except InputError as err:  # e.g. an unknown [model] fidelity: name the file too
        raise err.in_file(args.scene) from None
    with Outputs() as out:
        out.text(args.out, result.to_json())
        if args.plot:
            out.figure(result.plot(), args.plot)
    for note in result.warnings:  # e.g. the dipole model out of its range
        print(f"magchain: warning: {args.scene}: {note}", file=sys.stderr)
    return 0 if result.success else 1
