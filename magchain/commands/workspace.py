"""``magchain workspace SCENE [--out FILE.json] [--plot FILE.png] [--workers N | --scheduler A]``.

Computes the paper's workspace (boundaries A, B, C; area, volume of revolution, smallest turning
radius) of every design in a workspace file (``[workspace]`` + ``[[designs]]``, e.g.
``problems/design_comparison.toml``) or of the robot of an ordinary scene with a uniform field.
The JSON goes to ``--out`` (else standard output); a summary table and a progress bar go to
standard error (the bar only on a terminal, neither with ``--quiet``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from ..errors import InputError
from ..outputs import Outputs, check_outputs
from ..validate import check_size

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``workspace`` subcommand."""
    p = sub.add_parser(
        "workspace",
        help="workspace (boundaries A, B, C, area, volume, turning radius) of each design",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scene", help="workspace or scene file (TOML)")
    p.add_argument("--out", help="write the JSON here (default: standard output)")
    p.add_argument("--plot", help="draw the workspaces and sampled shapes into this image file")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: one per CPU; 0: in this process)",
    )
    p.add_argument(
        "--scheduler",
        help="run the tasks on a dask.distributed cluster at this address (tcp://host:port)",
    )
    p.add_argument(
        "--angle-step",
        type=float,
        default=None,
        metavar="DEG",
        help="field angle step in degrees (overrides the file)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Compute (:func:`magchain.workspace`), write the JSON (and the figure); 0 if every solve
    converged to a stable shape."""
    from tqdm import tqdm

    from .. import api_workspace as api
    from ..workspace import WorkspaceSettings, load_workspace, workspace_tasks

    check_outputs([("--out", args.out, "json"), ("--plot", args.plot, "figure")], [args.scene])
    study = load_workspace(args.scene)
    if args.angle_step is not None:
        try:
            settings = WorkspaceSettings(
                study.settings.field_strength, study.settings.lengths, args.angle_step
            )
        except InputError as err:
            raise InputError("--angle-step", err.message) from None
        study = replace(study, settings=settings)
    tasks = workspace_tasks(study)
    solves = sum(len(study.settings.angles_deg(length)) for _, _, length, _ in tasks)
    check_size(args.scene, solves, "solves", args.large)
    show = not args.quiet and sys.stderr.isatty()
    with tqdm(desc="workspace", unit="sweep", file=sys.stderr, disable=not show) as bar:

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        result = api.workspace(
            study, workers=args.workers, scheduler=args.scheduler, progress=progress
        )
    with Outputs() as out:
        out.text(args.out, result.to_json())
        if args.plot:
            out.figure(result.plot(), args.plot)
    if not args.quiet:
        sys.stderr.write(result.summary())
    return 0 if result.success else 1
