"""Calls of CasADi Functions through their buffers, and the one-BLAS-thread context."""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np
import pytest

from magchain.solve.fastcall import NamedCall
from magchain.solve.ipopt import nlp_status
from magchain.solve.threads import single_threaded, single_threaded_blas


def _qp(rows: int) -> ca.Function:
    return ca.conic(
        "qp",
        "daqp",
        {"h": ca.Sparsity.dense(3, 3), "a": ca.Sparsity.dense(rows, 3)},
        {"error_on_fail": False},
    )


def test_a_named_call_gives_the_casadi_calls_solution_bit_for_bit_and_its_status():
    qp = _qp(4)
    call = NamedCall(qp)
    rng = np.random.default_rng(3)
    m = rng.normal(size=(3, 3))
    a = rng.normal(size=(4, 3))  # not symmetric: a row-major flattening would be caught
    args = {
        "h": m @ m.T + np.eye(3),
        "g": rng.normal(size=3),
        "a": a,
        "lba": np.full(4, -0.5),
        "uba": np.full(4, 0.5),
        "lbx": np.full(3, -0.3),
        "ubx": np.full(3, 0.3),
    }
    want = qp(**args)
    got = call(**args)
    assert set(got) == {"x", "cost", "lam_a", "lam_x"}
    for name in got:
        np.testing.assert_array_equal(got[name], np.asarray(want[name]).ravel(order="F"))
    assert np.any(np.abs(a @ got["x"]) >= 0.5 - 1e-9) or np.any(np.abs(got["x"]) >= 0.3 - 1e-9)
    assert nlp_status(call).success
    # an infeasible QP: the status of this call, not of the one before
    call(**{**args, "lba": np.full(4, 2.0), "uba": np.full(4, 3.0)})
    assert not nlp_status(call).success
    # inputs left out return to the defaults (no bounds on x): the unconstrained minimum
    free = call(h=args["h"], g=args["g"], a=a, lba=np.full(4, -1e9), uba=np.full(4, 1e9))
    np.testing.assert_allclose(free["x"], -np.linalg.solve(args["h"], args["g"]), rtol=1e-9)
    assert nlp_status(call).success


def test_a_named_call_refuses_an_unknown_input_and_a_wrong_size():
    call = NamedCall(_qp(2))
    with pytest.raises(TypeError, match="no input 'hessian'"):
        call(hessian=np.eye(3))
    with pytest.raises(ValueError, match="g of size 2, not 3"):
        call(g=np.zeros(2))
    assert call.stats() == {}  # nothing ran


def test_a_named_call_keeps_one_buffer_per_thread():
    qp = _qp(1)
    call = NamedCall(qp)
    rng = np.random.default_rng(11)
    cases = [rng.normal(size=3) for _ in range(24)]
    want = [np.asarray(qp(h=np.eye(3), g=g, a=np.ones((1, 3)))["x"]).ravel() for g in cases]
    errors = []

    def worker(idx: range) -> None:
        for i in idx:
            got = call(h=np.eye(3), g=cases[i], a=np.ones((1, 3)))["x"]
            if not np.array_equal(got, want[i]):
                errors.append(i)

    threads = [threading.Thread(target=worker, args=(range(k, 24, 4),)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors


def test_blas_runs_one_thread_inside_and_its_own_count_again_after():
    threadpoolctl = pytest.importorskip("threadpoolctl")

    def counts() -> list[int]:
        found = threadpoolctl.threadpool_info()
        return [i["num_threads"] for i in found if i["user_api"] == "blas"]

    before = counts()
    if not before:
        pytest.skip("no BLAS library found")
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        outer = counts()
        with single_threaded_blas():
            assert counts() == [1] * len(outer)
            with single_threaded_blas():  # nested: still one, and the inner exit keeps it
                pass
            assert counts() == [1] * len(outer)
        assert counts() == outer

        @single_threaded
        def inside() -> list[int]:
            return counts()

        assert inside() == [1] * len(outer)
        assert counts() == outer
    assert counts() == before
