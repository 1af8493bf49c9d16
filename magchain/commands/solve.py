"""``magchain solve SCENE [--out FILE.json] [--plot FILE.png]``."""

from __future__ import annotations

import argparse
import os
import sys

from ..errors import InputError
from ..outputs import check_writable, save_figure, write_json
from ..scene_io import load_scene
from ..scenes.solve import scene_json, solve_scene
from ..solve.codegen import COMPILE_ENV, POLICIES, compile_policy

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``solve`` subcommand."""
    p = sub.add_parser("solve", help="static shape of a scene's robot, step by step")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", help="write the JSON here (default: standard output)")
    p.add_argument("--plot", help="draw side and top views into this image file")
    p.add_argument(
        "--compile",
        choices=POLICIES,
        help=f"compiled solver functions: auto (default: where a C compiler exists), on, off "
        f"(interpreted); overrides ${COMPILE_ENV}",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Solve, write JSON (and the figure); 0 if every step converged, else 1."""
    if args.compile:
        os.environ[COMPILE_ENV] = args.compile
    compile_policy()  # a bad $MAGCHAIN_COMPILE is bad input, named before any work
    scene = load_scene(args.scene)
    check_writable(args.out, "--out")
    check_writable(args.plot, "--plot")
    try:
        result = solve_scene(scene)
    except InputError as err:  # e.g. an unknown [model] fidelity: name the file too
        raise err.in_file(args.scene) from None
    write_json(args.out, scene_json(result))
    for note in result.model.get("warnings", []):  # e.g. the dipole model out of its range
        print(f"magchain: warning: {args.scene}: {note}", file=sys.stderr)
    if args.plot:
        from ..plots.scene import solve_figure

        save_figure(solve_figure(scene, result.steps), args.plot)
    return 0 if result.success else 1
