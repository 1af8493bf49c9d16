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
else ``~/.cache/magchain``). Each function of a library is generated as its own C file, the long
straight-line functions it calls in files of their own (:func:`split_generated`), and the files
are compiled in parallel (at ``-Og`` up to :data:`OPTIMIZE_MAX_INSTRUCTIONS` per function, else
``-O0``), then linked: a build takes about as long as its largest piece. A library is written to
a temporary file in that directory and renamed into place, so processes that build the same one
concurrently do not race. The default method's libraries are named by a *probe key*
(:func:`probe_key`): a hash of the functions' names and sparsity, their values at a fixed pseudo-
random point, CasADi's version, :data:`GRAPH_REVISION`, the compiler and the functions'
optimization levels, so that a start with a warm cache neither generates nor hashes C code
(generating it takes longer than the cached start may). Any change of the model changes the
values, hence the key; a change of the graphs that keeps the values raises the revision. A
library that does not load, or whose functions disagree with the graphs at the probe point (a
truncated or foreign file), is deleted and rebuilt. The explicit ``*-codegen`` methods name
theirs by a hash of the generated source.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..compiling import (
    COMPILE_ENV,
    EXACT_FLAGS,
    POLICIES,
    CodegenUnavailable,
    cache_dir,
    compile_parts,
    compile_policy,
    compile_source,
    compiler,
    library_path,
    source_text,
    writable_cache,
)
from ..compiling import Part as _Part
from ..compiling import build as _build
from ..compiling import write_job as _write_job
from .chord import CHORD_SOURCE, ChordKernel
from .descent import descent_pays
from .descent_kernel import DESCENT_SOURCE, descent_kernel
from .fastcall import DenseCall
from .forward import ForwardSolver, model_functions, register_kernel_compiler
from .kernels import KernelUnavailable
from .kkt import always_dense
from .newton import NewtonSolver
from .second_order import SECOND_ORDER_SOURCE, SecondOrderKernel
from .toolchain import graph_size

__all__ = [
    "AUTO_MAX_INSTRUCTIONS",
    "COMPILE_ENV",
    "MAX_INSTRUCTIONS",
    "NEWTON_FUNCTIONS",
    "POLICIES",
    "SPLIT_MIN_LINES",
    "AutoNewton",
    "CodegenIpopt",
    "CodegenNewton",
    "CodegenUnavailable",
    "cache_dir",
    "chord_kernel",
    "compile_functions",
    "compile_kernels",
    "compile_policy",
    "compile_source",
    "compiled_by_policy",
    "compiler",
    "graph_size",
    "load_library",
    "newton_functions",
    "probe_key",
    "split_generated",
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
OPTIMIZE_MAX_INSTRUCTIONS = 60_000
"""A function of up to this size is compiled at :data:`OPT_LEVEL` by the default method, a
larger one at ``-O0``: gcc's time at any optimizing level grows fast with the size of CasADi's
single-block functions (``bench/opt_levels.md`` has the validation chain's compile and solve
times at each level)."""
OPT_LEVEL = "-Og"
"""gcc's optimization level for the functions up to :data:`OPTIMIZE_MAX_INSTRUCTIONS`
(``scripts/bench_opt_levels.py`` compares the levels)."""
NEWTON_FUNCTIONS = ("kkt", "shape", "residual", "constraints", "objective")
"""The functions of :func:`magchain.solve.forward.model_functions` the default method compiles."""
PROBE_SEED = 20_261_217
GRAPH_REVISION = "4"
"""Part of every probe key: raised when the graphs magchain builds change their structure but
not their values (a faster assembly of the same sums), so that a cache filled by an earlier
version is not taken for the new code."""
PROBE_RTOL = 1e-9


def _opt(function: ca.Function) -> str:
    """The default method's optimization level for ``function``
    (:data:`OPTIMIZE_MAX_INSTRUCTIONS`)."""
    return OPT_LEVEL if graph_size(function) <= OPTIMIZE_MAX_INSTRUCTIONS else "-O0"


def _levels(functions: list[ca.Function]) -> tuple[str, ...]:
    """Each function's optimization level (:func:`_opt`): part of a library's key, known
    without generating code."""
    return tuple(f"{f.name()}{_opt(f)}" for f in functions)


def _generate(functions: list[ca.Function], name: str, opt: str | None = None) -> list[_Part]:
    """C code of ``functions``, one file each (the functions they call repeated, static), at
    ``opt`` or at the level their size allows (:func:`_opt`), the long straight-line functions
    they call in files of their own (:func:`split_generated`): compiled in parallel and linked
    into one library, a build takes the time of its largest piece rather than of all."""
    parts = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, f in enumerate(functions):
            stem = f"{name}_{i}"
            gen = ca.CodeGenerator(f"{stem}.c")
            gen.add(f)
            gen.generate(tmp + os.sep)
            source = Path(tmp, f"{stem}.c").read_text()
            level = opt or _opt(f)
            for piece, text in split_generated(source, stem, SPLIT_MIN_LINES):
                # gcc's time goes with the length of the code, what the build's queues balance
                parts.append(_Part(piece, text, level, len(text)))
    return parts


SPLIT_MIN_LINES = 2000
"""Fewest lines of a generated helper function that :func:`split_generated` moves to a file of
its own."""

_HELPER = re.compile(
    r"^static int (casadi_f\d+)\((const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem)\) \{$",
    re.MULTILINE,
)
"""The first line of a function CasADi's code generator writes for a called Function."""


def split_generated(
    source: str, stem: str, min_lines: int = SPLIT_MIN_LINES
) -> list[tuple[str, str]]:
    """CasADi-generated C ``source`` of ``stem`` as (stem, text) pieces, the first the file
    itself: each helper function of at least ``min_lines`` lines that calls no other generated
    function (the straight-line code of an SX Function, such as the KKT function's Hessian sum
    and its Jacobian and gradient) moves to a file of its own, after the same preamble (the
    includes, macros, auxiliary routines and constants the generator writes before the first
    function, its routines renamed after the piece), under the global name ``{stem}_{name}``;
    the file keeps a static function of the old name that calls it. A source not laid out as
    this expects is left whole.

    gcc's time for one function grows faster than its length, and one file compiles on one
    core: the validation chain's KKT function took as long as all its other functions together.
    Split, its pieces compile in parallel; the code of each function is the same, so are its
    results, bit for bit (the library is checked against the graphs when it is loaded).
    """
    lines = source.split("\n")
    starts = [(i, m) for i, line in enumerate(lines) if (m := _HELPER.match(line))]
    if not starts:
        return [(stem, source)]
    preamble = "\n".join(lines[: starts[0][0]])
    prefix = f"  #define CASADI_PREFIX(ID) {stem}_ ## ID\n"
    if preamble.count(prefix) != 1:
        return [(stem, source)]  # not the layout this reads
    pieces: list[tuple[str, str]] = []
    closing = [k for k, line in enumerate(lines) if line == "}"]  # at column 0: a function's
    for i, m in reversed(starts):
        end = next((k for k in closing if k > i), None)
        if end is None:
            return [(stem, source)]
        body = "\n".join(lines[i + 1 : end + 1])
        if end - i < min_lines or re.search(r"\bcasadi_f\d+\(", body):
            continue
        name, signature = m.group(1), m.group(2)
        glob = f"{stem}_{name}"
        # the preamble's routines and its few exported ones are global: named after the piece
        own = preamble.replace(f"{stem}_", f"{glob}_")
        pieces.append((glob, f"{own}\nint {glob}({signature}) {{\n{body}\n"))
        lines[i : end + 1] = [
            f"int {glob}({signature});",
            f"static int {name}({signature}) {{ return {glob}(arg, res, iw, w, mem); }}",
        ]
    return [(stem, "\n".join(lines)), *reversed(pieces)]


def _compile(parts: list[_Part], name: str) -> tuple[Path, bool]:
    """The library of generated ``parts``, named by their source and CasADi's version (the
    generator), built unless it is in the cache, and whether it was."""
    return compile_parts(parts, name, ca.__version__)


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
    return _compile(_generate(functions, name, "-O1"), name)[0]


def _probe_inputs(functions: list[ca.Function]) -> list[list[np.ndarray]]:
    """Each function's inputs at the probe point: pseudo-random values in [0.5, 1.5], each
    input's entries in CasADi's (column-major) order."""
    rng = np.random.default_rng(PROBE_SEED)
    return [[rng.uniform(0.5, 1.5, int(f.numel_in(i))) for i in range(f.n_in())] for f in functions]


def _outputs(f: ca.Function, args: list[np.ndarray]) -> list[np.ndarray]:
    """The nonzeros of ``f``'s outputs at ``args`` (:func:`_probe_inputs`), evaluated through
    the function's buffers: a mapped kernel's inputs and outputs have hundreds of thousands of
    entries, which CasADi's ``DM`` conversions take a tenth of a second to pass."""
    buf, trigger = f.buffer()
    ins = [np.array(a, dtype=float) for a in args]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    outs = [np.zeros(int(f.nnz_out(i))) for i in range(f.n_out())]
    for i, out in enumerate(outs):
        buf.set_res(i, memoryview(out))
    trigger()
    return outs


def _pattern(sp: ca.Sparsity) -> bytes:
    """A sparsity pattern for a cache key: serialized, or its shape where it is dense and
    large (a mapped kernel's output of 400 000 entries serializes to megabytes)."""
    if sp.is_dense() and sp.nnz() > DENSE_PATTERN_MIN:
        return f"dense {sp.size1()}x{sp.size2()}".encode()
    return sp.serialize().encode()


DENSE_PATTERN_MIN = 10_000
"""Entries from which :func:`_pattern` names a dense pattern by its shape."""


def probe_key(functions: list[ca.Function], flags: tuple[str, ...]) -> str:
    """Cache key of a library of ``functions``: a hash of their names, sparsity patterns and
    values at a fixed pseudo-random point, with CasADi's version, the compiler and ``flags``
    (the functions' optimization levels, :func:`_levels`) and :data:`GRAPH_REVISION`.

    Two graphs that differ anywhere give different values there (with probability one), so the
    key identifies the generated code without generating it.
    """
    h = hashlib.sha256()
    h.update("\0".join([ca.__version__, GRAPH_REVISION, str(compiler()), *flags]).encode())
    for f, args in zip(functions, _probe_inputs(functions), strict=True):
        h.update(f.name().encode())
        for i in range(f.n_in()):
            h.update(_pattern(f.sparsity_in(i)))
        for i, out in enumerate(_outputs(f, args)):
            h.update(_pattern(f.sparsity_out(i)))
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
rm -f ./*.c ./*.flags ./*.so.tmp  # jobs queued as single files by an earlier version
while :; do
  found=
  for job in */; do
    [ -d "$job" ] || continue
    found=1
    stem=${job%/}
    if (cd "$stem" && sh build.sh "$cc") >/dev/null 2>&1; then
      mv -f "$stem/lib.so" "$dir/$stem.so"
    fi
    rm -rf "$stem"
  done
  [ -n "$found" ] || break
done
"""
"""The background compiler: builds every job queued in ``pending/`` (a directory of sources and
their ``build.sh``, :func:`_recipe`) one after the other, moving each library into the cache
when it is complete, until the queue is empty."""


Job = tuple[list[_Part], Path]
"""The parts of a library and where it goes."""


def _queue(jobs: list[Job]) -> None:
    """Queue each job's parts to be compiled into its target by the background compiler, then
    start it unless it runs: one compiler at a time per cache, detached, so that it outlives
    this process and a machine is not flooded by the workers of a study. The targets share
    one cache directory."""
    pending = writable_cache(jobs[0][1].parent / "pending")
    for parts, target in jobs:
        try:
            tmp = Path(tempfile.mkdtemp(dir=pending, prefix=".part-"))  # hidden until complete
            _write_job(parts, tmp)
        except OSError as exc:
            raise CodegenUnavailable(f"cannot write the compile cache {pending}: {exc}") from None
        try:
            os.rename(tmp, pending / target.stem)
        except OSError:  # queued already
            shutil.rmtree(tmp, ignore_errors=True)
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
        ["sh", "-c", script, str(pending.parent), str(compiler())],
        check=False,
        start_new_session=True,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


_LOADED: dict[
    tuple[str, tuple[str, ...]], tuple[tuple[int, int, int], list[ca.Function], bool]
] = {}
"""Libraries this process loaded and checked, with the file's identity then and whether they
were loaded under their own name (not a fresh link to a replaced file: then another loader of
that name finds the same mapping, :func:`chord_kernel`): a second user of one library (the
planners' sensitivities of the forward solver's KKT function) gets the same Function objects,
unless the file has been replaced since."""


def _build_quietly(parts: list[_Part], target: Path) -> None:
    """Build a library, leaving a failure to whoever loads it (it is then built again and the
    failure reported there)."""
    try:
        _build(parts, target)
    except (OSError, CodegenUnavailable):
        pass


Companion = Callable[[], Job | None]
"""Another library a caller of :func:`load_library` will need with its own: its job, or None
where it is in the cache already (asked only where the caller's library is built)."""


def _build_with(
    functions: list[ca.Function], name: str, target: Path, companion: Job | None
) -> None:
    """The library of ``functions`` built into ``target``, the ``companion`` library in a thread
    at the same time (:func:`load_library`): the compilers of both share the cores, and the
    companion's run while this one's code is generated."""
    thread = None
    if companion is not None:
        thread = threading.Thread(target=_build_quietly, args=companion, daemon=True)
        thread.start()
    try:
        _build(_generate(functions, name), target)
    finally:
        if thread is not None:
            thread.join()


def _identity(path: Path) -> tuple[int, int, int]:
    st = path.stat()
    return st.st_ino, st.st_mtime_ns, st.st_size


def load_library(
    functions: list[ca.Function],
    name: str,
    max_instructions: int = MAX_INSTRUCTIONS,
    wait: bool = True,
    companion: Companion | None = None,
) -> tuple[list[ca.Function], bool]:
    """``functions`` compiled (or loaded from the cache, by :func:`probe_key`).

    With ``wait`` False, a library not in the cache is queued for the background compiler
    and :class:`CodegenUnavailable` is raised (the caller runs on the graphs this time).
    ``companion``: another library the caller will need with this one (:data:`Companion`,
    :func:`_solver_job`), built at the same time as this one is (queued with it, or compiled
    while this one's code is generated and compiled), so that neither a first compile nor the
    next start waits for it on its own.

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
    _size_within(functions, max_instructions)
    if compiler() is None:
        raise CodegenUnavailable("no C compiler (set CC or install gcc)")
    target = cache_dir() / f"{name}-{probe_key(functions, _levels(functions))}.so"
    cached = target.exists()
    if not cached and not wait:
        extra = companion() if companion is not None else None
        _queue([(_generate(functions, name), target), *([extra] if extra else [])])
        raise CodegenUnavailable("compiling in the background, compiled from the next run on")
    names = tuple(f.name() for f in functions)
    seen = _LOADED.get((str(target), names))
    if cached and seen and seen[0] == _identity(target):
        return seen[1], True
    # a file this process mapped before under this name has been replaced: the loader would
    # hand back the old mapping, so the new file is loaded through a new name
    stale = seen is not None
    why = ""
    for attempt in range(2):
        if not target.exists():
            _build_with(functions, name, target, companion() if companion else None)
            companion = None
        try:
            loaded = _load(functions, target, fresh=attempt > 0 or stale)
        except RuntimeError as exc:  # not a library (a truncated or damaged file)
            why = f"does not load ({str(exc).strip().splitlines()[-1][:120]})"
        else:
            if _agrees(loaded, functions):
                direct = attempt == 0 and not stale  # under its own name
                _LOADED[(str(target), names)] = (_identity(target), loaded, direct)
                return loaded, cached and attempt == 0
            why = "disagrees with the graphs"
        target.unlink(missing_ok=True)  # rebuilt once
    raise CodegenUnavailable(f"the library {target.name} {why}")


def _policy_limit(policy: str) -> int:
    """The largest graph the default method compiles under ``policy`` (``auto`` or ``on``)."""
    return AUTO_MAX_INSTRUCTIONS if policy == "auto" else MAX_INSTRUCTIONS


def compiled_by_policy(
    functions: list[ca.Function], name: str, companion: Companion | None = None
) -> tuple[list[ca.Function] | None, str, bool]:
    """``functions`` compiled as the policy says (module doc: ``auto`` compiles small graphs
    now, queues larger ones for the background compiler, leaves the largest interpreted;
    ``on`` compiles up to :data:`MAX_INSTRUCTIONS` now; ``off`` never): (the compiled
    functions or None, why not, whether the library came from the cache). ``companion``: as
    :func:`load_library`'s."""
    policy = compile_policy()
    if policy == "off":
        return None, f"switched off ({COMPILE_ENV}=off)", False
    limit = _policy_limit(policy)
    size = sum(graph_size(f) for f in functions)
    wait = policy == "on" or size <= SYNC_MAX_INSTRUCTIONS
    try:
        loaded, cached = load_library(functions, name, limit, wait, companion)
    except CodegenUnavailable as exc:
        return None, str(exc), False
    return loaded, "", cached


def compile_kernels(kernels: list[ca.Function], size: int) -> list[ca.Function] | None:
    """The kernels a model's interpreted graphs call (its kernel Hessians or gradients, each
    mapped over its family's instances, :func:`magchain.models.assembly._compiled_maps`),
    compiled into one library (cached like the others), where the default method will not
    compile the whole graph: its other functions have ``size`` instructions, more than the
    policy compiles. None where they stay graphs: the policy is ``off``, the whole graph is
    compiled, or compiling fails. The maps are a few kernels and their loops, one small
    library per chain length; called from the interpreted graph, a 100-sphere chain's 4950
    pair Hessians take a tenth of the time of the graphs'."""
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
            source = _generate(deps + funcs, "magchain_forward", "-O1")
            self._so, cached = _compile(source, "magchain_forward")
            try:
                loaded = [ca.external(f.name(), str(self._so)) for f in funcs]
            except RuntimeError:  # a damaged cache file: rebuilt once
                self._so.unlink(missing_ok=True)
                self._so, cached = _compile(source, "magchain_forward")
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
        funcs, why, self.library_cached = newton_functions(self.model)
        if why:
            return f"interpreted: {why}"
        for n in NEWTON_FUNCTIONS:
            setattr(self, f"_{n}", funcs[n])
            setattr(self, f"_{n}_call", DenseCall(funcs[n]))
        step = solver_library()
        self.chord_kernel = chord_kernel(self.model, funcs, step)
        if self.options.compiled_descent and descent_pays(self.model.nx, self.model.n_eq):
            self.descent_kernel = descent_kernel(self.model, _library_of(funcs["kkt"]), step)
        self.test_kernel = second_order_kernel()
        return "compiled"


def _library_of(function: ca.Function) -> Path | None:
    """The library ``function`` was loaded from under the library's own name, or None."""
    for (target, _), (_, loaded, direct) in _LOADED.items():
        if direct and any(f is function for f in loaded):
            return Path(target)
    return None


SOLVER_SOURCES = (CHORD_SOURCE, DESCENT_SOURCE, SECOND_ORDER_SOURCE)
"""The C kernels of the compiled default method: the chord iteration and continuation leg, the
cold descent, the second-order test."""


SOLVER_LIBRARY = "magchain_solver"


@functools.cache
def _solver_parts() -> list[_Part]:
    """The parts of the solver library: its sources as shipped, read once per process."""
    texts = [source_text(src) for src in SOLVER_SOURCES]
    return [
        _Part(f"{SOLVER_LIBRARY}_{k}", text, EXACT_FLAGS, len(text)) for k, text in enumerate(texts)
    ]


def solver_library() -> Path | None:
    """:data:`SOLVER_SOURCES` compiled in parallel into one library (once per machine, in the
    cache; :data:`~magchain.compiling.EXACT_FLAGS`), or None where they do not compile."""
    try:
        return compile_parts(_solver_parts(), SOLVER_LIBRARY)[0]
    except (OSError, CodegenUnavailable):
        return None


def _solver_job() -> Job | None:
    """The solver library's parts and target (:func:`solver_library`) where it is not in the
    cache yet, else None."""
    try:
        parts = _solver_parts()
        target = library_path(parts, SOLVER_LIBRARY)
    except (OSError, CodegenUnavailable):
        return None
    return None if target.exists() else (parts, target)


def chord_kernel(
    model: Any, funcs: dict[str, ca.Function], step: Path | None
) -> ChordKernel | None:
    """The compiled chord iteration (:mod:`magchain.solve.chord`) on the compiled ``kkt`` and
    ``residual`` of ``funcs`` (those :func:`newton_functions` returned) and ``chord.c`` in
    ``step`` (:func:`solver_library`), or None where it does not apply (KKT matrices that may
    be factorized in band form, :func:`~magchain.solve.kkt.always_dense`) or cannot be set up
    (the kernels did not compile, a library does not load): then the Python loop iterates, the
    same iteration."""
    if step is None or not always_dense(model.nx, int(model.lbg.shape[0])):
        return None
    library = _library_of(funcs["kkt"])
    if library is None or _library_of(funcs["residual"]) != library:
        return None
    try:
        return ChordKernel(step, library, model.nx, int(model.lbg.shape[0]), model.lbg)
    except (OSError, KernelUnavailable):
        return None


@functools.cache
def second_order_kernel() -> SecondOrderKernel | None:
    """The compiled second-order test (:mod:`magchain.solve.second_order`), one per process
    (it depends on no model), or None where the kernels do not compile or load."""
    step = solver_library()
    if step is None:
        return None
    try:
        return SecondOrderKernel(step)
    except (OSError, KernelUnavailable):
        return None


def newton_functions(model: Any) -> tuple[dict[str, ca.Function], str, bool]:
    """The default method's functions of ``model`` (:data:`NEWTON_FUNCTIONS`), compiled as the
    policy says, else the graphs: (name → Function; why they are not compiled, empty when they
    are, ending in "; its kernels compiled" where the graphs call compiled kernels; whether the
    library came from the disk cache). One library, however many users (the forward solver,
    the planners' sensitivities) ask for it."""
    shared = model_functions(model)
    funcs = [shared[n] for n in NEWTON_FUNCTIONS]
    # the solver library (its kernels) is built with the first of these libraries
    loaded, why, cached = compiled_by_policy(funcs, "magchain_newton", _solver_job)
    if loaded is None and getattr(shared, "kernels", "") == "compiled":
        why += "; its kernels compiled"
    return dict(zip(NEWTON_FUNCTIONS, loaded or funcs, strict=True)), why, cached
