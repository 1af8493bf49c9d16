"""Checks of parsed TOML tables: unknown and missing keys, and pairs of alternative keys."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .errors import InputError

__all__ = ["check_keys", "one_of"]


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


def one_of(t: Mapping[str, Any], given: str, derived: str) -> str:
    """Which of two alternative keys ``t`` has (exactly one is required)."""
    if given in t and derived in t:
        raise InputError(derived, f"give {given} or {derived}, not both")
    if given not in t and derived not in t:
        raise InputError(given, f"missing (or give {derived})")
    return given if given in t else derived
