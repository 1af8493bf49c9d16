"""SciPy's LAPACK wrappers as magchain loads them (without ``scipy.linalg``'s package init)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from scipy.linalg import lapack as scipy_lapack

from magchain.solve import lapack

ROOT = Path(__file__).resolve().parents[1]
USED = ("dgetrf", "dgetrs", "dgbtrf", "dgbtrs", "dpbtrf", "dgeqrf", "dorgqr", "dpotrf")
USED += ("dpotrs", "dposv", "dsyevr")
"""The routines magchain calls."""


def test_every_routine_is_scipys_own_wrapper():
    """``lapack.X`` is ``scipy.linalg.lapack.X``, the same object, for every routine magchain
    calls and every other of the wrappers' module; a name it lacks is an AttributeError."""
    names = [n for n in dir(lapack.flapack()) if not n.startswith("_")]
    assert set(USED) <= set(names) and len(names) > 100
    for name in names:
        assert getattr(lapack, name) is getattr(scipy_lapack, name), name
    with pytest.raises(AttributeError):
        lapack.no_such_routine  # noqa: B018
    assert lapack.pointer("dgetrf") > 0
    with pytest.raises(lapack.LapackUnavailable):
        lapack.pointer("no_such_routine")


def _run(code: str) -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return done.stdout.split()


def test_lapack_loads_without_scipy_linalg_and_scipy_linalg_after_it():
    """The wrappers and the addresses load without ``scipy.linalg``; importing it later finds
    the same modules (one wrapper object, one address) and works."""
    code = """
import sys
import numpy as np
from magchain.solve import lapack
a = np.array([[4.0, 1.0], [1.0, 3.0]])
lu, piv, info = lapack.dgetrf(a)
address = lapack.pointer("dgetrf")
print("scipy.linalg" in sys.modules, info)
import scipy.linalg
from scipy.linalg import cython_lapack
from scipy.linalg.cython_lapack import __pyx_capi__
print(scipy.linalg.lapack.dgetrf is lapack.dgetrf, cython_lapack is lapack.cython_lapack())
print(bool(np.all(scipy.linalg.lu_factor(a)[0] == lu)))
"""
    assert _run(code) == ["False", "0", "True", "True", "True"]


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: every BLAS has one thread")
def test_solves_limit_scipys_blas_even_before_its_first_call():
    """SciPy's OpenBLAS, loaded at its first LAPACK call long after a solve began, would keep
    its threads (and round otherwise): the first solve loads it before limiting them."""
    pytest.importorskip("threadpoolctl")
    code = """
import numpy as np
from threadpoolctl import ThreadpoolController
from magchain.solve import lapack
from magchain.solve.threads import single_threaded_blas
with single_threaded_blas():
    lapack.dgetrf(np.eye(3))
    blas = [i for i in ThreadpoolController().info() if i["user_api"] == "blas"]
    print(len(blas) >= 2, all(i["num_threads"] == 1 for i in blas))
"""
    assert _run(code) == ["True", "True"]
