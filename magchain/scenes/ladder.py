"""Solving any rung of the model ladder with any method of the method ladder.

Most rungs are plain NLPs in the 18 shared parameters and every method solves them directly.
Two kinds need more, which :class:`RungSolver` adds around any method
(:class:`magchain.solve.methods.Method`):

- **Sampled fields** (``exact``, ``uniform``, ``gradient``). The exact cylinder field is numeric
  (a closed form in elliptic integrals, :mod:`magchain.physics.cylinder`), not symbolic, so the
  ``exact`` model takes, at each sphere, the dipole field plus an affine correction c + G·p
  whose 12 numbers are parameters. The solver samples the exact field and
  its gradient at the current shape, solves, re-samples at the new shape, and repeats until what
  is left of the iteration (the last move times κ/(1 − κ), κ the ratio of the last two moves) is
  below :data:`RESAMPLE_TOL`; on the first solve of a call, κ is the largest of the recently
  measured ones times :data:`KAPPA_SAFETY`. The iteration contracts fast (κ ≈ 1e-3 for the
  validation chain: the first solve is already within a few µm), so a cold solve costs two NLP
  solves and a small continuation step one or two. Solves without the stability test (the
  inner legs of a continuation, whose shape only starts the next leg) sample once. At the fixed
  point the field and its gradient at every sphere are the exact ones, so the forces and
  torques, i.e. the stationarity conditions, are those of the exact model; only
  the stability test neglects the correction's curvature (second derivative of exact minus
  dipole field, smaller than the dipole field's own by the same (D/r)² as the correction).
  ``uniform`` and ``gradient`` sample once per load, at the base.
- **The planar rung**. The 2-D model's unknowns are in-plane coordinates in the plane of
  symmetry. Its solution is embedded in 3-D (``x`` of the result is always the 3-D layout, so
  results of every rung can warm-start each other). The constraints are the 3-D ones in the same
  order, and at a planar KKT point the 3-D gradient of the Lagrangian vanishes out of plane by
  symmetry, so the 2-D multipliers are the 3-D ones. Stability is judged by the 3-D reduced
  Hessian — a planar minimum can be unstable out of plane. When it is and ``escape`` is asked,
  the 3-D rung takes over from the embedded shape.

The magnet's size (diameter, length) is not in the parameter vector; a :class:`RungSolver` is made
for one magnet shape (the steps of a scene only move the magnet), its moment and pose come from p.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..cache import BuildCache, same_bits
from ..designs.registry import design_of
from ..models.ball_chain import ChainRung, ExactField, chain_state
from ..models.base import N_PARAMS, PARAM_SLICES, SymbolicModel
from ..models.factory import build_model
from ..physics.cylinder import cylinder_field_and_gradient, cylinder_remanence, field_backend
from ..results import Equilibrium
from ..solve.fastcall import DenseCall
from ..solve.forward import SolverOptions, axial_generator, model_functions
from ..solve.methods import DEFAULT_METHOD, Method
from ..solve.stability import StabilityVerdict, active_set, reduced_hessian
from .solvers import solver_for

_ONE = np.ones(1)

__all__ = [
    "RESAMPLE_TOL",
    "RungSolver",
    "SpatialKKT",
    "axial_generator",
    "exact_sampler",
    "needs_wrapper",
    "rung_solver",
]

RESAMPLE_TOL = 1e-7
"""What may be left of the exact field's iteration (m of sphere motion) when it stops: 1 % of
the default model tolerance of 10 µm."""
KAPPA_SAFETY = 3.0
"""Factor on the largest recently measured contraction κ when it predicts a step's convergence."""
MAX_RESAMPLES = 12
"""Samplings before the iteration gives up (the result then says ``resample_converged: false``)."""

MagnetShape = tuple[float, float] | None
"""(diameter, length) of the external cylinder magnet in m, or None without a magnet."""


def exact_sampler(shape: MagnetShape) -> ExactField:
    """``exact(points, p) -> (B, G)``: the cylinder magnet's exact field (T) and gradient (T/m)
    at ``points`` (k, 3) in m, its centre, moment and axis taken from p (shape (18,)); evaluated
    by the backend ``$MAGCHAIN_FIELD`` names now (:func:`~magchain.physics.cylinder.field_backend`:
    an unknown name is bad input here, not in the middle of a solve)."""
    backend = field_backend()

    def exact(
        points: NDArray[np.float64], p: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        mom = np.asarray(p[PARAM_SLICES["mag_mom"]], dtype=float)
        nm = float(np.linalg.norm(mom))
        if shape is None or nm == 0.0:
            return np.zeros((pts.shape[0], 3)), np.zeros((pts.shape[0], 3, 3))
        diameter, length = shape
        br = cylinder_remanence(diameter, length, nm)
        return cylinder_field_and_gradient(
            pts, diameter, length, br, p[PARAM_SLICES["mag_pos"]], mom / nm, backend
        )

    return exact


def needs_wrapper(model: SymbolicModel) -> bool:
    """Whether ``model`` needs :class:`RungSolver` (extra parameters or a planar embedding)."""
    return model.meta.get("augment") is not None or "to_spatial" in model.meta


class SpatialKKT:
    """Hessian of the Lagrangian, constraint Jacobian and g of a 3-D model, for stability tests
    and error estimates of solutions found some other way (the model's shared
    :func:`~magchain.solve.forward.model_functions`, not a graph of its own)."""

    def __init__(self, model: SymbolicModel) -> None:
        self.model = model
        self._call = DenseCall(model_functions(model)["kkt"])

    def __call__(
        self, x: NDArray[np.float64], p: NDArray[np.float64], lam: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], ...]:
        """(hess (nx, nx), jac (ng, nx), g (ng,)) in the model's scaled units."""
        return self._call(x, p, _ONE, lam)

    def stability(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam: NDArray[np.float64],
        certify: bool = False,
    ) -> StabilityVerdict:
        """The reduced-Hessian test (modulo the axial symmetry when the loads have it;
        ``certify``: only the verdict is needed)."""
        hess, jac, g = self(x, p, lam)
        act = active_set(g, self.model.lbg, np.asarray(lam, float), self.model.n_eq)
        return reduced_hessian(hess, jac[act], axial_generator(self.model, x, p), act, certify)


class RungSolver:
    """A method solving a rung that needs sampled fields or the planar embedding (module doc).

    Parameters
    ----------
    robot : BallChain
    inner : Method
        A method built on the rung's own model (``build_model(robot, rung)``).
    magnet : (diameter, length) or None
        The external magnet's size in m.
    spatial_for : callable or None
        ``spatial_for(rung) -> Method`` for the 3-D rung that takes over when a planar
        equilibrium is unstable out of plane (default: :func:`rung_solver` with the same
        method).
    resample_tol : float
        What may be left of the exact field's iteration, m (default :data:`RESAMPLE_TOL`).

    Attributes
    ----------
    model : SymbolicModel
        The 3-D model results are expressed in (the rung itself unless it is planar).
    reduced : SymbolicModel
        The rung's own model, solved by ``inner``.
    """

    def __init__(
        self,
        robot: Any,
        inner: Method,
        magnet: MagnetShape = None,
        spatial_for: Callable[[str], Method] | None = None,
        resample_tol: float = RESAMPLE_TOL,
    ) -> None:
        t0 = time.perf_counter()
        self.robot = robot
        self.inner = inner
        self.reduced = inner.model
        self.spec: ChainRung = self.reduced.meta["rung"]
        self.magnet = magnet
        self.resample_tol = resample_tol
        self.exact = exact_sampler(magnet)
        self.name = inner.name
        self.planar = self.spec.planar
        if self.planar:
            self.model = build_model(robot, self.spec.spatial().name)
            self.kkt3: SpatialKKT | None = SpatialKKT(self.model)
        else:
            self.model = self.reduced
            self.kkt3 = None
        self._spatial_for = spatial_for or (
            lambda rung: rung_solver(robot, rung, inner.name, magnet, resample_tol=resample_tol)
        )
        self._kappas: list[float] = []
        self._solved: tuple[NDArray[np.float64], ...] | None = None
        self.build_time_s = getattr(inner, "build_time_s", 0.0) + time.perf_counter() - t0

    # -- parameters ------------------------------------------------------------------------
    def params(
        self, model: SymbolicModel, p: NDArray[np.float64], x3: NDArray[np.float64] | None
    ) -> NDArray[np.float64]:
        """The parameter vector of ``model`` for the 18 shared ``p``, sampled at the shape of
        the 3-D variables ``x3`` (None: straight)."""
        augment = model.meta.get("augment")
        p18 = np.asarray(p, dtype=float)[:N_PARAMS]
        return p18 if augment is None else augment(p18, x3, self.exact)

    def positions(self, x3: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sphere centres (n, 3) in m at the 3-D point ``x3`` (no field sampled)."""
        return chain_state(self.robot, x3, np.asarray(p, float)).positions

    # -- the Method protocol ---------------------------------------------------------------
    def initial(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """The straight start point (3-D layout)."""
        return self.model.initial(np.asarray(p, dtype=float))

    def evaluate(self, x: NDArray[np.float64], p: NDArray[np.float64]) -> dict[str, Any]:
        """Positions (m), dipoles, tip (m) and energy terms (J) at the 3-D point ``x``."""
        pm = self.params(self.reduced, p, x)
        xr = self.reduced.meta["to_reduced"](x, pm) if self.planar else x
        return self.inner.evaluate(xr, pm)

    def stability(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam_g: NDArray[np.float64],
        certify: bool = False,
    ) -> StabilityVerdict:
        """The 3-D reduced-Hessian test at the 3-D point ``x`` with 3-D multipliers ``lam_g``."""
        pm3 = self.params(self.model, p, x)
        if self.kkt3 is not None:
            return self.kkt3.stability(x, pm3, lam_g, certify)
        return self.inner.stability(x, pm3, lam_g, certify)

    def predict(
        self,
        x: NDArray[np.float64],
        lam_g: NDArray[np.float64],
        p_from: NDArray[np.float64],
        p_to: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The inner method's tangent prediction (``ForwardSolver.predict``) with the field
        sampled at the shape ``x`` for both loads; None for a planar rung (its variables are
        not the 3-D ones) or an inner method without one."""
        inner = getattr(self.inner, "predict", None)
        if self.planar or inner is None:
            return None
        x = np.asarray(x, dtype=float)
        p18 = np.asarray(p_from, float)[:N_PARAMS]
        pa = self.solved_params(p18, x)
        if pa is None:
            pa = self.params(self.reduced, p18, x)
        pb = self.params(self.reduced, np.asarray(p_to, float)[:N_PARAMS], x)
        return inner(x, lam_g, pa, pb)

    def solved_params(
        self, p: NDArray[np.float64], x: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """The inner model's parameters the last :meth:`solve` found the equilibrium ``x`` with
        at the shared ``p`` (its field sampled at the shape before its last inner solve, which
        ``x`` is a KKT point of), when that solve ended at ``x`` for ``p``; else None. A
        continuation leg's tangent prediction from that equilibrium starts from them instead of
        sampling the field at ``x`` once more (the two differ by what the resampling left,
        :data:`RESAMPLE_TOL`)."""
        last = self._solved
        if last is None or not (same_bits(last[0], p) and same_bits(last[1], x)):
            return None
        return last[2]

    def solve(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64] | None = None,
        lam_g0: NDArray[np.float64] | None = None,
        *,
        warm: bool = True,
        stability: bool = True,
        escape: bool = True,
        certify: bool = False,
        fallback: bool = True,
    ) -> Equilibrium:
        """Equilibrium for the 18 shared parameters ``p`` from the 3-D point ``x0`` (None:
        straight) with 3-D multipliers ``lam_g0``; the result's ``x``/``lam_g`` are 3-D
        (``certify``, ``fallback``: :meth:`magchain.solve.forward.ForwardSolver.solve`)."""
        t0 = time.perf_counter()
        if x0 is None:  # a new sequence: what earlier ones contracted by is not its business
            self._kappas = []
        p18 = np.asarray(p, dtype=float)[:N_PARAMS]
        xs = self.initial(p18) if x0 is None else np.asarray(x0, dtype=float)
        pm = self.params(self.reduced, p18, xs)
        xr, lam = x0, lam_g0
        if self.planar and x0 is not None:
            xr = self.reduced.meta["to_reduced"](np.asarray(x0, float), pm)
        inner_test = not self.planar
        # without a magnet the sampled correction is zero: nothing to iterate
        resample = self.spec.field == "exact" and self.magnet is not None
        shape = self.positions(xs, p18) if resample else None
        samplings, converged, last_move = 1, not resample, np.inf
        while True:
            eq = self.inner.solve(
                pm,
                xr,
                lam,
                warm=warm,
                stability=stability and inner_test,
                escape=escape,
                certify=certify,
                fallback=fallback,
            )
            if not resample or not eq.success:
                break
            if not stability:  # an inner continuation leg: the final leg iterates to the end
                converged = False
                break
            moved = float(np.max(np.linalg.norm(eq.positions - shape, axis=1)))
            # the iteration contracts by kappa per sampling: what is left is kappa/(1-kappa) moves
            if np.isfinite(last_move) and last_move > 0.0:
                kappa = moved / last_move
                self._kappas = [*self._kappas[-7:], kappa]
            elif self._kappas:  # first solve of this call: the recent contraction, with margin
                kappa = KAPPA_SAFETY * max(self._kappas)
            else:
                kappa = np.inf
            left = moved * kappa / (1.0 - kappa) if kappa < 0.5 else moved
            if left <= self.resample_tol:
                converged = True
                break
            if samplings >= MAX_RESAMPLES:
                break
            last_move = moved
            shape = eq.positions
            xs = self.reduced.meta["to_spatial"](eq.x, pm) if self.planar else eq.x
            pm = self.params(self.reduced, p18, xs)
            xr, lam, warm, samplings = eq.x, eq.lam_g, True, samplings + 1
        extra = dict(eq.extra)
        if resample:
            extra.update({"samplings": samplings, "resample_converged": converged})
        solved = eq.success and not self.planar  # (a planar x is not the 3-D one predict gets)
        self._solved = (p18.copy(), np.array(eq.x, dtype=float), pm) if solved else None
        if not self.planar:
            return replace(eq, solve_time_s=time.perf_counter() - t0, extra=extra)

        # planar: embed, recover the equality multipliers, judge stability in 3-D
        x3 = self.reduced.meta["to_spatial"](eq.x, pm)
        # the 3-D model's parameters: the same samples without the plane (p[18:21])
        pm3 = np.concatenate([p18, pm[N_PARAMS + 3 :]])
        lam3 = eq.lam_g
        ok = stability and eq.success
        verdict = self.kkt3.stability(x3, pm3, lam3, certify) if ok else None
        if verdict is not None and not verdict.stable and escape:
            spatial = self._spatial_solver()
            out = spatial.solve(p18, x3, lam3, warm=False, stability=True, escape=True)
            if out.success and out.stable:
                extra["out_of_plane"] = True
                return replace(
                    out,
                    escaped_saddle=True,
                    solve_time_s=time.perf_counter() - t0,
                    extra={**dict(out.extra), **extra},
                )
        return replace(
            eq,
            x=x3,
            lam_g=lam3,
            stable=bool(verdict.stable) if verdict is not None else False,
            min_eigenvalue=verdict.min_eigenvalue if verdict is not None else float("nan"),
            solve_time_s=time.perf_counter() - t0,
            extra=extra,
        )

    def _spatial_solver(self) -> Method:
        return self._spatial_for(self.spec.spatial().name)


_RUNG_SOLVERS: BuildCache[Any] = BuildCache()


def rung_solver(
    robot: Any,
    rung: str = "full",
    method: str = DEFAULT_METHOD,
    magnet: MagnetShape = None,
    options: SolverOptions | None = None,
    resample_tol: float = RESAMPLE_TOL,
) -> Any:
    """A solver (a :class:`~magchain.solve.methods.Method`) of ``robot`` at ``rung`` with
    ``method``, taking the 18 shared parameters; built on first use and cached.

    The method itself comes from :func:`magchain.scenes.solvers.solver_for` (shared cache).
    Rungs that need no wrapper get it as is (their ``x`` is the 3-D layout); the others a
    :class:`RungSolver` around it. ``magnet`` is the magnet's (diameter, length) in m.
    """

    design = design_of(robot)
    shape = magnet if design.uses_magnet_shape(rung) else None

    def build() -> Any:
        inner = solver_for(robot, rung, options, method)
        if design.rung_ladder and needs_wrapper(inner.model):
            return RungSolver(
                robot,
                inner,
                shape,
                lambda name: rung_solver(robot, name, method, shape, options, resample_tol),
                resample_tol,
            )
        return inner

    return _RUNG_SOLVERS.get((robot, rung, method, shape, options, resample_tol), build)
