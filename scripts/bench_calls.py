"""What one call costs around the compiled functions: the Python side of a Newton step.

    .venv/bin/python scripts/bench_calls.py        # about 30 s

On the validation chain (``problems/validation_down.toml``, solved at ψ = 30° on the gimbal path
of :func:`magchain.bench.loads.validation_path`), with its functions compiled, each row times
one operation, ``--calls`` times per round, fastest of ``--rounds`` rounds, the variants of a row
alternating in one process:

- each compiled function through :class:`~magchain.solve.fastcall.DenseCall` against the bare
  evaluation of its bound buffers (what the call adds: copying the arguments in, the outputs out);
- the Hessian's nonzeros scattered into a dense array by flat indices against row and column
  indices (the same array);
- the planners' 5-variable QP through :class:`~magchain.solve.fastcall.NamedCall` against
  CasADi's keyword call (the same solution);
- the linear algebra of one Newton step and its stability test (the KKT factorization, the
  null space of the active rows, the reduced Hessian's lowest eigenpair), one way only, and the
  whole second-order test compiled (:mod:`magchain.solve.second_order`) against Python (the same
  eigenvalue, checked);
- the tangent prediction and the chord iteration of a Newton step compiled
  (:mod:`magchain.solve.chord`) against the same operations in Python (their results checked
  identical), and a whole Newton solve and a whole continuation leg with their second-order
  tests as one C call each against Python around the C iteration;
- entering one-BLAS-thread solves (:func:`magchain.solve.threads.single_threaded_blas`) against
  ``threadpoolctl``'s own limit of a controller found once (which queries every library again
  on each entry).

Writes ``bench/calls.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from magchain.bench.loads import validation_path
from magchain.bench.timing import machine_reference, per_call
from magchain.models.factory import build_model
from magchain.outputs import write_text
from magchain.plan.blocks import qp_for
from magchain.solve.continuation import continue_to
from magchain.solve.methods import make_method
from magchain.solve.stability import _lowest_eigenpair, active_set, null_space
from magchain.solve.threads import single_threaded_blas

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "problems" / "validation_down.toml"


@contextlib.contextmanager
def patched(owner: object, name: str, value: object) -> Iterator[None]:
    """``owner.name`` set to ``value`` for the block."""
    old = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, old)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "bench" / "calls.md"))
    args = ap.parse_args()
    os.environ.setdefault("MAGCHAIN_COMPILE", "on")
    path = validation_path(SCENE)
    model = build_model(path.robot)
    solver = make_method("newton", model)
    p = path.params(30.0)
    eq = solver.solve(p)
    x, lam, one = eq.x, eq.lam_g, np.ones(1)
    rows = []
    calls = {
        "kkt": (solver._kkt_call, (x, p, one, lam)),
        "residual": (solver._residual_call, (x, p, lam)),
        "shape": (solver._shape_call, (x, p)),
        "constraints": (solver._constraints_call, (x, p)),
        "objective": (solver._objective_call, (x, p)),
    }
    for name, (call, argv) in calls.items():
        call(*argv)
        trigger = call._local.bound[1]
        t = per_call(
            {"call": lambda c=call, a=argv: c(*a), "bare": trigger}, args.calls, args.rounds
        )
        rows.append(
            (
                f"`{name}` function ({call.function.name()})",
                "DenseCall",
                t["call"],
                "bare",
                t["bare"],
            )
        )
    # the step's own linear algebra at this equilibrium, as the solver calls it (one way only)
    hess, jac, g = solver.kkt_at(x, p, lam)
    idx = np.flatnonzero(active_set(g, model.lbg, lam, model.n_eq))
    sym = solver.symmetry_generator(x, p)
    act = np.isin(np.arange(g.size), idx)
    a = jac[idx]
    z = null_space(a, model.nx)
    hz = np.asfortranarray(z.T @ (0.5 * (hess + hess.T)) @ z)
    pieces = {
        f"KKT matrix factorized ({model.nx + idx.size} rows, dense LU)": (
            lambda: solver.factor_kkt(hess, jac, idx)
        ),
        f"null space of the {idx.size} active rows (QR)": lambda: null_space(a, model.nx),
        f"lowest eigenpair of the reduced Hessian ({hz.shape[0]}×{hz.shape[0]})": (
            lambda: _lowest_eigenpair(hz.copy(order="F"))
        ),
    }
    with single_threaded_blas():  # as in a solve
        t = per_call(pieces, max(args.calls // 4, 50), args.rounds)
    for name, us in t.items():
        rows.append((name, "LAPACK through SciPy", us, "", float("nan")))
    # the whole test: compiled (second_order.c) against Python, the same eigenvalue (checked)
    test_kernel = solver.test_kernel
    if test_kernel is not None:

        def test_with(k):
            def go():
                solver.test_kernel = k
                return solver.verdict(hess, jac, idx, sym, act, False)

            return go

        same = test_with(test_kernel)().min_eigenvalue == test_with(None)().min_eigenvalue
        assert same and test_kernel.verified, "the compiled second-order test differs"
        with single_threaded_blas():
            t = per_call(
                {"c": test_with(test_kernel), "p": test_with(None)},
                max(args.calls // 4, 50),
                args.rounds,
            )
        solver.test_kernel = test_kernel
        rows.append(
            (
                "whole second-order test (null space, reduced Hessian, eigenpair)",
                "compiled (second_order.c)",
                t["c"],
                "Python",
                t["p"],
            )
        )
    # the tangent prediction and the chord iteration: compiled (chord.c) against the Python
    # loop, the same operations (identical results, checked)
    kernel = solver.chord_kernel
    if kernel is not None:
        p_to = path.params(31.0)
        x_off = x + 1e-4 * np.cos(np.arange(x.size))
        lu = solver.factor_kkt(hess, jac, idx)
        o = solver.options

        def with_kernel(k, run):
            def go():
                solver.chord_kernel = k
                try:
                    return run()
                finally:
                    solver.chord_kernel = kernel

            return go

        def chord_c():
            return kernel(
                x_off, lam, p, idx, lu, o.newton_tol, o.newton_max_iter, o.newton_max_step, 0.1
            )

        def chord_py():
            return solver._chord_iteration(p, x_off.copy(), lam.copy(), idx, lu)

        def predict():
            return solver.predict(x, lam, p, p_to)

        got_c, got_py = chord_c(), chord_py()
        assert got_c[0] == got_py[0] == "" and np.array_equal(got_c[1], got_py[1])
        assert np.array_equal(with_kernel(kernel, predict)()[0], with_kernel(None, predict)()[0])
        with single_threaded_blas():
            t = per_call(
                {
                    "pc": with_kernel(kernel, predict),
                    "pp": with_kernel(None, predict),
                    "cc": chord_c,
                    "cp": chord_py,
                },
                max(args.calls // 4, 50),
                args.rounds,
            )
        rows.append(
            ("tangent prediction (1° of ψ)", "compiled (chord.c)", t["pc"], "Python", t["pp"])
        )
        rows.append(
            (
                f"chord iteration, {got_c[4]} iterations from 0.1 mm off",
                "compiled (chord.c)",
                t["cc"],
                "Python",
                t["cp"],
            )
        )

        # a whole Newton solve and a whole continuation leg, with their second-order tests:
        # one C call (magchain_newton, magchain_leg) against the Python around the C chord
        # iteration (the same results, checked)
        def newton_solve():
            return solver.newton(p, x_off, lam)[0]

        def newton_python():
            with patched(type(kernel), "newton", lambda *a, **k: None):
                return newton_solve()

        def leg(compiled):
            def go():
                if not compiled:
                    solver.compiled_leg = None
                try:
                    return continue_to(solver, p, eq, p_to)
                finally:
                    solver.__dict__.pop("compiled_leg", None)

            return go

        a_n, b_n = newton_solve(), newton_python()
        assert np.array_equal(a_n[0].x, b_n[0].x) and a_n[1].min_eigenvalue == b_n[1].min_eigenvalue
        a_l, b_l = leg(True)(), leg(False)()
        assert np.array_equal(a_l.x, b_l.x) and a_l.min_eigenvalue == b_l.min_eigenvalue
        with single_threaded_blas():
            t = per_call(
                {"nc": newton_solve, "np": newton_python, "lc": leg(True), "lp": leg(False)},
                max(args.calls // 8, 25),
                args.rounds,
            )
        rows.append(
            (
                f"Newton solve from 0.1 mm off ({a_n[0].iterations} iterations), with its test",
                "compiled (magchain_newton)",
                t["nc"],
                "Python around the C iteration",
                t["np"],
            )
        )
        rows.append(
            (
                "continuation leg (1° of ψ), with its test",
                "compiled (magchain_leg)",
                t["lc"],
                "Python around the C pieces",
                t["lp"],
            )
        )
    # the Hessian's scatter, both ways
    f = solver._kkt_call.function
    sp = f.sparsity_out(0)
    r, c = (np.asarray(v, dtype=np.intp) for v in sp.get_triplet())
    nr, nc = f.size_out(0)
    flat = r * nc + c
    vals = hess[r, c]  # its nonzeros, in the function's order

    def by_flat() -> np.ndarray:
        out = np.zeros(nr * nc)
        out[flat] = vals
        return out.reshape(nr, nc)

    def by_pairs() -> np.ndarray:
        out = np.zeros((nr, nc))
        out[r, c] = vals
        return out

    assert np.array_equal(by_flat(), by_pairs())
    t = per_call({"flat": by_flat, "pairs": by_pairs}, args.calls, args.rounds)
    rows.append(
        (
            f"Hessian {nr}×{nc}, {sp.nnz()} nonzeros, scattered dense",
            "flat indices",
            t["flat"],
            "row and column indices",
            t["pairs"],
        )
    )
    # the planners' QP, both ways
    n = int(model.positions.shape[0])
    qp = qp_for(n)
    rng = np.random.default_rng(0)
    jt = rng.normal(size=(3, 5))
    rows_a = n + 3 * (n - 1)
    qargs = {
        "h": jt.T @ jt + 0.1 * np.eye(5),
        "g": rng.normal(size=5),
        "a": rng.normal(size=(rows_a, 5)),
        "lba": np.full(rows_a, -2.0),
        "uba": np.full(rows_a, 2.0),
        "lbx": np.full(5, -0.3),
        "ubx": np.full(5, 0.3),
    }
    same = np.array_equal(qp(**qargs)["x"], np.asarray(qp.function(**qargs)["x"]).ravel())
    assert same
    t = per_call(
        {"named": lambda: qp(**qargs), "casadi": lambda: qp.function(**qargs)},
        max(args.calls // 10, 50),
        args.rounds,
    )
    rows.append(
        (
            f"planners' QP (5 variables, {rows_a} rows, daqp)",
            "NamedCall",
            t["named"],
            "CasADi keyword call",
            t["casadi"],
        )
    )
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - optional dependency
        ThreadpoolController = None
    if ThreadpoolController is not None:
        controller = ThreadpoolController()  # found once, as magchain does

        def ours() -> None:
            with single_threaded_blas():
                pass

        def theirs() -> None:
            with controller.limit(limits=1, user_api="blas"):
                pass

        t = per_call({"ours": ours, "theirs": theirs}, max(args.calls // 4, 50), args.rounds)
        rows.append(
            (
                "one BLAS thread, entered and left",
                "single_threaded_blas",
                t["ours"],
                "ThreadpoolController.limit",
                t["theirs"],
            )
        )
    lines = [
        "| operation | as magchain does it | µs per call | against | µs per call |",
        "|---|---|---:|---|---:|",
    ]
    for op, a, ta, b, tb in rows:
        other = f"{tb:.1f}" if np.isfinite(tb) else "—"
        lines.append(f"| {op} | {a} | {ta:.1f} | {b or '—'} | {other} |")
    lines += [
        "",
        f"Measured by `scripts/bench_calls.py` on {os.cpu_count()} cores (1-minute load average "
        f"{os.getloadavg()[0]:.1f} at the end; {machine_reference()}): the validation chain's"
        " functions compiled; "
        f"fastest of {args.rounds} rounds, the two variants of a row alternating. *bare*: the "
        "compiled evaluation alone, on arguments already in its buffers.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    write_text(args.out, text)


if __name__ == "__main__":
    main()
