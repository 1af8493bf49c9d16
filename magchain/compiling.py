"""Compiling magchain's C: the compile policy, the C compiler, the cache of compiled libraries.

Two kinds of C are compiled: CasADi's code generated from a model's graphs
(:mod:`magchain.solve.codegen`, which names its libraries by what the graphs compute) and the
few files of C magchain ships (:func:`compile_source`: ``magchain/solve/chord.c``,
``magchain/physics/axial.c``), named by their text. Both are built the same way (:func:`build`):
each part compiled as its own object file, in parallel, and linked, in a temporary directory
beside the cache that is renamed into place, so that concurrent builders of one library agree
and no reader sees half of one. Core of the package: no solver, model or CasADi here.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError

__all__ = [
    "COMPILE_ENV",
    "COMPILE_TIMEOUT_S",
    "EXACT_FLAGS",
    "MAX_JOBS",
    "POLICIES",
    "CodegenUnavailable",
    "Part",
    "build",
    "cache_dir",
    "compile_parts",
    "compile_policy",
    "compile_source",
    "compiler",
    "library_path",
    "recipe",
    "source_text",
    "writable_cache",
    "write_job",
]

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


MAX_JOBS = 4
"""Most compiler processes one build runs at once (never more than the machine's cores)."""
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


@dataclass(frozen=True)
class Part:
    """One piece of C code, compiled as its own object file: ``stem.c`` at ``opt``; ``size``:
    what compiling it costs, in any unit shared by the parts of one build (the length of the
    code), by which the build balances its queues."""

    stem: str
    source: str
    opt: str
    size: int


def recipe(parts: list[Part]) -> str:
    """A POSIX shell script, run in a directory holding the parts' sources with the compiler as
    its argument, that compiles them into ``lib.so``: the parts in at most :data:`MAX_JOBS`
    parallel queues (the largest first, each into the least loaded queue), then one link."""
    jobs = max(1, min(len(parts), MAX_JOBS, os.cpu_count() or 1))
    queues: list[list[Part]] = [[] for _ in range(jobs)]
    loads = [0] * jobs
    for part in sorted(parts, key=lambda q: -q.size):
        k = loads.index(min(loads))
        queues[k].append(part)
        loads[k] += max(part.size, 1)
    lines = ["cc=$1", "ok=1"]
    for k, queue in enumerate(queues):
        steps = " && ".join(f'"$cc" {q.opt} -fPIC -c {q.stem}.c -o {q.stem}.o' for q in queue)
        lines.append(f"( {steps} ) & j{k}=$!")
    lines += [f"wait $j{k} || ok=0" for k in range(jobs)]
    objects = " ".join(f"{q.stem}.o" for q in parts)
    lines.append(f'[ $ok = 1 ] && "$cc" -shared -o lib.so {objects} -lm')
    return "\n".join(lines) + "\n"


def write_job(parts: list[Part], where: Path) -> None:
    """The parts' sources and their build script (``build.sh``) into the directory ``where``."""
    for part in parts:
        Path(where, f"{part.stem}.c").write_text(part.source)
    Path(where, "build.sh").write_text(recipe(parts))


def writable_cache(where: Path) -> Path:
    """The directory ``where`` of the compile cache, created if needed.

    Raises
    ------
    CodegenUnavailable
        It cannot be created (a read-only home, a file in its place).
    """
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenUnavailable(f"cannot write the compile cache {where}: {exc}") from None
    return where


def build(parts: list[Part], target: Path) -> None:
    """Compile ``parts`` into ``target`` (:func:`recipe`): in a temporary directory beside it,
    then an atomic rename, so that concurrent builders of one library agree and a reader never
    sees half.

    Raises
    ------
    CodegenUnavailable
        There is no compiler, it failed, or the cache cannot be written (a read-only home, a
        full disk).
    """
    cc = compiler()
    if cc is None:
        raise CodegenUnavailable("no C compiler (set CC or install gcc)")
    writable_cache(target.parent)
    try:
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            write_job(parts, Path(tmp))
            try:
                done = subprocess.run(
                    ["sh", "build.sh", str(cc)],
                    cwd=tmp,
                    capture_output=True,
                    text=True,
                    timeout=COMPILE_TIMEOUT_S,
                )
            except (OSError, subprocess.TimeoutExpired) as exc:
                raise CodegenUnavailable(f"compiler failed: {exc}") from None
            out = Path(tmp, "lib.so")
            if done.returncode != 0 or not out.exists():
                first = (done.stderr.strip().splitlines() or ["?"])[0]
                raise CodegenUnavailable(f"compiler failed: {first[:200]}")
            os.replace(out, target)
    except OSError as exc:
        raise CodegenUnavailable(f"cannot write the compile cache {target.parent}: {exc}") from None


def library_path(parts: list[Part], name: str, salt: str = "") -> Path:
    """Where :func:`compile_parts` keeps the library of ``parts``: in the cache, named ``name``
    and a hash of the compiler, ``salt`` and each part's flags and text.

    Raises
    ------
    CodegenUnavailable
        There is no compiler.
    """
    cc = compiler()
    if cc is None:
        raise CodegenUnavailable("no C compiler (set CC or install gcc)")
    h = hashlib.sha256("\0".join([cc, salt]).encode())
    for part in parts:
        h.update(f"\0{part.opt}\0".encode())
        h.update(part.source.encode())
    return cache_dir() / f"{name}-{h.hexdigest()[:24]}.so"


def compile_parts(parts: list[Part], name: str, salt: str = "") -> tuple[Path, bool]:
    """The library of ``parts`` in the cache, named ``name`` and a hash of the compiler,
    ``salt`` (what else the code depends on, such as the version of its generator) and each
    part's flags and text; built unless it is there. Returns its path and whether it was.

    Raises
    ------
    CodegenUnavailable
        There is no compiler, compiling failed, or the cache cannot be written.
    """
    target = library_path(parts, name, salt)
    cached = target.exists()
    if not cached:
        build(parts, target)
    return target, cached


EXACT_FLAGS = "-O2 -ffp-contract=off"
"""How magchain's own C files that repeat NumPy's and SciPy's arithmetic are compiled
(``axial.c``, the solver kernels): optimized, and with no contraction of a product and a sum
into one fused multiply-add, which NumPy rounds apart; so their results are NumPy's bit for
bit."""

_LOCAL_INCLUDE = re.compile(r'^#include "([\w.]+)"[ \t]*$', re.MULTILINE)
"""An include of a header beside the source (``#include "name.h"``)."""


def source_text(source: Path) -> str:
    """``source``'s text with each header it includes from its own folder written in its
    place: what :func:`compile_source` compiles and keys the cache by, so that a change to a
    shared header rebuilds every library that includes it."""
    text = source.read_text()
    return _LOCAL_INCLUDE.sub(lambda m: (source.parent / m.group(1)).read_text(), text)


def compile_source(name: str, source: Path, flags: str = "-O2") -> Path:
    """A C file magchain ships (``source``, its local headers written in by
    :func:`source_text`) compiled with ``flags`` into the cache (:func:`compile_parts`, built
    once per machine), its path.

    Raises
    ------
    CodegenUnavailable
        There is no compiler, or compiling failed.
    OSError
        The source cannot be read.
    """
    return compile_parts([Part(f"{name}_0", source_text(source), flags, 0)], name)[0]
