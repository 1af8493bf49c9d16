"""``magchain workspace``: not implemented yet."""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``workspace`` subcommand."""
    p = sub.add_parser("workspace", help="(not implemented yet)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Not implemented yet."""
    raise NotImplementedError("magchain workspace is not implemented yet")
