"""Parsed TOML tables: checks of unknown and missing keys, and a table as keyword arguments."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .errors import InputError

__all__ = ["check_keys", "keywords"]


def check_keys(
    table: Mapping[str, Any], allowed: set[str], prefix: str, required: tuple[str, ...] = ()
) -> None:
    """Raise :class:`InputError` for a key of ``table`` not in ``allowed`` or a missing
    ``required`` key, named ``prefix.key`` (``key`` when ``prefix`` is empty)."""
    for k in table:
        if k not in allowed:
            raise InputError(
                f"{prefix}.{k}" if prefix else k,
                f"unknown key (allowed: {', '.join(sorted(allowed))})",
            )
    for k in required:
        if k not in table:
            raise InputError(f"{prefix}.{k}" if prefix else k, "missing")


def keywords(table: Mapping[str, Any]) -> dict[str, Any]:
    """A ``[robot]`` table as keyword arguments of its design's class (without ``design``)."""
    return {k: v for k, v in table.items() if k != "design"}
