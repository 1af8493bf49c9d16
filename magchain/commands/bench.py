"""``magchain bench [--quick] --out DIR``: speed against accuracy, and where methods fail.

Writes into DIR:

- ``results.csv``: every (model, method) pair on the fixed suite (:mod:`magchain.bench.suite`),
  columns ``scene, model, method, time_s, error_m, success, stable_ok`` then magchain's
  extensions (:data:`magchain.bench.runner.COLUMNS`);
- ``time_vs_error.png`` (Pareto front marked) and ``time_vs_length.png`` (log-log, per method);
- ``auto.csv`` and ``auto.md``: ``fidelity = "auto"`` against ``"full"`` on whole scenes
  (:mod:`magchain.bench.auto`);
- ``failures.csv`` and ``failures.md``: the hard scenes, method × scene
  (:mod:`magchain.bench.failures`).

``--quick`` runs a reduced suite (under 2 minutes); the full one takes under 10 minutes on a
quiet 2-core machine. Progress goes to standard error. Exit status 0 when every reference solve
succeeded, 1 otherwise (the files are written either way).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import InputError
from ..outputs import check_writable, save_figure, write_text

__all__ = ["PARTS", "register", "run"]

PARTS = ("suite", "auto", "failures")
"""The parts of the bench: (model, method) pairs and charts, auto against full, hard scenes."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = sub.add_parser(
        "bench",
        help="time and error of every (model, method) pair; where methods fail",
        epilog="exit status: 0 when every reference solve succeeded, 1 otherwise",
    )
    p.add_argument("--out", required=True, help="directory for results.csv, charts, failures")
    p.add_argument("--quick", action="store_true", help="reduced suite (under 2 minutes)")
    p.add_argument("--methods", nargs="+", metavar="NAME", help="only these methods (default: all)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per pair")
    p.add_argument("--no-failures", action="store_true", help="skip the hard-scene table")
    p.add_argument(
        "--only",
        nargs="+",
        choices=PARTS,
        metavar="PART",
        help=f"run only these parts ({', '.join(PARTS)}; default: all), keeping the other "
        "files in --out",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the bench; 0 when every reference solve succeeded, 1 otherwise (the files are
    written either way; the failed references are named on standard error)."""
    from ..bench.auto import auto_csv, auto_markdown, auto_scenes, run_auto
    from ..bench.charts import time_vs_error_figure, time_vs_length_figure
    from ..bench.failures import failure_cases, failures_csv, failures_markdown, run_failures
    from ..bench.runner import rows_csv, run_suite
    from ..bench.suite import bench_suite
    from ..solve.methods import check_method

    out = Path(args.out)
    check_writable(out, "--out", directory=True)
    methods = None
    if args.methods:
        methods = [check_method(m) for m in args.methods]
    repeats = args.repeats if args.repeats is not None else (2 if args.quick else 3)
    if repeats < 1:
        raise InputError("--repeats", f"must be >= 1; instead received {repeats}")

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    parts = set(args.only or PARTS)
    if args.no_failures:
        parts.discard("failures")
    failed: list[str] = []  # the scenes whose reference solve failed
    t0 = time.perf_counter()
    if "suite" in parts:
        rows = run_suite(bench_suite(args.quick), methods, repeats, say)
        write_text(out / "results.csv", rows_csv(rows))
        save_figure(time_vs_error_figure(rows), out / "time_vs_error.png")
        save_figure(time_vs_length_figure(rows), out / "time_vs_length.png")
        failed += sorted({r.scene for r in rows if not r.reference_ok})
        say(f"bench: {len(rows)} rows in {time.perf_counter() - t0:.0f} s -> {out / 'results.csv'}")
    if "auto" in parts:
        t1 = time.perf_counter()
        auto_rows = run_auto(auto_scenes(args.quick), progress=say, repeats=repeats)
        write_text(out / "auto.csv", auto_csv(auto_rows))
        write_text(out / "auto.md", auto_markdown(auto_rows))
        failed += [f"auto: {r.scene}" for r in auto_rows if not r.reference_ok]
        say(f"bench: auto against full in {time.perf_counter() - t1:.0f} s -> {out / 'auto.md'}")
    if "failures" in parts:
        t1 = time.perf_counter()
        outcomes = run_failures(failure_cases(args.quick), methods, say)
        write_text(out / "failures.csv", failures_csv(outcomes))
        write_text(out / "failures.md", failures_markdown(outcomes))
        failed += sorted({f"hard: {o.scene}" for o in outcomes if not o.reference_ok})
        say(f"bench: hard scenes in {time.perf_counter() - t1:.0f} s -> {out / 'failures.md'}")
    say(f"bench: done in {time.perf_counter() - t0:.0f} s")
    if failed:
        say(f"bench: the reference solve failed: {', '.join(failed)}")
        return 1
    return 0
