"""Whether and with what magchain compiles: the compile policy and the C compiler (from
:mod:`magchain.compiling`) and what a graph costs to compile.

Kept apart from :mod:`magchain.solve.codegen` (which generates, compiles and caches the code) so
that :mod:`magchain.solve.forward` can choose its graphs by them without importing the code
generator, which imports it.
"""

from __future__ import annotations

import casadi as ca

from ..compiling import COMPILE_ENV, POLICIES, compile_policy, compiler

__all__ = ["COMPILE_ENV", "POLICIES", "compile_policy", "compiler", "graph_size"]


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
