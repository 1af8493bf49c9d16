"""Parameter estimation: bounded nonlinear least squares on the shape errors, with derivatives of
every step's equilibrium from the implicit function theorem.

The problem
-----------
For parameters θ (:class:`magchain.fitting.parameters.ParameterMap`) every step i of the scene has
an equilibrium with sphere centres c_ik(θ). Its residuals are the vectors from the nearest point of
the measured centreline to each centre but the base, e_ik = c_ik − q(c_ik) (q the nearest point
of the polyline), so that Σ|e_ik|² is the sum of the squared errors of the paper's metric. The
derivative de_ik/dθ = P_ik dc_ik/dθ, with P = I − t tᵀ inside a segment of tangent t (the nearest
point slides along it) and P = I at a vertex. When every measured point lies in one plane (a
camera's image) the centres are first projected onto it: the camera does not see depth, and the
error is the distance in the image. dc/dθ comes from one KKT factorization per step
(:class:`magchain.solve.sensitivity.KKTSensitivity`) and the chain rule through p_i(θ). No
equilibrium is differentiated by re-solving it.

``scipy.optimize.least_squares`` (trust-region reflective, bounds as given) minimizes the sum,
with θ scaled to half its bound range and the residuals to :data:`RESIDUAL_SCALE`.

The branch
----------
Equilibria are not unique. The first evaluation solves the scene as ``magchain solve`` does (each
step from the previous shape, or from the straight robot where a step says ``start =
"straight"``): those shapes define the branch of each step. Every later evaluation reaches each
step's equilibrium by continuation in θ from the best evaluation so far (the lowest sum of
squares), so the shapes move continuously with the parameters; a trial point where a step fails,
is unstable or snaps off its branch is rejected (its residuals are infinite, and the trust
region shrinks).

Uncertainty and identifiability
-------------------------------
At the estimate θ̂ with Jacobian J (m per unit of θ), the covariance is s² (JᵀJ)⁻¹, s² the residual
variance Σ|e|² / (ν N − P): N spheres, P estimated components and ν the noisy components per
sphere, 2 (normal to the centreline in space) or 1 when every measured point lies in one plane
(a camera's image plane: the out-of-plane residual carries no measurement noise). The reported
``std`` is the square root of its diagonal.

When the data cannot tell parameters apart, that covariance is noise, not a result. With the
columns of J scaled to unit length, a pair whose estimates correlate beyond
:data:`CORRELATION_LIMIT` in magnitude, or a group spanning a direction along which the scaled J
is singular beyond :data:`CONDITION_LIMIT`, is *confounded*: the fit's status says so, the
parameters involved are listed with their correlation, and their values and standard deviations
are not reported.
"""

from __future__ import annotations

import itertools
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..models.factory import build_model
from ..results import Equilibrium
from ..scene import FitSettings, ParameterBounds, Scene
from ..scene_io import parse_fit
from ..solve.continuation import continue_to, solve_path
from ..solve.forward import SolverOptions
from ..solve.methods import DEFAULT_METHOD, make_method
from ..solve.sensitivity import KKTSensitivity
from .measured import read_measured
from .metric import closest_points, summary
from .parameters import ParameterMap, factored_model
from .result import Confounded, FitResult, ParameterEstimate, StepFit

__all__ = [
    "CONDITION_LIMIT",
    "CORRELATION_LIMIT",
    "RESIDUAL_SCALE",
    "FitProblem",
    "Sweep",
    "fit",
    "fit_rung",
    "identifiability",
    "image_plane",
]

RESIDUAL_SCALE = 1e-4
"""m: the residuals the optimizer sees are in units of 0.1 mm (numbers near one)."""
CORRELATION_LIMIT = 0.999
"""|correlation| of two estimates above which they are reported as confounded."""
CONDITION_LIMIT = 1e4
"""Condition number of the column-scaled Jacobian above which its weakest direction is
reported as a confounded group (a pairwise correlation need not show a three-way one)."""
PLANAR_DATA_TOL = 1e-9
"""Relative thickness (smallest/largest spread) below which the measured points lie in a plane."""


def fit_rung(scene: Scene) -> str:
    """The model rung a fit uses: the scene's ``[model] fidelity``, or ``full`` (all pairs, the
    paper's dipole model of the magnet) for ``auto``, whose choice may change with the
    parameters."""
    return "full" if scene.model.fidelity == "auto" else scene.model.fidelity


@dataclass(frozen=True)
class Sweep:
    """Every step solved at one θ.

    Attributes
    ----------
    theta : ndarray, shape (P,)
    params : list of ndarray, shape (22,)
        p_i(θ) of each step.
    dparams : list of ndarray, shape (22, P)
        dp_i/dθ.
    steps : list of Equilibrium
    ok : bool
        Every step converged to a stable shape on its branch.
    residual : ndarray, shape (3 N,)
        e_ik stacked, m (NaN where not ok).
    errors : list of ndarray, shape (n − 1,)
        Per step, |e_ik|: the paper's metric, m.
    """

    theta: NDArray[np.float64]
    params: list[NDArray[np.float64]]
    dparams: list[NDArray[np.float64]]
    steps: list[Equilibrium]
    ok: bool
    residual: NDArray[np.float64]
    errors: list[NDArray[np.float64]]

    @property
    def cost(self) -> float:
        """Σ|e|² in m² (inf when not ok)."""
        return float(self.residual @ self.residual) if self.ok else np.inf


def image_plane(
    measured: Sequence[NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """(point, unit normal) of the plane every measured point lies in (a camera's image), or
    None for data in space."""
    pts = np.concatenate(measured)
    centre = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - centre)
    if sv[0] > 0.0 and sv[-1] <= PLANAR_DATA_TOL * sv[0]:
        return centre, vt[-1]
    return None


class FitProblem:
    """The least-squares problem of a scene against measured centrelines.

    Parameters
    ----------
    scene : Scene
    measured : sequence of ndarray, shape (k_i, 3)
        One centreline per step, m.
    bounds : mapping of str to ParameterBounds
        What to estimate.
    method : str
        Forward solver method (:data:`magchain.solve.methods.METHODS`).
    options : SolverOptions or None
    """

    def __init__(
        self,
        scene: Scene,
        measured: Sequence[NDArray[np.float64]],
        bounds: Mapping[str, ParameterBounds],
        method: str = DEFAULT_METHOD,
        options: SolverOptions | None = None,
    ) -> None:
        if len(measured) != len(scene.steps):
            raise InputError(
                "measured", f"{len(measured)} centrelines for {len(scene.steps)} steps"
            )
        self.scene = scene
        self.measured = [np.asarray(m, dtype=float) for m in measured]
        self.map = ParameterMap(scene, bounds)
        self.rung = fit_rung(scene)
        self.model = factored_model(build_model(scene.robot, self.rung))
        self.solver = make_method(method, self.model, options)
        self.sensitivity = KKTSensitivity(self.model)
        self.plane = image_plane(self.measured)
        n = np.zeros(3) if self.plane is None else self.plane[1]
        self._flatten = np.eye(3) - np.outer(n, n)  # onto the image plane (identity in space)
        self.anchor: Sweep | None = None
        self.first: Sweep | None = None
        self.evaluations = 0
        self.forward_solves = 0
        self._cache: dict[bytes, Sweep] = {}

    # -- evaluations ----------------------------------------------------------------------
    def _residual(
        self, steps: Sequence[Equilibrium]
    ) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
        res, errs = [], []
        for eq, line in zip(steps, self.measured, strict=True):
            seen = self._seen(eq.positions[1:])
            near = closest_points(seen, line)
            res.append((seen - near.points).ravel())
            errs.append(near.distance)
        return np.concatenate(res), errs

    def _seen(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sphere centres as the data see them: projected onto the image plane of planar data
        (a camera does not see depth), else as they are."""
        if self.plane is None:
            return positions
        return positions - np.outer((positions - self.plane[0]) @ self.plane[1], self.plane[1])

    def sweep(self, theta: ArrayLike) -> Sweep:
        """Every step's equilibrium at ``theta`` (module doc: the first from the scene's path,
        later ones by continuation from the best so far); cached by value."""
        theta = np.asarray(theta, dtype=float)
        key = theta.tobytes()
        if key in self._cache:
            return self._cache[key]
        pd = self.map.step_params(theta)
        ps = [p for p, _ in pd]
        if self.anchor is None:
            steps = solve_path(self.solver, ps, restart=self.scene.restarts)
            ok = all(s.success and s.stable for s in steps)
        else:
            a = self.anchor
            steps = [
                continue_to(self.solver, a.params[i], a.steps[i], ps[i]) for i in range(len(ps))
            ]
            ok = all(s.success and s.stable and not s.snap for s in steps)
        self.evaluations += 1
        self.forward_solves += sum(max(int(s.substeps), 1) for s in steps)
        res, errs = self._residual(steps)
        if not ok:
            res = np.full_like(res, np.nan)
        sw = Sweep(theta, ps, [d for _, d in pd], steps, ok, res, errs)
        self._cache = {key: sw}  # least_squares asks for the Jacobian at the point just seen
        if self.first is None:
            self.first = sw
        if ok and (self.anchor is None or sw.cost < self.anchor.cost):
            self.anchor = sw
        return sw

    def jacobian(self, sw: Sweep) -> NDArray[np.float64]:
        """d(residual)/dθ at a sweep, shape (3 N, P), m per unit of each parameter."""
        rows = []
        for eq, p, dp, line in zip(sw.steps, sw.params, sw.dparams, self.measured, strict=True):
            sens = self.sensitivity.evaluate(eq.x, p, eq.lam_g)
            dpos = np.einsum("ij,kjq->kiq", self._flatten, sens.dpositions_dp[1:] @ dp)
            proj = closest_points(self._seen(eq.positions[1:]), line).projector()
            rows.append(np.einsum("kij,kjq->kiq", proj, dpos).reshape(-1, dp.shape[1]))
        return np.vstack(rows)


# -- identifiability ---------------------------------------------------------------------------
def identifiability(
    jac: NDArray[np.float64], names: Sequence[str]
) -> tuple[float, NDArray[np.float64], list[Confounded]]:
    """Condition number of the column-scaled Jacobian, the correlation matrix of the estimates
    and the confounded pairs or groups (module doc).

    Parameters
    ----------
    jac : ndarray, shape (m, P)
        Residual Jacobian, any units per column.
    names : sequence of str
        The P component names.
    """
    p = jac.shape[1]
    norms = np.linalg.norm(jac, axis=0)
    biggest = float(np.max(norms)) if p else 0.0
    seen = norms > 1e-12 * max(biggest, np.finfo(float).tiny)
    found: list[Confounded] = [
        Confounded((names[j],), None) for j in range(p) if not seen[j]
    ]  # the data do not move with it at all
    corr = np.full((p, p), np.nan)
    idx = np.flatnonzero(seen)
    if idx.size == 0:
        return np.inf, corr, found
    jn = jac[:, idx] / norms[idx]
    sv = np.linalg.svd(jn, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
    cov = np.linalg.pinv(jn.T @ jn, rcond=1e-13, hermitian=True)
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    sub = np.clip(cov / np.outer(sd, sd), -1.0, 1.0)
    corr[np.ix_(idx, idx)] = sub
    for a, b in itertools.combinations(range(idx.size), 2):
        if abs(sub[a, b]) > CORRELATION_LIMIT:
            found.append(Confounded((names[idx[a]], names[idx[b]]), float(sub[a, b])))
    if cond > CONDITION_LIMIT:
        _, _, vt = np.linalg.svd(jn)
        weak = vt[-1]
        group = tuple(names[idx[j]] for j in np.flatnonzero(np.abs(weak) > 0.2))
        covered = {n for c in found for n in c.parameters}
        if not set(group) <= covered:
            found.append(Confounded(group, None))
    if p:
        corr[np.diag_indices(p)] = np.where(seen, 1.0, np.nan)
    return cond, corr, found


# -- the estimate --------------------------------------------------------------------------------
def _step_fits(problem: FitProblem, first: Sweep, last: Sweep) -> tuple[StepFit, ...]:
    out = []
    for i, env in enumerate(problem.scene.steps):
        out.append(
            StepFit(
                label=env.label,
                measured=problem.measured[i],
                before=first.steps[i],
                after=last.steps[i],
                errors_before=first.errors[i],
                errors_after=last.errors[i],
            )
        )
    return tuple(out)


def estimate(
    problem: FitProblem,
    max_evaluations: int = 40,
    progress: Callable[[int, float], None] | None = None,
) -> FitResult:
    """Run the least squares of ``problem`` from the scene's values; the :class:`FitResult`.

    Parameters
    ----------
    problem : FitProblem
    max_evaluations : int
        Residual evaluations (sweeps over every step) before giving up (status
        ``not_converged``).
    progress : callable or None
        ``progress(evaluation, mean_error_m)`` after every evaluation.
    """
    t0 = time.perf_counter()
    pm = problem.map
    scale = (pm.upper - pm.lower) / 2.0
    first = problem.sweep(pm.start)
    if progress is not None:
        progress(problem.evaluations, summary(first.errors).mean if first.ok else np.nan)
    if not first.ok:
        return _result(problem, "failed", first, first, None, 0, t0)
    if pm.size == 0:
        return _result(problem, "converged", first, first, None, 0, t0)

    def theta(z: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.clip(pm.start + scale * z, pm.lower, pm.upper)

    def fun(z: NDArray[np.float64]) -> NDArray[np.float64]:
        sw = problem.sweep(theta(z))
        if progress is not None:
            progress(problem.evaluations, summary(sw.errors).mean if sw.ok else np.nan)
        return sw.residual / RESIDUAL_SCALE if sw.ok else np.full(sw.residual.shape, np.inf)

    def jac(z: NDArray[np.float64]) -> NDArray[np.float64]:
        return problem.jacobian(problem.sweep(theta(z))) * (scale / RESIDUAL_SCALE)

    lo, hi = (pm.lower - pm.start) / scale, (pm.upper - pm.start) / scale
    ls = scipy.optimize.least_squares(
        fun,
        np.zeros(pm.size),
        jac=jac,
        bounds=(lo, hi),
        method="trf",
        xtol=1e-10,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=max_evaluations,
    )
    last = problem.sweep(theta(ls.x))
    if not last.ok and problem.anchor is not None:
        last = problem.anchor
    status = "converged" if ls.status > 0 and last.ok else "not_converged"
    return _result(problem, status, first, last, ls, int(ls.njev or 0), t0)


def _result(
    problem: FitProblem,
    status: str,
    first: Sweep,
    last: Sweep,
    ls: Any,
    iterations: int,
    t0: float,
) -> FitResult:
    pm = problem.map
    names = pm.names
    values = pm.values(last.theta)
    std = np.full(pm.size, np.nan)
    cond, corr, confounded = np.nan, np.full((pm.size, pm.size), np.nan), []
    dof_per_sphere = 2 if problem.plane is None else 1
    n_spheres = sum(e.size for e in last.errors)
    dof = dof_per_sphere * n_spheres - pm.size
    s2 = float(last.residual @ last.residual) / dof if last.ok and dof > 0 else np.nan
    if last.ok and pm.size:
        jac = problem.jacobian(last)
        cond, corr, confounded = identifiability(jac, names)
        if not confounded and np.isfinite(s2):
            cov = s2 * np.linalg.inv(jac.T @ jac)
            std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if confounded and status == "converged":
        status = "confounded"
    hidden = {n for c in confounded for n in c.parameters}
    stds = pm.expand(std)
    estimates = []
    for prm in pm.parameters:
        comp = prm.component_names()
        held = ~prm.free
        val = values[prm.name].copy()
        sd = stds[prm.name].copy()
        sd[held] = 0.0
        for j, c in enumerate(comp):
            if c in hidden:
                val[j], sd[j] = np.nan, np.nan
        estimates.append(
            ParameterEstimate(prm.name, val, sd, prm.start, prm.lower, prm.upper, prm.unit)
        )
    return FitResult(
        scene=problem.scene.name,
        status=status,
        parameters=tuple(estimates),
        before=summary(first.errors),
        after=summary(last.errors),
        steps=_step_fits(problem, first, last),
        iterations=iterations,
        evaluations=problem.evaluations,
        forward_solves=problem.forward_solves,
        solve_time_s=time.perf_counter() - t0,
        model=problem.rung,
        confounded=tuple(confounded),
        correlation=corr,
        names=tuple(names),
        condition_number=float(cond),
        residual_std=float(np.sqrt(s2)) if np.isfinite(s2) else np.nan,
        degrees_of_freedom=int(dof),
    )


def fit(
    scene: Scene,
    measured: str | Path | Sequence[ArrayLike] | None = None,
    parameters: Mapping[str, Any] | None = None,
    *,
    method: str = DEFAULT_METHOD,
    options: SolverOptions | None = None,
    max_evaluations: int = 40,
    progress: bool = False,
) -> FitResult:
    """Compare ``scene``'s shapes with measured ones and estimate its unknown values.

    Parameters
    ----------
    scene : Scene
        With a ``[fit]`` table (:class:`magchain.scene.FitSettings`) or not.
    measured : path, sequence of arrays (k_i, 3) in m, or None
        The measured centreline of every step: a CSV file ``step,x,y,z``
        (:mod:`magchain.fitting.measured`) or the arrays; None: the scene's ``[fit] measured``.
    parameters : mapping or None
        ``{key: {"lower": ..., "upper": ...}}`` or ``{key: ParameterBounds}``; None: the
        scene's ``[fit.parameters]`` (none: only the comparison).
    method, options
        Forward solver method and options.
    max_evaluations : int
        Sweeps over the steps before the least squares gives up.
    progress : bool
        Show a progress bar on standard error.

    Returns
    -------
    FitResult
        ``status`` ``converged``, ``confounded``, ``not_converged`` or ``failed``.
    """
    settings: FitSettings = scene.fit or FitSettings()
    if measured is None:
        if settings.measured is None:
            raise InputError("fit.measured", "missing (give it in [fit] or as an argument)")
        measured = settings.measured
    if isinstance(measured, str | Path):
        lines = read_measured(measured, len(scene.steps))
    else:
        lines = tuple(np.asarray(m, dtype=float).reshape(-1, 3) for m in measured)
    bounds: Mapping[str, ParameterBounds]
    if parameters is None:
        bounds = settings.parameters or {}
    else:
        bounds = (
            parse_fit({"parameters": {k: _plain(v) for k, v in parameters.items()}}).parameters
            or {}
        )
    try:
        problem = FitProblem(scene, lines, bounds, method, options)
    except InputError as err:
        raise err.within("fit") from None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_evaluations + 1, file=sys.stderr, desc="fit", unit="sweep")

    def report(n: int, mean: float) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"mean error {1e3 * mean:.4f} mm")

    try:
        return estimate(problem, max_evaluations, report)
    finally:
        if bar is not None:
            bar.close()


def _plain(v: Any) -> Any:
    if isinstance(v, ParameterBounds):
        lo = v.lower[0] if len(v.lower) == 1 else list(v.lower)
        hi = v.upper[0] if len(v.upper) == 1 else list(v.upper)
        return {"lower": lo, "upper": hi}
    return v
