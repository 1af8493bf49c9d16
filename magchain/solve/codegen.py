"""C code generated from the CasADi graphs, compiled once per model structure and cached on disk.

CasADi's SX virtual machine interprets the expression graph one instruction at a time; the same
graph generated as C and compiled evaluates several times faster. Two uses:

- **The default method** (``"newton"``, :class:`AutoNewton`): the functions its Newton steps and
  its projected descent evaluate (the KKT matrices, the residual, constraints, objective and
  shape) are compiled when a C compiler is found; its IPOPT fallback runs on the graphs. The
  policy is ``$MAGCHAIN_COMPILE`` (:func:`compile_policy`):

  - ``auto`` (the default): a graph of up to :data:`SYNC_MAX_INSTRUCTIONS` is compiled before
    the first solve (a second or two); a larger one, up to :data:`AUTO_MAX_INSTRUCTIONS`, is
    queued for a compiler that runs detached in the background, one library after the other,
    so that no run waits for it: this process runs on the graphs, the next ones find the
    library. Larger graphs run on the graphs, calling their kernel Hessians compiled
    (:func:`compile_kernels`: one small library, compiled before the first solve).
  - ``on``: compile up to :data:`MAX_INSTRUCTIONS` before the first solve, waiting for it.
  - ``off``: the interpreted graphs, exactly as before.

  Every result says which path ran in ``extra["codegen"]``: ``"compiled"`` or
  ``"interpreted: why"`` (``"...; its kernels compiled"`` where the kernels are).
- ``"ipopt-codegen"`` and ``"newton-codegen"`` (:class:`CodegenIpopt`, :class:`CodegenNewton`):
  every function the method evaluates, IPOPT's included, compiled whatever the policy; without a
  compiler they fall back to the graphs and say so in :attr:`CompiledMixin.codegen`.

Libraries live under :func:`cache_dir` (``$MAGCHAIN_CACHE_DIR``, else ``$XDG_CACHE_HOME/magchain``,
else ``~/.cache/magchain``). A library is written to a temporary file in that directory and
renamed into place, so processes that build the same one concurrently do not race. The default
method's libraries are named by a *probe key* (:func:`probe_key`): a hash of the functions'
names and sparsity, their values at a fixed pseudo-random point, CasADi's version, the compiler
and its flags, so that a start with a warm cache neither generates nor hashes C code (generating
it takes longer than the cached start may). Any change of the model changes the values, hence
the key. A library that does not load, or whose functions disagree with the graphs at the probe
point (a truncated or foreign file), is deleted and rebuilt. The explicit ``*-codegen``
methods name theirs by a hash of the generated source.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .fastcall import DenseCall
from .forward import ForwardSolver, model_functions, register_kernel_compiler
from .newton import NewtonSolver
from .toolchain import COMPILE_ENV, POLICIES, compile_policy, compiler, graph_size

__all__ = [
    "AUTO_MAX_INSTRUCTIONS",
    "COMPILE_ENV",
    "MAX_INSTRUCTIONS",
    "NEWTON_FUNCTIONS",
    "POLICIES",
    "AutoNewton",
    "CodegenIpopt",
    "CodegenNewton",
    "CodegenUnavailable",
    "cache_dir",
    "compile_functions",
    "compile_kernels",
    "compile_policy",
    "compiled_by_policy",
    "compiler",
    "graph_size",
    "load_library",
    "probe_key",
]

MAX_INSTRUCTIONS = 400_000
"""Largest graph (SX instructions, all functions together) that is compiled."""
AUTO_MAX_INSTRUCTIONS = 150_000
"""Largest graph the default method compiles under the ``auto`` policy (a few seconds of
compiling at ``-O0``; larger graphs run interpreted unless the policy is ``on``)."""
SYNC_MAX_INSTRUCTIONS = 20_000
"""Under the ``auto`` policy, graphs up to this size are compiled before the first solve (a second
or two); larger ones by a compiler in the background, for the next process (module doc)."""
WORKER_STALE_S = 3600.0
"""Age in s after which the background compiler's marker counts as left by a killed one."""
O1_MAX_INSTRUCTIONS = 20_000
"""Graphs up to this size are compiled at ``-O1`` by the default method, larger ones at ``-O0``
(gcc's time at ``-O1`` grows fast with the size of CasADi's single-block functions)."""
FLAGS = ("-O1", "-shared", "-fPIC")
COMPILE_TIMEOUT_S = 600.0
NEWTON_FUNCTIONS = ("kkt", "shape", "residual", "constraints", "objective")
"""The functions of :func:`magchain.solve.forward.model_functions` the default method compiles."""
PROBE_SEED = 20_261_217
PROBE_RTOL = 1e-9


class CodegenUnavailable(RuntimeError):
    """Code cannot be generated or compiled here (the reason is the message)."""


def cache_dir() -> Path:
    """Directory of the compiled shared objects (created on first use)."""
    env = os.environ.get("MAGCHAIN_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "magchain"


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


def _build(source: str, name: str, target: Path, flags: tuple[str, ...]) -> None:
    """Compile ``source`` into ``target``: in a temporary directory beside it, then an atomic
    rename, so that concurrent builders of one library agree and a reader never sees half."""
    cc = compiler()
    if cc is None:
        raise CodegenUnavailable("no C compiler (set CC or install gcc)")
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp, f"{name}.c")
        src.write_text(source)
        out = Path(tmp, f"{name}.so")
        try:
            done = subprocess.run(
                [str(cc), *flags, "-o", str(out), str(src), "-lm"],
                capture_output=True,
                text=True,
                timeout=COMPILE_TIMEOUT_S,
            )
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CodegenUnavailable(f"compiler failed: {exc}") from None
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["?"])[0]
            raise CodegenUnavailable(f"compiler failed: {first[:200]}")
        os.replace(out, target)


def _compile(source: str, name: str) -> Path:
    target = _target(source, name)
    if not target.exists():
        _build(source, name, target, FLAGS)
    return target


def _size_within(functions: list[ca.Function], limit: int) -> int:
    """The instructions of ``functions`` (:func:`graph_size`), or CodegenUnavailable when they
    are more than ``limit``."""
    size = sum(graph_size(f) for f in functions)
    if size > limit:
        raise CodegenUnavailable(f"graph of {size} instructions is too large to compile")
    return size


def compile_functions(functions: list[ca.Function], name: str) -> Path:
    """Generate C for ``functions``, compile it into a shared object (cached), return its path.

    Raises
    ------
    CodegenUnavailable
        The graph is too large, there is no compiler, or compiling failed.
    """
    _size_within(functions, MAX_INSTRUCTIONS)
    return _compile(_generate(functions, name), name)


def _probe_inputs(functions: list[ca.Function]) -> list[list[ca.DM]]:
    rng = np.random.default_rng(PROBE_SEED)
    return [
        [ca.DM(rng.uniform(0.5, 1.5, int(f.numel_in(i)))) for i in range(f.n_in())]
        for f in functions
    ]


def _outputs(f: ca.Function, args: list[ca.DM]) -> list[np.ndarray]:
    return [np.asarray(v.nonzeros(), dtype=float) for v in f.call(args)]


def probe_key(functions: list[ca.Function], flags: tuple[str, ...]) -> str:
    """Cache key of a library of ``functions``: a hash of their names, sparsity patterns and
    values at a fixed pseudo-random point, with CasADi's version, the compiler and ``flags``.

    Two graphs that differ anywhere give different values there (with probability one), so the
    key identifies the generated code without generating it.
    """
    h = hashlib.sha256()
    h.update("\0".join([ca.__version__, str(compiler()), *flags]).encode())
    for f, args in zip(functions, _probe_inputs(functions), strict=True):
        h.update(f.name().encode())
        for i in range(f.n_in()):
            h.update(f.sparsity_in(i).serialize().encode())
        for i, out in enumerate(_outputs(f, args)):
            h.update(f.sparsity_out(i).serialize().encode())
            h.update(out.tobytes())
    return h.hexdigest()[:24]


def _agrees(loaded: list[ca.Function], functions: list[ca.Function]) -> bool:
    """Whether the loaded functions give the graphs' values at the probe point."""
    for got_f, want_f, args in zip(loaded, functions, _probe_inputs(functions), strict=True):
        if got_f.n_out() != want_f.n_out():
            return False
        for got, want in zip(_outputs(got_f, args), _outputs(want_f, args), strict=True):
            if got.shape != want.shape:
                return False
            scale = float(np.max(np.abs(want), initial=1.0))
            if not np.allclose(got, want, rtol=PROBE_RTOL, atol=PROBE_RTOL * scale, equal_nan=True):
                return False
    return True


def _load(functions: list[ca.Function], target: Path, fresh: bool) -> list[ca.Function]:
    """The functions of the library ``target``; ``fresh``: through a path new to this process,
    since the dynamic loader hands back a library it mapped before under the same name."""
    if not fresh:
        return [ca.external(f.name(), str(target)) for f in functions]
    link = target.with_name(f".{target.stem}-{os.getpid()}-{time.monotonic_ns()}.so")
    os.symlink(target.name, link)
    try:
        return [ca.external(f.name(), str(link)) for f in functions]
    finally:
        link.unlink(missing_ok=True)


_WORKER = r"""
dir=$1; cc=$2
cd "$dir/pending" || exit 0
trap 'rm -f .worker' EXIT
while :; do
  found=
  for src in *.c; do
    [ -e "$src" ] || continue
    found=1
    stem=${src%.c}
    flags=$(cat "$stem.flags" 2>/dev/null)
    if "$cc" $flags -o "$stem.so.tmp" "$src" -lm >/dev/null 2>&1; then
      mv -f "$stem.so.tmp" "$dir/$stem.so"
    fi
    rm -f "$src" "$stem.flags" "$stem.so.tmp"
  done
  [ -n "$found" ] || break
done
"""
"""The background compiler: compiles every source queued in ``pending/`` one after the other,
moving each library into the cache when it is complete, until the queue is empty."""


def _queue(source: str, target: Path, flags: tuple[str, ...]) -> None:
    """Queue ``source`` to be compiled into ``target`` by the background compiler, and start
    it unless it runs: one compiler at a time per cache, detached, so that it outlives this
    process and a machine is not flooded by the workers of a study."""
    pending = target.parent / "pending"
    pending.mkdir(parents=True, exist_ok=True)
    for suffix, text in ((".flags", " ".join(flags)), (".c", source)):  # the source last
        fd, tmp = tempfile.mkstemp(dir=pending, suffix=".part")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, pending / f"{target.stem}{suffix}")
    marker = pending / ".worker"
    try:
        if time.time() - marker.stat().st_mtime > WORKER_STALE_S:  # left by a killed worker
            marker.unlink(missing_ok=True)
    except FileNotFoundError:
        pass
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return  # a worker runs and will find the source
    script = f'(sh -c {shlex.quote(_WORKER)} sh "$0" "$1") </dev/null >/dev/null 2>&1 &'
    subprocess.run(
        ["sh", "-c", script, str(target.parent), str(compiler())],
        check=False,
        start_new_session=True,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def load_library(
    functions: list[ca.Function],
    name: str,
    max_instructions: int = MAX_INSTRUCTIONS,
    wait: bool = True,
) -> tuple[list[ca.Function], bool]:
    """``functions`` compiled (or loaded from the cache, by :func:`probe_key`).

    With ``wait`` False, a library not in the cache is queued for the background compiler
    and :class:`CodegenUnavailable` is raised (the caller runs on the graphs this time).

    Returns
    -------
    loaded : list of casadi.Function
        The compiled functions, in order.
    cached : bool
        Whether the library came from the cache (False: compiled now).

    Raises
    ------
    CodegenUnavailable
        The graph is larger than ``max_instructions``, there is no compiler, compiling failed,
        or the library built here does not agree with the graphs.
    """
    size = _size_within(functions, max_instructions)
    if compiler() is None:
        raise CodegenUnavailable("no C compiler (set CC or install gcc)")
    flags = ("-O1" if size <= O1_MAX_INSTRUCTIONS else "-O0", "-shared", "-fPIC")
    target = cache_dir() / f"{name}-{probe_key(functions, flags)}.so"
    cached = target.exists()
    if not cached and not wait:
        _queue(_generate(functions, name), target, flags)
        raise CodegenUnavailable("compiling in the background, compiled from the next run on")
    why = ""
    for attempt in range(2):
        if not target.exists():
            _build(_generate(functions, name), name, target, flags)
        try:
            loaded = _load(functions, target, fresh=attempt > 0)
        except RuntimeError as exc:  # not a library (a truncated or damaged file)
            why = f"does not load ({str(exc).strip().splitlines()[-1][:120]})"
        else:
            if _agrees(loaded, functions):
                return loaded, cached and attempt == 0
            why = "disagrees with the graphs"
        target.unlink(missing_ok=True)  # rebuilt once
    raise CodegenUnavailable(f"the library {target.name} {why}")


def _policy_limit(policy: str) -> int:
    """The largest graph the default method compiles under ``policy`` (``auto`` or ``on``)."""
    return AUTO_MAX_INSTRUCTIONS if policy == "auto" else MAX_INSTRUCTIONS


def compiled_by_policy(
    functions: list[ca.Function], name: str
) -> tuple[list[ca.Function] | None, str, bool]:
    """``functions`` compiled as the policy says (module doc: ``auto`` compiles small graphs
    now, queues larger ones for the background compiler, leaves the largest interpreted;
    ``on`` compiles up to :data:`MAX_INSTRUCTIONS` now; ``off`` never): (the compiled
    functions or None, why not, whether the library came from the cache)."""
    policy = compile_policy()
    if policy == "off":
        return None, f"switched off ({COMPILE_ENV}=off)", False
    limit = _policy_limit(policy)
    size = sum(graph_size(f) for f in functions)
    wait = policy == "on" or size <= SYNC_MAX_INSTRUCTIONS
    try:
        loaded, cached = load_library(functions, name, limit, wait)
    except CodegenUnavailable as exc:
        return None, str(exc), False
    return loaded, "", cached


def compile_kernels(kernels: list[ca.Function], size: int) -> list[ca.Function] | None:
    """The kernel Hessians a model's KKT graph calls, compiled (into one library, cached like
    the others), where the default method will not compile the whole graph: its other
    functions have ``size`` instructions, more than the policy compiles. None where they stay
    graphs: the policy is ``off``, the whole graph is compiled, or compiling fails. The
    kernels are the same for every chain length of a rung, so one small library serves them
    all; called from the interpreted graph, a 100-sphere chain's 4950 pair Hessians take a
    tenth of the time."""
    policy = compile_policy()
    if policy == "off" or size <= _policy_limit(policy):
        return None
    try:
        return load_library(kernels, "magchain_kernels", MAX_INSTRUCTIONS, wait=True)[0]
    except CodegenUnavailable:
        return None


register_kernel_compiler(compile_kernels)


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
            _size_within(funcs, MAX_INSTRUCTIONS)
            opts = self._nlpsol_options(False)
            oracle = ca.nlpsol("oracle", self.plugin, self._nlp_problem(), opts)  # type: ignore[attr-defined]
            deps = [oracle.oracle()] + [oracle.get_function(n) for n in oracle.get_function()]
            source = _generate(deps + funcs, "magchain_forward")
            cached = _cached(source, "magchain_forward")
            self._so = _compile(source, "magchain_forward")
            try:
                loaded = [ca.external(f.name(), str(self._so)) for f in funcs]
            except RuntimeError:  # a damaged cache file: rebuilt once
                self._so.unlink(missing_ok=True)
                cached = False
                self._so = _compile(source, "magchain_forward")
                loaded = [ca.external(f.name(), str(self._so)) for f in funcs]
        except CodegenUnavailable as exc:
            self._unavailable(str(exc))
            return
        except RuntimeError as exc:  # a library that does not load even when rebuilt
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


class AutoNewton(NewtonSolver):
    """The default method: :class:`magchain.solve.newton.NewtonSolver` with the functions of
    its Newton steps and descent compiled where the policy allows (module doc).

    Attributes
    ----------
    codegen : str
        ``"compiled"``, or ``"interpreted: why"``; also every result's ``extra["codegen"]``.
    library_cached : bool
        Whether the compiled library came from the disk cache.
    """

    method = "newton"
    library_cached = False

    def _build_functions(self) -> None:
        super()._build_functions()
        self.codegen = self._compiled_or_why()
        self.result_extra = {"codegen": self.codegen}

    def _compiled_or_why(self) -> str:
        shared = model_functions(self.model)
        funcs = [shared[n] for n in NEWTON_FUNCTIONS]
        loaded, why, self.library_cached = compiled_by_policy(funcs, "magchain_newton")
        if loaded is None:
            compiled_kernels = getattr(shared, "kernels", "") == "compiled"
            return f"interpreted: {why}" + ("; its kernels compiled" if compiled_kernels else "")
        for n, compiled in zip(NEWTON_FUNCTIONS, loaded, strict=True):
            setattr(self, f"_{n}", compiled)
            setattr(self, f"_{n}_call", DenseCall(compiled))
        return "compiled"
