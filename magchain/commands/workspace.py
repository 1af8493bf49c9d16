"""``magchain workspace SCENE [--out FILE.json] [--plot FILE.png] [--workers N | --scheduler A]``.

Computes the paper's workspace (boundaries A, B, C; area, volume of revolution, smallest turning
radius) of every design in a workspace file (``[workspace]`` + ``[[designs]]``, e.g.
``problems/design_comparison.toml``) or of the robot of an ordinary scene with a uniform field.
The JSON goes to ``--out`` (else standard output); a summary table and a progress bar go to
standard error (the bar only on a terminal, neither with ``--quiet``).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace

from tqdm import tqdm

from ..errors import InputError
from ..executor import make_executor
from ..outputs import Outputs, check_outputs
from ..validate import check_size
from ..workspace import (
    WorkspaceSettings,
    load_workspace,
    run_workspace,
    workspace_json,
    workspace_tasks,
)

__all__ = ["register", "run", "summary_table"]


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


def summary_table(data: dict) -> str:
    """A plain-text table of the workspace JSON's headline numbers."""
    bound = data["revolute_bound_mm2"]
    rows = [
        f"{'design':<16}{'area mm2':>10}{'of bound':>10}{'volume mm3':>12}"
        f"{'r_min C mm':>12}{'r_min B mm':>12}{'U-turn mm':>11}  status"
    ]
    for key, d in data["designs"].items():
        status = "ok" if d["converged"] and d["stable"] else "NOT CONVERGED/STABLE"
        if d["snaps"]:
            status += f", {d['snaps']} snap(s)"
        rows.append(
            f"{key:<16}{d['area_mm2']:>10.1f}{d['area_fraction']:>10.1%}{d['volume_mm3']:>12.0f}"
            f"{d['min_turning_radius_mm']:>12.3f}{d['full_length_turning_radius_mm']:>12.3f}"
            f"{d['u_turn_radius_mm']:>11.3f}  {status}"
        )
    rows.append(f"revolute-joint bound pi L^2/2 = {bound:.1f} mm2; {data['time_s']:.1f} s")
    return "\n".join(rows) + "\n"


def _where(args: argparse.Namespace) -> str:
    if args.scheduler:
        return f"dask scheduler {args.scheduler}"
    if args.workers == 0:
        return "serial"
    return f"{args.workers or os.cpu_count() or 1} local processes"


def run(args: argparse.Namespace) -> int:
    """Compute, write the JSON (and the figure); 0 if every solve converged to a stable shape."""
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
    with (
        make_executor(args.workers, args.scheduler) as executor,
        tqdm(
            total=len(tasks),
            desc="workspace",
            unit="sweep",
            file=sys.stderr,
            disable=not show,
        ) as bar,
    ):
        result = run_workspace(study, executor, on_done=lambda _r: bar.update())
    result = replace(result, executor=_where(args))
    data = workspace_json(result)
    with Outputs() as out:
        out.json(args.out, data)
        if args.plot:
            from ..plots.workspace import workspace_figure

            out.figure(workspace_figure(result), args.plot)
    if not args.quiet:
        sys.stderr.write(summary_table(data))
    return 0 if result.success else 1
