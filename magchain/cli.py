"""The ``magchain`` command: one subcommand per module in :mod:`magchain.commands`.

Exit status (docs/cli.md): 0 success; 1 a solve did not converge, a target is unreachable or a
planning failed (the JSON is still written); 2 bad input (one line on standard error naming the
file and the key); 3 an internal error (a bug: one line, no traceback unless MAGCHAIN_DEBUG=1);
130 interrupted (Ctrl-C: queued work cancelled, workers ended, old outputs left as they were).

Every subcommand takes ``--verbose`` (the solvers' own output on standard output, silent
otherwise); ``solve``, ``plan`` and ``workspace`` take ``--large`` (run a problem above the
sizes of :data:`magchain.validate.LARGE_LIMITS` instead of refusing it).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from . import interrupt
from .errors import InputError
from .solve.ipopt import VERBOSE_VARIABLE  # set to 1 by --verbose; worker processes inherit it

__all__ = ["console", "main"]

COMMANDS = ("solve", "plan", "workspace", "bench", "fit")
"""Subcommand modules under magchain.commands, each with ``register(subparsers)``."""

EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
EXIT_INTERRUPTED = interrupt.EXIT_INTERRUPTED

LARGE_COMMANDS = ("solve", "plan", "workspace")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's usage errors are bad input: exit 2
        self.print_usage(sys.stderr)
        self.exit(EXIT_INPUT, f"magchain: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = _Parser(prog="magchain", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    for name, command in sub.choices.items():
        command.add_argument(
            "--verbose", action="store_true", help="show the solvers' own output (iterations)"
        )
        if name in LARGE_COMMANDS:
            command.add_argument(
                "--large",
                action="store_true",
                help="run a large problem (many spheres, steps, targets or sweeps) instead of "
                "refusing it",
            )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    restore = interrupt.install()
    saved = os.environ.get(VERBOSE_VARIABLE)
    if "matplotlib" not in sys.modules:  # figures only go to files: no window system needed
        os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        args = build_parser().parse_args(argv)
        if args.verbose:
            os.environ[VERBOSE_VARIABLE] = "1"
        return int(args.run(args))
    except InputError as err:
        print(f"magchain: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("magchain: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # a bug; say so in one line
        if os.environ.get("MAGCHAIN_DEBUG"):
            raise
        print(
            f"magchain: internal error: {type(err).__name__}: {err} "
            "(set MAGCHAIN_DEBUG=1 for a traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    finally:
        if saved is None:
            os.environ.pop(VERBOSE_VARIABLE, None)
        else:
            os.environ[VERBOSE_VARIABLE] = saved
        restore()


def console() -> None:
    """The ``magchain`` executable: :func:`main`, then exit with its status. After Ctrl-C the
    process ends at once (the command has already removed its temporary files and ended its
    workers): the interpreter's own teardown of a large solver session can take seconds."""
    code = main()
    if code == EXIT_INTERRUPTED and not _used_worker_processes():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def _used_worker_processes() -> bool:
    """Worker processes were started: multiprocessing's resource tracker must then see a normal
    exit, or it reports leaked semaphores (its state has no public accessor)."""
    tracker = sys.modules.get("multiprocessing.resource_tracker")
    return tracker is not None and getattr(tracker._resource_tracker, "_pid", None) is not None


if __name__ == "__main__":
    console()
