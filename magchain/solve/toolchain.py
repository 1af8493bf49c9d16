"""Whether and with what magchain compiles: the compile policy and the C compiler.

Kept apart from :mod:`magchain.solve.codegen` (which generates, compiles and caches the code) so
that :mod:`magchain.solve.forward` can choose its graphs by them without importing the code
generator, which imports it.
"""

from __future__ import annotations

import os
import shutil

from ..errors import InputError

__all__ = ["COMPILE_ENV", "POLICIES", "compile_policy", "compiler"]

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
