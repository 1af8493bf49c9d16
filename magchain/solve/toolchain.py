"""Whether and with what magchain compiles: the compile policy, the C compiler and what a
graph costs to compile.

Kept apart from :mod:`magchain.solve.codegen` (which generates, compiles and caches the code) so
that :mod:`magchain.solve.forward` can choose its graphs by them without importing the code
generator, which imports it.
"""

from __future__ import annotations

import os
import shutil

import casadi as ca

from ..errors import InputError

__all__ = ["COMPILE_ENV", "POLICIES", "compile_policy", "compiler", "graph_size"]

COMPILE_ENV = "MAGCHAIN_COMPILE"
"""Environment variable of the compile policy (:func:`compile_policy`)."""
POLICIES = ("auto", "on", "off")


def compile_policy() -> str:
    """``$MAGCHAIN_COMPILE``: ``"auto"`` (default), ``"on"`` or ``"off"``.

    Raises
    ------
    InputError
        Any other value (key ``MAGCHAIN_COMPILE``).
    """
    value = os.environ.get(COMPILE_ENV, "").strip().lower() or "auto"
    if value not in POLICIES:
        raise InputError(
            COMPILE_ENV, f"must be one of {', '.join(POLICIES)}; instead received {value!r}"
        )
    return value


def compiler() -> str | None:
    """The C compiler: ``$CC``, else ``gcc`` or ``cc`` on the path, else None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or None
    return shutil.which("gcc") or shutil.which("cc")


def graph_size(function: ca.Function) -> int:
    """The instructions of ``function``'s graph, the functions it calls included (each once, as
    its generated code has them once): what compiling it costs."""
    if function.is_a("SXFunction"):
        return int(function.n_instructions())
    size = int(function.n_instructions()) if function.is_a("MXFunction") else 0
    seen = set()
    for dep in function.find_functions():
        if dep.is_a("SXFunction") and dep.name() not in seen:
            seen.add(dep.name())
            size += int(dep.n_instructions())
    return size
