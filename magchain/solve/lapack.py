"""SciPy's LAPACK wrappers, without importing ``scipy.linalg``.

Importing ``scipy.linalg`` costs a few tenths of a second on 2 cores (the package imports most
of SciPy's linear algebra and, through its array-API layer, NumPy's ``testing`` and ``f2py``):
more than the compiled solves of a whole scene. A solve needs only two of its extension modules:
the LAPACK wrappers (``scipy.linalg._flapack``, whose routines ``scipy.linalg.lapack``
re-exports as they are) and the addresses of the routines for the compiled kernels
(``scipy.linalg.cython_lapack``). Each is loaded here from its file beside ``scipy/linalg``
without running the package's init (5 ms), and registered under its own name, so that a later
``import scipy.linalg`` finds and uses the same module. Where that does not work (another layout
of SciPy), or ``scipy.linalg`` is imported already, the ordinary import runs.

``lapack.dgetrf`` is therefore ``scipy.linalg.lapack.dgetrf``, the same object
(``tests/test_lapack.py``), and so is every other routine of ``_flapack``.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import importlib.machinery
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["LapackUnavailable", "cython_lapack", "flapack", "pointer"]

_PACKAGE = "scipy.linalg"


def _extension(name: str) -> ModuleType:
    """SciPy's extension module ``scipy.linalg.<name>``: the one imported already, else
    loaded from its file without the package's init and registered under its name, else
    imported the ordinary way (module doc)."""
    full = f"{_PACKAGE}.{name}"
    found = sys.modules.get(full)
    if found is not None:
        return found
    if _PACKAGE not in sys.modules:
        try:
            import scipy

            where = Path(scipy.__file__).parent / "linalg"
            suffixes = importlib.machinery.EXTENSION_SUFFIXES
            paths = [where / (name + s) for s in suffixes if (where / (name + s)).is_file()]
            spec = importlib.util.spec_from_file_location(full, paths[0]) if paths else None
            if spec is not None and spec.loader is not None:
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                sys.modules[full] = module
                return module
        except (ImportError, OSError):
            pass
    return importlib.import_module(full)


@functools.cache
def flapack() -> ModuleType:
    """SciPy's LAPACK wrappers (``scipy.linalg._flapack``, module doc)."""
    return _extension("_flapack")


@functools.cache
def cython_lapack() -> ModuleType:
    """SciPy's ``cython_lapack`` (its ``__pyx_capi__`` holds the routines' addresses; loading
    it loads SciPy's BLAS)."""
    return _extension("cython_lapack")


class LapackUnavailable(RuntimeError):
    """SciPy exports no such LAPACK routine, or no address for it."""


@functools.cache
def pointer(name: str) -> int:
    """The address of SciPy's LAPACK routine ``name`` (what its own wrappers call)."""
    capsule = cython_lapack().__pyx_capi__.get(name)
    if capsule is None:
        raise LapackUnavailable(f"SciPy exports no LAPACK routine {name}")
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype = ctypes.c_void_p
    get_pointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    address = get_pointer(capsule, get_name(capsule))
    if not address:
        raise LapackUnavailable(f"no address for LAPACK's {name}")
    return int(address)


def __getattr__(name: str) -> Any:
    """The LAPACK routine ``name`` (``lapack.dgetrf``), SciPy's wrapper, kept at its first use."""
    if name.startswith("_"):
        raise AttributeError(name)
    value = getattr(flapack(), name)
    globals()[name] = value
    return value
