"""``magchain navigate SCENE [--out FILE.json] [--plot FILE.png] [--animate FILE.gif]``."""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError
from ..outputs import Outputs, check_outputs

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``navigate`` subcommand."""
    p = sub.add_parser(
        "navigate", help="quasi-static insertion through a lumen, steered into a branch"
    )
    p.add_argument("scene", help="navigation scene file (TOML, with [lumen] and [insertion])")
    p.add_argument("--out", help="write the JSON here (default: standard output)")
    p.add_argument("--plot", help="draw the insertion sequence over the lumen into this image")
    p.add_argument("--animate", help="write the insertion as an animated GIF here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on standard error")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Insert, write JSON (and the figure, the GIF); 0 entered, 1 missed/stuck/failed."""
    from ..api_navigation import navigate
    from ..navigation.scene_io import load_navigation

    outputs = [
        ("--out", args.out, "json"),
        ("--plot", args.plot, "figure"),
        ("--animate", args.animate, "animation"),
    ]
    check_outputs(outputs, [args.scene])
    nav = load_navigation(args.scene)
    bar = None
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(nav.insertion.lengths), desc=nav.name, unit="step", file=sys.stderr)

        def progress(done: int, total: int) -> None:
            bar.n = done
            bar.refresh()

    try:
        result = navigate(nav, progress=progress)
    except InputError as err:
        raise err.in_file(args.scene) from None
    finally:
        if bar is not None:
            bar.close()
    with Outputs() as out:
        out.text(args.out, result.to_json())
        if args.plot:
            out.figure(result.plot(), args.plot)
        if args.animate:
            from ..plots.navigation import animate_insertion

            out.animation(args.animate, lambda tmp: animate_insertion(result.run, tmp))
    return 0 if result.status == "entered" else 1
