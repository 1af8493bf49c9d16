"""Calls of CasADi Functions through their buffers, and the one-BLAS-thread context."""

from __future__ import annotations

import threading
from collections.abc import Callable

import casadi as ca
import numpy as np
import pytest

from magchain.solve.fastcall import DenseCall, NamedCall
from magchain.solve.ipopt import nlp_status
from magchain.solve.threads import single_threaded, single_threaded_blas


def _failures_in_threads(check: Callable[[int], bool], n: int, threads: int = 4) -> list[int]:
    """The cases ``i`` in range(n) for which ``check(i)`` is False, the cases shared out among
    ``threads`` threads running at once."""
    failed: list[int] = []

    def worker(cases: range) -> None:
        failed.extend(i for i in cases if not check(i))

    pool = [threading.Thread(target=worker, args=(range(k, n, threads),)) for k in range(threads)]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    return failed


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

    def same(i: int) -> bool:
        got = call(h=np.eye(3), g=cases[i], a=np.ones((1, 3)))["x"]
        return np.array_equal(got, want[i])

    assert not _failures_in_threads(same, len(cases))


def test_blas_runs_one_thread_inside_and_its_own_count_again_after():
    threadpoolctl = pytest.importorskip("threadpoolctl")

    def counts() -> list[int]:
        found = threadpoolctl.threadpool_info()
        return [i["num_threads"] for i in found if i["user_api"] == "blas"]

    with single_threaded_blas():  # its first use loads SciPy's BLAS, which then is counted
        pass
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


def test_dense_call_scatters_sparse_outputs_into_dense_arrays():
    # a banded Hessian, a Jacobian with empty rows and a column vector with structural zeros
    x = ca.SX.sym("x", 5)
    f_x = ca.sum1(ca.sin(x[1:] * x[:-1])) + x[0] ** 3
    c = ca.vertcat(x[0] * x[4], ca.SX(1, 1), x[2] ** 2)
    f = ca.Function(
        "f",
        [x],
        [ca.hessian(f_x, x)[0], ca.jacobian(c, x), ca.vertcat(x[3] ** 2, ca.SX(3, 1), x[1])],
    )
    assert not any(f.sparsity_out(i).is_dense() for i in range(3))
    xv = np.array([0.3, -1.2, 0.7, 2.0, -0.4])
    got = DenseCall(f)(xv)
    for out, want in zip(got, f(xv), strict=True):
        np.testing.assert_array_equal(
            out, np.squeeze(want.full(), axis=1) if want.size2() == 1 else want.full()
        )
    assert got[0][0, 4] == 0.0 and got[0].shape == (5, 5) and got[2].shape == (5,)


def test_dense_call_equals_a_casadi_call_in_every_thread():
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    f = ca.Function("f", [x, p], [ca.densify(ca.jacobian(ca.sin(x) * p[0], x)), x * p[1]])
    fast = DenseCall(f)
    rng = np.random.default_rng(7)
    args = [(rng.normal(size=3), rng.normal(size=2)) for _ in range(40)]
    want = [tuple(o.full() for o in f(*a)) for a in args]

    def same(i: int) -> bool:
        jac, y = fast(*args[i])
        return np.allclose(jac, want[i][0]) and np.allclose(y, want[i][1].ravel())

    assert not _failures_in_threads(same, len(args))
    with pytest.raises(ValueError):
        fast(np.zeros(4), np.zeros(2))


def test_large_sparse_outputs_reuse_arrays_no_result_refers_to(monkeypatch):
    # from REUSED_MIN entries a sparse output is written into an array of its own that no
    # earlier result still refers to: each result right, read-only, and unchanged by the
    # calls after it while it (or a view of it) is kept
    from magchain.solve import fastcall

    monkeypatch.setattr(fastcall, "REUSED_MIN", 0)
    x = ca.SX.sym("x", 4)
    f = ca.Function("f", [x], [ca.jacobian(ca.vertcat(x[0] * x[1], ca.SX(1, 1), x[3] ** 2), x)])
    call = DenseCall(f)
    rng = np.random.default_rng(3)
    args = [rng.normal(size=4) for _ in range(6)]

    def want(a: np.ndarray) -> np.ndarray:
        return f(a).full()

    kept = call(args[0])[0]
    view = call(args[1])[0][2:]  # a view keeps its array too
    for a in args[2:]:
        got = call(a)[0]
        np.testing.assert_array_equal(got, want(a))
        assert not got.flags.writeable
        with pytest.raises(ValueError):
            got[0, 0] = 1.0
    np.testing.assert_array_equal(kept, want(args[0]))
    np.testing.assert_array_equal(view, want(args[1])[2:])
    pool = next(c.cell_contents for c in _closure(call) if isinstance(c.cell_contents, list))
    # the two kept, and two the loop's results take turns in (each alive during the next call)
    assert len(pool) == 4
    del kept, view, got
    for a in args:
        np.testing.assert_array_equal(call(a)[0], want(a))
    assert len(pool) == 4


def _closure(call: DenseCall) -> list:
    """The cells of the output functions of ``call``'s buffers in this thread."""
    outs = call._local.bound[3]
    return [c for o in outs for c in (getattr(o, "__closure__", None) or ())]


def test_every_sparse_output_reused_gives_the_same_results(tmp_path):
    # a solve, a plan and a channel navigation with every sparse output's arrays reused give
    # the JSON they give without: nothing changes a result in place
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    runs = [
        ["solve", "problems/validation_down.toml"],
        ["plan", "problems/plan_validation.toml", "--targets", "problems/plan_circle.csv"],
        ["navigate", "problems/channel_90.toml", "--no-progress"],
    ]
    code = (
        "import sys\nfrom magchain.solve import fastcall\n"
        "fastcall.REUSED_MIN = int(sys.argv[1])\n"
        "from magchain.cli import main\nsys.exit(main(sys.argv[2:]))\n"
    )
    env = {**os.environ, "MPLBACKEND": "Agg"}

    def untimed(value):
        if isinstance(value, dict):
            return {k: untimed(v) for k, v in value.items() if not k.endswith("time_s")}
        if isinstance(value, list):
            return [untimed(v) for v in value]
        return value

    for k, args in enumerate(runs):
        got = []
        for reuse in ("0", str(1 << 40)):
            out = tmp_path / f"{k}-{reuse}.json"
            done = subprocess.run(
                [sys.executable, "-c", code, reuse, *args, "--out", str(out)],
                cwd=root,
                env=env,
                capture_output=True,
                text=True,
            )
            assert done.returncode == 0, done.stderr
            got.append(untimed(json.loads(out.read_text())))
        assert got[0] == got[1], args
