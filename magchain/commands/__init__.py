"""Subcommands of the ``magchain`` command line; each module has ``register(subparsers)``."""
