"""Forward statics: the minimum-energy shape for given loads, with IPOPT.

:class:`ForwardSolver` builds the NLP graph and the IPOPT solvers once for a model; every solve
after that only changes the parameter vector, the start point and the multipliers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..models.base import PARAM_SLICES, SymbolicModel
from ..results import ENERGY_TERMS, Equilibrium
from .stability import StabilityVerdict, reduced_hessian_test

__all__ = ["ForwardSolver", "SolverOptions"]

SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class SolverOptions:
    """Options of :class:`ForwardSolver`.

    Attributes
    ----------
    tol : float
        IPOPT's convergence tolerance on the scaled problem.
    max_iter : int
        IPOPT iteration limit per solve.
    hessian : str
        ``"exact"`` or ``"limited-memory"`` (IPOPT's quasi-Newton).
    warm_mu : float
        Initial barrier parameter of a warm-started solve.
    escape_step : float
        Largest change of a scaled variable when leaving a saddle along negative curvature.
    feasibility_tol : float
        Largest constraint violation (scaled) accepted as converged.
    """

    tol: float = 1e-10
    max_iter: int = 500
    hessian: str = "exact"
    warm_mu: float = 1e-7
    escape_step: float = 0.1
    feasibility_tol: float = 1e-7

    def ipopt(self, warm: bool) -> dict[str, Any]:
        """The nlpsol options dictionary."""
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": self.tol,
            "ipopt.acceptable_tol": 1e-7,
            "ipopt.max_iter": self.max_iter,
            "ipopt.hessian_approximation": self.hessian,
        }
        if warm:
            opts.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.warm_start_bound_push": 1e-9,
                    "ipopt.warm_start_bound_frac": 1e-9,
                    "ipopt.warm_start_slack_bound_push": 1e-9,
                    "ipopt.warm_start_slack_bound_frac": 1e-9,
                    "ipopt.warm_start_mult_bound_push": 1e-9,
                    "ipopt.mu_init": self.warm_mu,
                }
            )
        return opts


class ForwardSolver:
    """The statics of one model, built once and solved for any parameters.

    Parameters
    ----------
    model : SymbolicModel
    options : SolverOptions
    """

    method = "ipopt"

    def __init__(self, model: SymbolicModel, options: SolverOptions | None = None) -> None:
        self.model = model
        self.options = options or SolverOptions()
        t0 = time.perf_counter()
        x, p, g = model.x, model.p, model.g
        nlp = {"x": x, "p": p, "f": model.objective, "g": g}
        self._cold = ca.nlpsol("cold", "ipopt", nlp, self.options.ipopt(warm=False))
        self._warm = ca.nlpsol("warm", "ipopt", nlp, self.options.ipopt(warm=True))
        terms = ca.vertcat(*[model.terms[k] for k in ENERGY_TERMS])
        self._shape = ca.Function(
            "shape", [x, p], [model.positions, model.dipoles, model.tip, terms]
        )
        lam = ca.SX.sym("lam", g.numel())
        hess = ca.hessian(model.objective + ca.dot(lam, g), x)[0]
        self._kkt = ca.Function("kkt", [x, p, lam], [hess, ca.jacobian(g, x), g])
        self.build_time_s = time.perf_counter() - t0
        if self.options.hessian != "exact":
            self.method = "ipopt-lbfgs"

    @property
    def name(self) -> str:
        """The method's registry name (``"ipopt"``, ``"ipopt-lbfgs"``)."""
        return self.method

    # -- pieces ------------------------------------------------------------------------------
    def initial(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """The straight start point for parameters ``p``."""
        return self.model.initial(np.asarray(p, dtype=float))

    def stability(
        self, x: NDArray[np.float64], p: NDArray[np.float64], lam_g: NDArray[np.float64]
    ) -> StabilityVerdict:
        """Reduced-Hessian test at ``x`` with multipliers ``lam_g``."""
        hess, jac, g = self._kkt(x, p, lam_g)
        return reduced_hessian_test(
            np.asarray(hess),
            np.asarray(jac),
            np.asarray(g).ravel(),
            self.model.lbg,
            np.asarray(lam_g, dtype=float).ravel(),
            self.model.n_eq,
            symmetry=self.symmetry_generator(x, p),
        )

    def symmetry_generator(
        self, x: NDArray[np.float64], p: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """The rotation about the base axis at ``x``, when the loads are symmetric about it.

        The loads are axisymmetric when the uniform field, the magnet's offset from the base and
        its moment, and gravity (if the robot has mass) are all parallel to the base direction.
        Models stack x as 3-vectors in the base-centred frame, so the generator is u × block.
        """
        u = p[PARAM_SLICES["base_dir"]]
        vecs = [p[PARAM_SLICES["field"]], p[PARAM_SLICES["mag_mom"]]]
        if np.linalg.norm(p[PARAM_SLICES["mag_mom"]]) > 0.0:
            vecs.append(p[PARAM_SLICES["mag_pos"]] - p[PARAM_SLICES["base_pos"]])
        if self.model.meta.get("gravity", True):
            vecs.append(p[PARAM_SLICES["gravity"]])
        for v in vecs:
            nv = np.linalg.norm(v)
            if nv > 0.0 and np.linalg.norm(np.cross(u, v)) > 1e-9 * nv:
                return None
        return np.cross(u, np.asarray(x, dtype=float).reshape(-1, 3)).ravel()

    def evaluate(self, x: NDArray[np.float64], p: NDArray[np.float64]) -> dict[str, Any]:
        """Positions (m), dipoles, tip (m) and energy terms (J) at ``x``."""
        pos, dip, tip, terms = self._shape(x, p)
        e = self.model.energy_scale * np.asarray(terms).ravel()
        energy = {k: float(v) for k, v in zip(ENERGY_TERMS, e, strict=True)}
        energy["total"] = float(sum(energy.values()))
        return {
            "positions": np.asarray(pos),
            "dipoles": np.asarray(dip),
            "tip": np.asarray(tip).ravel(),
            "energy": energy,
        }

    def _ipopt(self, p, x0, lam_g0, lam_x0, warm: bool):
        args: dict[str, Any] = {"x0": x0, "p": p, "lbg": self.model.lbg, "ubg": self.model.ubg}
        solver = self._cold
        if warm and lam_g0 is not None:
            solver = self._warm
            args["lam_g0"] = lam_g0
            args["lam_x0"] = np.zeros(self.model.nx) if lam_x0 is None else lam_x0
        sol = solver(**args)
        stats = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        lam_g = np.asarray(sol["lam_g"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        viol = np.concatenate(
            [np.abs(g[: self.model.n_eq]), np.maximum(self.model.lbg - g, 0.0)[self.model.n_eq :]]
        )
        ok = stats["return_status"] in SUCCESS_STATUSES and float(np.max(viol, initial=0.0)) < (
            self.options.feasibility_tol
        )
        return x, lam_g, float(sol["f"]), ok, stats["return_status"], int(stats["iter_count"])

    # -- the solve ---------------------------------------------------------------------------
    def solve(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64] | None = None,
        lam_g0: NDArray[np.float64] | None = None,
        *,
        warm: bool = True,
        stability: bool = True,
        escape: bool = True,
    ) -> Equilibrium:
        """Minimize the energy for parameters ``p``.

        Parameters
        ----------
        p : ndarray, shape (18,)
            Parameter vector (:func:`magchain.models.pack_params`).
        x0 : ndarray or None
            Start point (scaled); None: the straight robot.
        lam_g0 : ndarray or None
            Constraint multipliers of a previous solution; with ``warm`` they warm-start IPOPT.
        warm : bool
            Use IPOPT's warm start when ``lam_g0`` is given.
        stability : bool
            Run the second-order test.
        escape : bool
            When the stationary point found is unstable, perturb along the most negative
            curvature direction (both ways) and solve again; keep the lower stable result.
        """
        t0 = time.perf_counter()
        p = np.asarray(p, dtype=float)
        if x0 is None:
            x0, lam_g0 = self.initial(p), None
        x, lam_g, _, ok, status, iters = self._ipopt(p, x0, lam_g0, None, warm)
        verdict = self.stability(x, p, lam_g) if (stability and ok) else None
        escaped = False
        if verdict is not None and not verdict.stable and escape:
            best = None
            step = self.options.escape_step / max(np.max(np.abs(verdict.direction)), 1e-12)
            for sign in (1.0, -1.0):
                xt = x + sign * step * verdict.direction
                cand = self._ipopt(p, xt, None, None, False)
                if not cand[3]:
                    continue
                vt = self.stability(cand[0], p, cand[1])
                if vt.stable and (best is None or cand[2] < best[0][2] - 1e-12):
                    best = (cand, vt)
            if best is not None:
                (x, lam_g, _f, ok, status, iters), verdict = best
                escaped = True
        shape = self.evaluate(x, p)
        return Equilibrium(
            positions=shape["positions"],
            dipoles=shape["dipoles"],
            tip=shape["tip"],
            energy=shape["energy"],
            success=ok,
            status=status,
            iterations=iters,
            solve_time_s=time.perf_counter() - t0,
            stable=bool(verdict.stable) if verdict is not None else False,
            min_eigenvalue=verdict.min_eigenvalue if verdict is not None else float("nan"),
            x=x,
            lam_g=lam_g,
            escaped_saddle=escaped,
            method=self.method,
            model=self.model.rung,
        )

    def with_options(self, **changes: Any) -> ForwardSolver:
        """A new solver of the same model with some options changed."""
        return ForwardSolver(self.model, replace(self.options, **changes))
