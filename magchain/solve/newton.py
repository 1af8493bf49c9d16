"""Newton steps on the KKT system for continuation, with IPOPT as the fallback.

A continuation step changes the loads a little, so the new equilibrium is close to the previous
one and has the same active constraints. On that active set the equilibrium solves the square
system of the KKT conditions

    ∇f(x) + Aᵀλ = 0,    g_A(x) = lbg_A,

which Newton's method solves in two or three iterations from the previous shape and multipliers,
each a single evaluation of the Hessian of the Lagrangian and one dense linear solve, with none
of an interior-point method's barrier and line-search machinery. The step is handed to IPOPT
(warm-started from the same point, with the saddle escape) when Newton does not converge within
``newton_max_iter`` iterations, takes a step longer than ``newton_max_step`` (with the KKT
matrix of the point it is at: a chord step that long is first taken again with it), ends with
an active inequality pulling instead of pushing (the active set changed: a contact opens), a
violated constraint (a contact closes) or a reduced Hessian that is not positive definite. The
stability test is run on every Newton result, whatever the caller asked, because Newton's method
does not know minima from saddles.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..cache import same_bits
from ..results import Equilibrium
from .chord import LEG_SETTINGS, LegOutcome, NewtonOutcome
from .descent import Descent, descend, descent_pays
from .fastcall import DenseCall
from .forward import _ONE, ForwardSolver, Found, NlpOutcome, model_functions
from .kkt import DenseLU, independent_rows
from .stability import (
    ACTIVE_GAP,
    ACTIVE_MULTIPLIER,
    CERTIFY_MARGIN,
    CERTIFY_PENALTIES,
    STABLE_EIGENVALUE,
    StabilityVerdict,
    active_set,
)

__all__ = ["DESCENT_STATUS", "NEWTON_STATUS", "NewtonSolver"]

NEWTON_STATUS = "Newton_Converged"
"""``Equilibrium.status`` of a step solved by Newton's method."""
DESCENT_STATUS = "Descent_Converged"
"""``Equilibrium.status`` of a solve without multipliers solved by projected Newton descent."""
CHORD_RATIO = 0.1
"""A chord iteration whose residual fell by less than this factor is followed by a true Newton
step (the KKT matrix of the point reached)."""


class NewtonSolver(ForwardSolver):
    """Continuation steps by Newton's method on the KKT system, cold solves by projected Newton
    descent, IPOPT as the fallback of both.

    :meth:`solve` tries Newton from (``x0``, ``lam_g0``) when both are given and ``warm``, and
    the descent (:meth:`descend`) from ``x0`` otherwise; when either gives up, IPOPT solves as
    in :class:`ForwardSolver`.

    Parameters
    ----------
    model : SymbolicModel
    options : SolverOptions
        The ``newton_*`` fields set the iteration; the others configure the IPOPT fallback.

    Notes
    -----
    A result that IPOPT produced after Newton or the descent gave up carries
    ``extra["fallback"]``, the reason (``"descent: ..."`` for the descent).
    """

    method = "newton"
    descent_kernel: Any = None
    """The projected Newton descent compiled (:class:`~magchain.solve.descent_kernel.
    DescentKernel`), built where the model's functions are compiled, the descent pays
    (:func:`~magchain.solve.descent.descent_pays`) and ``SolverOptions.compiled_descent``
    does not turn it off; None: the descent in Python."""

    @functools.cached_property
    def _hessian_call(self) -> DenseCall:
        """The Python descent's Hessian of the Lagrangian (its first output): where the solver
        evaluates the model's own KKT graph, the model's ``hessian`` function (built at the
        first descent), that graph's first output alone; where it evaluates a compiled KKT
        function, that one."""
        funcs = model_functions(self.model)
        if self._kkt is not funcs["kkt"]:
            return self._kkt_call
        return DenseCall(funcs["hessian"])

    def _own_solve(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64],
        lam_g0: NDArray[np.float64] | None,
        certify: bool = False,
    ) -> tuple[Found | None, dict[str, Any] | None]:
        """Newton from (``x0``, ``lam_g0``), or without multipliers the descent from ``x0`` where
        it applies (:attr:`descent_applies`); when either gives up, IPOPT's result says why.
        Where the descent does not apply, a start that is already a KKT point
        (:meth:`rest_multipliers`) goes to Newton's method, and to IPOPT when that does not
        find it a minimum."""
        if lam_g0 is not None:
            found, reason = self.newton(p, x0, lam_g0, certify)
        elif self.descent_applies:
            found, reason = self.descend(p, x0, certify)
        else:  # a start that is already an equilibrium needs only Newton's certificate
            lam = self.rest_multipliers(p, x0)
            found = None if lam is None else self.newton(p, x0, lam, certify)[0]
            return found, None
        return (found, None) if found is not None else (None, {"fallback": reason})

    def rest_multipliers(
        self, p: NDArray[np.float64], x: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """Multipliers that make ``x`` a KKT point at ``p`` (the equalities' by least squares,
        the inequalities' zero), or None when it is not one within ``newton_tol``: the
        straight robot in a field along it, or in none, is already an equilibrium, which
        Newton's method then certifies (stable or not) without an IPOPT solve."""
        o, model = self.options, self.model
        n_eq, lbg = model.n_eq, model.lbg
        g, a = self._constraints_call(x, p)
        if self.violation(g) > o.feasibility_tol or np.any(g[n_eq:] - lbg[n_eq:] < ACTIVE_GAP):
            return None  # infeasible, or touching an inequality: not for a least-squares test
        grad = self._objective_call(x, p)[1]
        lam_eq = np.linalg.lstsq(a.T, -grad, rcond=None)[0]
        if not float(np.max(np.abs(grad + a.T @ lam_eq), initial=0.0)) <= o.newton_tol:
            return None
        lam = np.zeros(lbg.shape[0])
        lam[:n_eq] = lam_eq
        return lam

    def _build_functions(self) -> None:
        super()._build_functions()
        funcs = model_functions(self.model)
        self._constraints = funcs["constraints"]
        self._constraints_call = DenseCall(self._constraints)
        self._objective = funcs["objective"]
        self._objective_call = DenseCall(self._objective)
        model, n_eq = self.model, self.model.n_eq
        self.descent_applies = bool(
            np.array_equal(model.lbg[:n_eq], model.ubg[:n_eq])
            and np.all(model.ubg[n_eq:] == np.inf)
            and descent_pays(model.nx, n_eq)
        )
        """Whether solves without multipliers try the descent: the constraints are equalities
        followed by ``g >= lbg``, and the problem is small enough (:func:`descent_pays`)."""

    def _found(
        self,
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        p: NDArray[np.float64],
        verdict: StabilityVerdict,
        status: str,
        iterations: int,
        shape: dict[str, Any] | None = None,
    ) -> Found:
        """A stable point of Newton or the descent as :meth:`_own_solve` returns it (``shape``:
        :meth:`evaluate` at ``x``, evaluated here when not given)."""
        shape = self.evaluate(x, p) if shape is None else shape
        f = shape["energy"]["total"] / self.model.energy_scale
        return NlpOutcome(x, lam, f, True, status, iterations), verdict, shape

    def descend(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64],
        certify: bool = False,
        max_iter: int | None = None,
    ) -> tuple[Found | None, str]:
        """Projected Newton descent (:mod:`magchain.solve.descent`) from ``x0``, for a solve
        without multipliers; returns as :meth:`newton` (``max_iter``: the iteration limit,
        ``descent_max_iter`` when None).

        The result must satisfy every inequality and pass the stability test (a certificate
        when ``certify``); otherwise the reason is returned, and :meth:`solve` hands the solve
        to IPOPT, with its saddle escape.
        """
        o, model = self.options, self.model
        n_eq, lbg = model.n_eq, model.lbg
        lam = np.zeros(lbg.shape[0])

        def constraints(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
            g, a = self._constraints_call(x, p)
            gap = g - lbg
            return gap[:n_eq], a, gap[n_eq:]

        def objective(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
            return self._objective_call(x, p)

        def hessian(x: NDArray[np.float64], lam_eq: NDArray[np.float64]) -> NDArray[np.float64]:
            lam[:n_eq] = lam_eq
            return self._hessian_call(x, p, _ONE, lam)[0]

        settings = {
            "tol": o.newton_tol,
            "max_iter": o.descent_max_iter if max_iter is None else max_iter,
            "max_step": o.descent_max_step,
            "slack_tol": o.feasibility_tol,
        }
        kernel = self.descent_kernel if o.compiled_descent else None

        def python() -> Descent:
            return descend(x0, constraints, objective, hessian, **settings)

        if kernel is None:
            d = python()
        else:  # the compiled descent, checked against the Python one at its first call
            d = kernel.checked(lambda: kernel(np.asarray(x0, dtype=float), p, **settings), python)
        if not d.converged:
            return None, f"descent: {d.reason}"
        lam = np.zeros(lbg.shape[0])
        lam[:n_eq] = d.lam
        shape = self.evaluate(d.x, p)
        if self.violation(shape["g"]) > o.feasibility_tol:
            return None, "descent: an inequality is violated (a contact closes)"
        verdict = self.stability(d.x, p, lam, certify)
        if not verdict.stable:
            return None, "descent: not a minimum"
        return self._found(d.x, lam, p, verdict, DESCENT_STATUS, d.iterations, shape), ""

    def _escape_from(
        self, p: NDArray[np.float64], x0: NDArray[np.float64]
    ) -> tuple[NlpOutcome, StabilityVerdict] | None:
        """The saddle escape's solve from ``x0``: the projected Newton descent first (a stable
        minimum in tens of iterations where IPOPT takes thousands), IPOPT when the descent does
        not apply or gives up (a contact on the way, no convergence)."""
        if self.descent_applies:
            found, _ = self.descend(p, x0, max_iter=self.options.escape_descent_max_iter)
            if found is not None:
                return found[0], found[1]
        return super()._escape_from(p, x0)

    def newton(
        self,
        p: NDArray[np.float64],
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        certify: bool = False,
    ) -> tuple[Found | None, str]:
        """Newton's method on the KKT system of the active set at (``x``, ``lam``); the result's
        stability verdict may be a certificate when ``certify`` (:meth:`ForwardSolver.solve`).

        The iteration is a chord method: the KKT matrix is the one of the start point (reused
        from the stability test that accepted it, when there was one, or from the
        :meth:`~ForwardSolver.predict` that predicted the start point) and is refreshed only
        when the residual stops falling fast; each iteration then costs one evaluation of
        ∇L and g, not of the Hessian. The Hessian is evaluated once at the end, for the
        stability test of the result and as the next step's KKT matrix.

        Returns
        -------
        found : tuple or None
            (outcome, stability verdict, evaluated shape) of a stable KKT point, or None.
        reason : str
            Why Newton gave up (empty when it did not).
        """
        o, model = self.options, self.model
        lbg, n_eq = model.lbg, model.n_eq
        x = x.copy()
        lam = lam.copy()
        cached, chord = self._last_kkt, self._chord
        if cached is not None and same_bits(cached[0], x):  # the previous step's end
            hess, jac, g = cached[3:]
        elif chord is not None and same_bits(chord[0], x):  # predicted from it
            hess, jac, g = chord[1:4]
        else:
            hess, jac, g = self.kkt(x, p, lam)
        active = active_set(g, lbg, lam, n_eq)
        if np.count_nonzero(active) > model.nx:
            # the KKT matrix is singular whatever the rows (rank at most twice the variables),
            # and of the size of every constraint: the multipliers are not of a solution
            return None, "more active constraints than variables"
        for update in range(o.newton_active_updates + 1):
            found, reason, end = self._newton_on(p, x, lam, active, hess, jac, certify)
            if found is not None or end is None or update == o.newton_active_updates:
                return found, reason
            # the active set changed: drop the inequalities that pull, add the violated ones,
            # and go on from where this iteration ended (a primal-dual active-set update)
            x, lam, g = end
            ineq = np.arange(lbg.shape[0]) >= n_eq
            opens = ineq & active & (lam > ACTIVE_MULTIPLIER)
            closes = ineq & ~active & (g - lbg < -o.feasibility_tol)
            active = (active & ~opens) | closes
            lam[opens] = 0.0
            hess, jac, g = self.kkt(x, p, lam)
        return None, "active set changed"

    def _newton_on(
        self,
        p: NDArray[np.float64],
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        active: NDArray[np.bool_],
        hess: NDArray[np.float64],
        jac: NDArray[np.float64],
        certify: bool,
    ) -> tuple[Found | None, str, tuple[NDArray[np.float64], ...] | None]:
        """Newton's method on the KKT system of the active set ``active`` from (``x``, ``lam``)
        (:meth:`newton`); the third value is (x, λ, g) where it ended when it converged on a
        set that turned out wrong (an inequality pulls or one is violated), else None."""
        o, n_eq = self.options, self.model.n_eq
        x = x.copy()
        lam = lam.copy()
        lam[~active] = 0.0
        idx = np.flatnonzero(active)
        lu = self._chord_factor(hess, jac, idx)
        if lu is None:  # dependent active rows: Newton on an independent subset of them
            keep = idx[independent_rows(jac[idx])]
            if keep.size < idx.size:
                lam[np.setdiff1d(idx, keep)] = 0.0  # the kept rows take the whole force
                idx = keep
                lu = self.factor_kkt(hess, jac, idx)
        if lu is None:
            return None, "singular KKT matrix", None
        kernel = self.chord_kernel
        if kernel is not None and isinstance(lu, DenseLU):  # the rest in one compiled call
            settings = self._leg_settings(np.inf, False)
            done = kernel.newton(x, lam, p, idx, lu, n_eq, settings, o.newton_max_iter)
            if done is not None:
                return self._newton_done(p, done, idx, active, certify)
        reason, x, lam, g, it = self._chord_iteration(p, x, lam, idx, lu)
        if reason:
            return None, reason, None
        ineq = idx[idx >= n_eq]
        if ineq.size and float(np.max(lam[ineq])) > ACTIVE_MULTIPLIER:
            return None, "active set changed (a contact opens)", (x, lam, g)
        if self.violation(g) > o.feasibility_tol:
            return None, "active set changed (a constraint is violated)", (x, lam, g)
        hess, jac, g = self.kkt_at(x, p, lam)
        verdict = self.verdict(hess, jac, idx, self.symmetry_generator(x, p), active, certify)
        if not verdict.stable:
            return None, "not a minimum", None
        return self._found(x, lam, p, verdict, NEWTON_STATUS, it), "", None

    def _newton_done(
        self,
        p: NDArray[np.float64],
        done: NewtonOutcome,
        idx: NDArray[np.intp],
        active: NDArray[np.bool_],
        certify: bool,
    ) -> tuple[Found | None, str, tuple[NDArray[np.float64], ...] | None]:
        """What :meth:`_newton_on` returns for the compiled call's outcome ``done``: the same
        reasons, and at a solution the same test on the KKT matrices it evaluated there (kept
        as :meth:`kkt_at` keeps them) and the shape it evaluated."""
        if done.shape is None or done.kkt is None or done.x is None or done.lam is None:
            ended = None if done.x is None else (done.x, done.lam, done.g)
            return None, done.reason, ended
        x, lam, p = done.x, done.lam, np.array(p, dtype=float)
        verdict = self._judge(x, p, lam, done.kkt, idx, active, certify)
        if not verdict.stable:
            return None, "not a minimum", None
        shape = self.shape_of(done.shape)
        return self._found(x, lam, p, verdict, NEWTON_STATUS, done.iterations, shape), "", None

    def _judge(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam: NDArray[np.float64],
        kkt: tuple[NDArray[np.float64], ...],
        idx: NDArray[np.intp],
        active: NDArray[np.bool_],
        certify: bool,
    ) -> StabilityVerdict:
        """The second-order test of :meth:`_newton_on` at the solution (``x``, ``lam``) of a
        compiled call, on the KKT matrices ``kkt`` (Hessian, Jacobian, g) it evaluated there,
        which the solver keeps as :meth:`kkt_at` keeps them."""
        hess, jac, g = kkt
        self._last_kkt = (x.copy(), p, lam.copy(), hess, jac, g)
        return self.verdict(hess, jac, idx, self.symmetry_generator(x, p), active, certify)

    def _chord_iteration(
        self,
        p: NDArray[np.float64],
        x: NDArray[np.float64],
        lam: NDArray[np.float64],
        idx: NDArray[np.intp],
        lu: Any,
    ) -> tuple[str, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]:
        """The chord iteration of :meth:`_newton_on` on the active rows ``idx`` from (``x``,
        ``lam``) (updated in place) with the chord's factorization ``lu``: (why it gave up,
        empty when it converged; x, λ and g where it ended; the iterations). What
        :class:`~magchain.solve.chord.ChordKernel` does in C."""
        o, nx, lbg = self.options, self.model.nx, self.model.lbg
        last = np.inf
        for it in range(o.newton_max_iter + 1):
            grad, g = self._residual_call(x, p, lam)
            r = np.concatenate([grad, g[idx] - lbg[idx]])
            res = float(np.max(np.abs(r)))
            if not np.isfinite(res):
                return "non-finite residual", x, lam, g, it
            if res <= o.newton_tol:
                return "", x, lam, g, it
            if it == o.newton_max_iter:
                break
            fresh = res > CHORD_RATIO * last  # the chord is too old: a true Newton step
            if fresh and (lu := self._fresh_factor(x, p, lam, idx)) is None:
                return "singular KKT matrix", x, lam, g, it
            last = res
            step = lu(-r)
            if not fresh and not _short(step, nx, o.newton_max_step):
                # too long a chord step (its matrix is that of another point): a true one
                if (lu := self._fresh_factor(x, p, lam, idx)) is None:
                    return "singular KKT matrix", x, lam, g, it
                step = lu(-r)
            if not _short(step, nx, o.newton_max_step):
                return "step too long", x, lam, g, it
            x += step[:nx]
            lam[idx] += step[nx:]
        return "no convergence", x, lam, g, o.newton_max_iter

    def compiled_leg(
        self,
        p_from: NDArray[np.float64],
        start: Equilibrium,
        p_to: NDArray[np.float64],
        jump_tol: float,
        certify: bool,
    ) -> Equilibrium | None:
        """The continuation leg from ``start`` (an equilibrium at ``p_from``) to ``p_to`` in
        one compiled call (:meth:`~magchain.solve.chord.ChordKernel.leg`), where it is the leg
        :func:`~magchain.solve.continuation.continue_to` accepts at once: the same prediction,
        Newton iterates and result, bit for bit. The second-order test is the default one
        (:meth:`verdict`, on the KKT matrices the call returns), or with ``certify`` the
        Cholesky certificate (:func:`~magchain.solve.stability.certify_stable`, in the call)
        with ``min_eigenvalue`` NaN. None where there is no compiled kernel or the leg is not
        one of those (a changing active set, a jump of more than ``jump_tol`` model lengths
        from the prediction, a test that does not find a minimum or a certificate that proves
        nothing, Newton giving up): the caller then takes it the default way.

        The certificate is taken without the rotation about the base axis that loads
        symmetric about it leave free (:meth:`symmetry_generator`): there it fails, and the
        default test, modulo the rotation, runs. Where it succeeds it proves more than that
        test asks (positive curvature on a larger space), so the verdicts agree."""
        kernel = self.chord_kernel
        if kernel is None:
            return None
        t0 = time.perf_counter()
        done = kernel.leg(
            start.x,
            start.lam_g,
            p_from,
            p_to,
            self.model.n_eq,
            self._leg_settings(jump_tol, certify),
            self.options.newton_max_iter,
        )
        if not isinstance(done, LegOutcome):
            return None
        p = np.array(p_to, dtype=float)
        if done.kkt is None:  # the call's certificate proved it stable
            verdict = StabilityVerdict(
                True, float("nan"), np.zeros(self.model.nx), np.zeros(0, bool)
            )
        else:  # the default test, as NewtonSolver._newton_on makes it
            active = np.zeros(self.model.lbg.shape[0], dtype=bool)
            active[done.rows] = True
            verdict = self._judge(done.x, p, done.lam, done.kkt, done.rows, active, True)
            if not verdict.stable:
                return None
        shape = self.shape_of(done.shape)
        out, verdict, shape = self._found(
            done.x, done.lam, p, verdict, NEWTON_STATUS, done.iterations, shape
        )
        return self._finish(p, out, t0, False, False, verdict, shape=shape)

    def _leg_settings(self, jump_tol: float, certify: bool) -> NDArray[np.float64]:
        """The settings of :meth:`compiled_leg` (:data:`~magchain.solve.chord.LEG_SETTINGS`),
        made once per jump tolerance and test."""
        made = self.__dict__.setdefault("_legs", {})
        key = (jump_tol, certify)
        if key in made:
            return made[key]
        o = self.options
        values = {
            "tol": o.newton_tol,
            "max_step": o.newton_max_step,
            "ratio": CHORD_RATIO,
            "feasibility_tol": o.feasibility_tol,
            "jump": jump_tol * self.model.length_scale,
            "active_gap": ACTIVE_GAP,
            "active_multiplier": ACTIVE_MULTIPLIER,
            "stable_eigenvalue": STABLE_EIGENVALUE,
            "certify_margin": CERTIFY_MARGIN,
            "penalty_1": CERTIFY_PENALTIES[0],
            "penalty_2": CERTIFY_PENALTIES[1],
            "certify": float(certify),
        }
        made[key] = np.array([values[k] for k in LEG_SETTINGS])
        return made[key]

    def _fresh_factor(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam: NDArray[np.float64],
        idx: NDArray[np.intp],
    ) -> Any:
        """The KKT matrix of the active rows ``idx`` at (``x``, ``p``, ``lam``), factorized
        (None: singular)."""
        hess, jac, _ = self.kkt(x, p, lam)
        return self.factor_kkt(hess, jac, idx)

    def _chord_factor(
        self, hess: NDArray[np.float64], jac: NDArray[np.float64], idx: NDArray[np.intp]
    ) -> Any:
        """The KKT matrix of ``hess`` and the rows ``idx`` of ``jac``, factorized (None:
        singular): the factorization :meth:`~ForwardSolver.predict` made, when these are the
        matrix and rows it predicted with."""
        chord = self._chord
        if chord is not None and chord[1] is hess and same_bits(chord[4], idx):
            return chord[5]
        return self.factor_kkt(hess, jac, idx)


def _short(step: NDArray[np.float64], nx: int, max_step: float) -> bool:
    """A finite Newton step that changes no scaled variable by more than ``max_step``."""
    return bool(np.all(np.isfinite(step)) and float(np.max(np.abs(step[:nx]))) <= max_step)
