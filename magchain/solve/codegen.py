"""C code generated from the CasADi graphs, compiled once and cached on disk.

CasADi's SX virtual machine interprets the expression graph one instruction at a time; the same
graph generated as C and compiled evaluates several times faster (the Hessian of the Lagrangian of
the 10-sphere chain: about 10×). :class:`CodegenIpopt` (``"ipopt-codegen"``) and
:class:`CodegenNewton` (``"newton-codegen"``) are the IPOPT and Newton methods with every function
they evaluate (IPOPT's objective, constraints and derivatives, the KKT and shape functions of the
stability test and of Newton's method) compiled.

The shared object of a graph is cached under :func:`cache_dir` (``$MAGCHAIN_CACHE_DIR``, else
``$XDG_CACHE_HOME/magchain``, else ``~/.cache/magchain``), named by a hash of the generated
source, the compiler and its flags, so a graph is compiled once per machine and any change of the
model makes a new one. Compiling takes tens of seconds (35 s for the 10-sphere chain at ``-O1``
on a busy 2-core machine, 3 s for 4 spheres); a graph larger than :data:`MAX_INSTRUCTIONS` is
not compiled. Without a C compiler (``$CC``, else ``gcc`` or ``cc`` on the path), or when
compiling fails, the methods fall back to the interpreted graphs and say so in
:attr:`CompiledMixin.codegen` and in each result's ``extra["codegen"]``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca

from .fastcall import DenseCall
from .forward import ForwardSolver, model_functions
from .newton import NewtonSolver

__all__ = [
    "MAX_INSTRUCTIONS",
    "CodegenIpopt",
    "CodegenNewton",
    "CodegenUnavailable",
    "cache_dir",
    "compile_functions",
    "compiler",
]

MAX_INSTRUCTIONS = 400_000
"""Largest graph (SX instructions, all functions together) that is compiled."""
FLAGS = ("-O1", "-shared", "-fPIC")
COMPILE_TIMEOUT_S = 600.0


class CodegenUnavailable(RuntimeError):
    """Code cannot be generated or compiled here (the reason is the message)."""


def cache_dir() -> Path:
    """Directory of the compiled shared objects (created on first use)."""
    env = os.environ.get("MAGCHAIN_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "magchain"


def compiler() -> str | None:
    """The C compiler: ``$CC``, else ``gcc`` or ``cc`` on the path, else None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or None
    return shutil.which("gcc") or shutil.which("cc")


def _generate(functions: list[ca.Function], name: str) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{name}.c")
        for f in functions:
            gen.add(f)
        gen.generate(tmp + os.sep)
        return Path(tmp, f"{name}.c").read_text()


def _target(source: str, name: str) -> Path:
    cc = compiler()
    if cc is None:
        raise CodegenUnavailable("no C compiler (set CC or install gcc)")
    key = "\0".join([source, cc, *FLAGS, ca.__version__]).encode()
    return cache_dir() / f"{name}-{hashlib.sha256(key).hexdigest()[:24]}.so"


def _cached(source: str, name: str) -> bool:
    return _target(source, name).exists()


def _compile(source: str, name: str) -> Path:
    cc = compiler()
    target = _target(source, name)
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp, f"{name}.c")
        src.write_text(source)
        out = Path(tmp, f"{name}.so")
        try:
            done = subprocess.run(
                [str(cc), *FLAGS, "-o", str(out), str(src), "-lm"],
                capture_output=True,
                text=True,
                timeout=COMPILE_TIMEOUT_S,
            )
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CodegenUnavailable(f"compiler failed: {exc}") from None
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["?"])[0]
            raise CodegenUnavailable(f"compiler failed: {first[:200]}")
        os.replace(out, target)  # atomic: concurrent builders of one graph agree
    return target


def compile_functions(functions: list[ca.Function], name: str) -> Path:
    """Generate C for ``functions``, compile it into a shared object (cached), return its path.

    Raises
    ------
    CodegenUnavailable
        The graph is too large, there is no compiler, or compiling failed.
    """
    size = sum(int(f.n_instructions()) for f in functions if f.is_a("SXFunction"))
    if size > MAX_INSTRUCTIONS:
        raise CodegenUnavailable(f"graph of {size} instructions is too large to compile")
    return _compile(_generate(functions, name), name)


class CompiledMixin:
    """Compiles a :class:`ForwardSolver`'s functions and NLP; falls back to the SX graphs.

    Attributes
    ----------
    codegen : str
        ``"compiled"`` (compiled now), ``"cached"`` (loaded from the disk cache), or
        ``"unavailable: why"`` (running on the interpreted graphs).
    """

    codegen = "unavailable: not built"

    def _build_functions(self) -> None:
        super()._build_functions()  # type: ignore[misc]
        self._so: Path | None = None
        model = self.model  # type: ignore[attr-defined]
        shared = model_functions(model)
        # the same library for every compiled method
        names = ("_kkt", "_shape", "_residual", "_constraints", "_objective")
        try:
            funcs = [shared[n[1:]] for n in names]
            size = sum(int(f.n_instructions()) for f in funcs)
            if size > MAX_INSTRUCTIONS:
                raise CodegenUnavailable(f"graph of {size} instructions is too large to compile")
            opts = self._nlpsol_options(False)
            oracle = ca.nlpsol("oracle", self.plugin, self._nlp_problem(), opts)  # type: ignore[attr-defined]
            deps = [oracle.oracle()] + [oracle.get_function(n) for n in oracle.get_function()]
            source = _generate(deps + funcs, "magchain_forward")
            cached = _cached(source, "magchain_forward")
            self._so = _compile(source, "magchain_forward")
            loaded = [ca.external(f.name(), str(self._so)) for f in funcs]
        except CodegenUnavailable as exc:
            self._unavailable(str(exc))
            return
        except RuntimeError as exc:  # a library that does not load (e.g. a damaged cache file)
            self._unavailable(f"cannot load {self._so}: {str(exc).strip().splitlines()[-1]}")
            return
        for n, compiled in zip(names, loaded, strict=True):
            setattr(self, n, compiled)
            setattr(self, n + "_call", DenseCall(compiled))
        self.codegen = "cached" if cached else "compiled"

    def _unavailable(self, why: str) -> None:
        self._so = None
        self.codegen = f"unavailable: {why}"
        self.result_extra = {"codegen": self.codegen}

    def _nlp_problem(self) -> Any:
        if self._so is None:
            return super()._nlp_problem()  # type: ignore[misc]
        return str(self._so)

    def _nlpsol_options(self, warm: bool) -> dict[str, Any]:
        opts = super()._nlpsol_options(warm)  # type: ignore[misc]
        if self._so is not None:  # every function comes from the library
            opts.pop("hess_lag", None)
        return opts


class CodegenIpopt(CompiledMixin, ForwardSolver):
    """IPOPT on compiled functions (``"ipopt-codegen"``)."""

    method = "ipopt-codegen"


class CodegenNewton(CompiledMixin, NewtonSolver):
    """Newton continuation steps and the IPOPT fallback on compiled functions
    (``"newton-codegen"``)."""

    method = "newton-codegen"
