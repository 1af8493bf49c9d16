"""The ``magchain`` command: one subcommand per module in :mod:`magchain.commands`.

Exit status (docs/cli.md): 0 success; 1 a solve did not converge, a target is unreachable or a
planning failed (the JSON is still written); 2 bad input (one line on standard error naming the
file and the key); 3 an internal error (a bug: one line, no traceback unless MAGCHAIN_DEBUG=1).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from .errors import InputError

__all__ = ["main"]

COMMANDS = ("solve", "plan", "workspace", "bench", "fit")
"""Subcommand modules under magchain.commands, each with ``register(subparsers)``."""

EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    if "matplotlib" not in sys.modules:  # figures only go to files: no window system needed
        os.environ.setdefault("MPLBACKEND", "Agg")
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args))
    except InputError as err:
        print(f"magchain: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("magchain: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # a bug; say so in one line
        if os.environ.get("MAGCHAIN_DEBUG"):
            raise
        print(
            f"magchain: internal error: {type(err).__name__}: {err} "
            "(set MAGCHAIN_DEBUG=1 for a traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
