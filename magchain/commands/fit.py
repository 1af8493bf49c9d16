"""``magchain fit SCENE [--measured FILE.csv] [--out FILE.json] [--plot FILE.png]``."""

from __future__ import annotations

import argparse

from ..errors import InputError
from ..outputs import Outputs, check_outputs
from ..scene_io import load_scene

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``fit`` subcommand."""
    p = sub.add_parser(
        "fit", help="compare a scene's shapes with measured ones and estimate unknown values"
    )
    p.add_argument("scene", help="scene file (TOML) with a [fit] table")
    p.add_argument("--measured", help="CSV step,x,y,z (m) of the measured centrelines")
    p.add_argument("--out", help="write the JSON here (default: standard output)")
    p.add_argument("--plot", help="draw measured and fitted shapes and the error per step here")
    p.add_argument("--quiet", action="store_true", help="no progress bar on standard error")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Fit, write JSON (and the figure); 0 converged, 1 not (or confounded), 2 bad input."""
    from ..fitting.estimate import fit

    inputs = [args.scene] + ([args.measured] if args.measured else [])
    check_outputs([("--out", args.out, "json"), ("--plot", args.plot, "figure")], inputs)
    scene = load_scene(args.scene)
    try:
        result = fit(scene, args.measured, progress=not args.quiet)
    except InputError as err:  # a CSV's errors name the CSV; the rest are the scene's
        raise err.in_file(args.scene) from None
    with Outputs() as out:
        out.text(args.out, result.to_json())
        if args.plot:
            out.figure(result.plot(), args.plot)
    return 0 if result.converged else 1
