"""What every symbolic robot model provides to the solvers, and the shared parameter vector.

A model is built once per robot structure (number of spheres or segments, sizes, stiffness, the
model rung); everything that changes from one solve to the next is in the parameter vector ``p``:

=========  =====  ======================================================
slice      unit   meaning
=========  =====  ======================================================
base_pos   m      centre of the clamped first sphere (first rod node)
base_dir   --     unit direction of the robot at its base
field      T      uniform flux density
mag_pos    m      centre of the external magnet (point dipole)
mag_mom    A m²   moment vector of the external magnet (zero: no magnet)
gravity    m/s²   gravitational acceleration
=========  =====  ======================================================

Decision variables are scaled (positions in units of a model length, energies in units of a model
energy) so that IPOPT sees numbers near one; models convert back to SI in ``positions`` and in
:attr:`SymbolicModel.energy_scale`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..scene import Base, Environment

__all__ = ["FAR_AWAY", "N_PARAMS", "PARAM_SLICES", "SymbolicModel", "pack_params"]

PARAM_SLICES: dict[str, slice] = {
    "base_pos": slice(0, 3),
    "base_dir": slice(3, 6),
    "field": slice(6, 9),
    "mag_pos": slice(9, 12),
    "mag_mom": slice(12, 15),
    "gravity": slice(15, 18),
}
N_PARAMS = 18
FAR_AWAY = 1.0e3
"""Distance in m at which an absent magnet is parked (its moment is zero, so it adds nothing)."""


def pack_params(base: Base, env: Environment) -> NDArray[np.float64]:
    """The parameter vector (shape (18,), see module doc) for a base pose and an environment."""
    p = np.zeros(N_PARAMS)
    p[PARAM_SLICES["base_pos"]] = base.position
    p[PARAM_SLICES["base_dir"]] = base.direction
    p[PARAM_SLICES["field"]] = env.field_vector
    if env.magnet is None:
        p[PARAM_SLICES["mag_pos"]] = np.asarray(base.position) - FAR_AWAY * np.asarray(
            base.direction
        )
    else:
        p[PARAM_SLICES["mag_pos"]] = env.magnet.position
        p[PARAM_SLICES["mag_mom"]] = env.magnet.moment_vector
    p[PARAM_SLICES["gravity"]] = env.gravity_vector
    return p


def split_params(p: ca.SX) -> dict[str, ca.SX]:
    """The named pieces of a symbolic parameter vector."""
    return {k: p[s] for k, s in PARAM_SLICES.items()}


@dataclass(frozen=True)
class SymbolicModel:
    """A robot's statics as a CasADi graph: min Σ terms(x, p) s.t. lbg <= g(x, p) <= ubg.

    Attributes
    ----------
    name : str
        The design (``"ball_chain"``, ...).
    rung : str
        The model rung (``"full"``, ``"k2"``, ...), for results and benchmarks.
    x, p : casadi.SX
        Decision variables (scaled) and the parameter vector (module doc).
    terms : dict of str to casadi.SX
        Energy terms in units of ``energy_scale``; keys ``chain``, ``external``, ``skin``,
        ``gravity`` (every key present; zero where a design has no such term).
    g, lbg, ubg : casadi.SX, ndarray, ndarray
        Constraints; the first ``n_eq`` are equalities.
    positions, dipoles : casadi.SX, shape (n, 3)
        Sphere centres (or rod nodes) in m and unit dipole (segment) directions, as functions
        of ``x`` and ``p``.
    tip : casadi.SX, shape (3,)
        The tip point in m (the distal pole of the last sphere; the rod's free end).
    energy_scale, length_scale : float
        J and m per unit of the scaled problem.
    initial : callable
        ``initial(p) -> x0``, the straight robot along the base direction (numbers).
    meta : dict
        Design- and rung-specific extras (see each builder).
    lagrangian_hessian : callable or None
        ``lagrangian_hessian(σ, λ, factors, symbols, compiler) -> H``, the Hessian (nx, nx) in
        ``x`` of σ·objective + λᵀg₀ for σ (scalar) and λ (shape (``hessian_rows``,)), g₀ the
        first ``hessian_rows`` rows of ``g``, assembled from the model's local terms
        (:mod:`magchain.models.assembly`): O(terms) to build where differentiating the summed
        expression costs O(terms · nx). ``factors`` (None or a mapping from term names to SX
        scalars) multiplies the terms named; with ``symbols`` None, H is an SX expression,
        otherwise (Function, compiled) with a Function of those symbols whose graph calls the
        kernels (:func:`~magchain.models.assembly.lagrangian_hessian_function`; ``compiler``
        None or (compile, size) as there). None: differentiate the expression. Use
        :meth:`hessian` or :meth:`hessian_function`, which add the rows an augmentation appended
        to ``g``. A model derived with other ``terms`` must set it to None, or, when its terms
        are the model's scaled, say so in ``hessian_factors``.
    lagrangian_gradient : callable or None
        ``lagrangian_gradient(λ, factors, symbols, compiler) -> Function or None``, the gradient
        in ``x`` of objective + λᵀg₀ (λ and g₀ as for ``lagrangian_hessian``) as a Function of
        ``symbols`` whose graph calls the model's kernel gradients compiled by ``compiler``
        (:func:`~magchain.models.assembly.lagrangian_gradient_function`); None where they are
        not compiled. None: differentiate the expression. Use :meth:`gradient_function`.
    kernel_jacobian : callable or None
        ``kernel_jacobian() -> J``, ∂g₀/∂x of the first ``hessian_rows`` rows of ``g``
        assembled from the constraint kernels (:func:`~magchain.models.assembly.
        constraint_jacobian`: the entries of differentiating g₀, bit for bit), or None (also
        where it returns None): differentiate. Use :meth:`jacobian`.
    hessian_rows : int
        The rows of ``g`` that ``lagrangian_hessian`` (and ``kernel_jacobian``) covers.
    hessian_factors : mapping or None
        Term name -> SX factor the terms of ``lagrangian_hessian`` are multiplied by (a model
        whose terms are scaled by parameters, :func:`magchain.fitting.parameters.factored_model`).
    """

    name: str
    rung: str
    x: ca.SX
    p: ca.SX
    terms: dict[str, ca.SX]
    g: ca.SX
    lbg: NDArray[np.float64]
    ubg: NDArray[np.float64]
    n_eq: int
    positions: ca.SX
    dipoles: ca.SX
    tip: ca.SX
    energy_scale: float
    length_scale: float
    initial: Callable[[NDArray[np.float64]], NDArray[np.float64]]
    meta: dict[str, object] = field(default_factory=dict)
    lagrangian_hessian: Callable[..., Any] | None = None
    lagrangian_gradient: Callable[..., Any] | None = None
    kernel_jacobian: Callable[[], ca.SX | None] | None = None
    hessian_rows: int = 0
    hessian_factors: Mapping[str, ca.SX] | None = None

    @property
    def objective(self) -> ca.SX:
        """Total scaled energy, the one place the terms are summed."""
        return sum(self.terms.values(), ca.SX(0))

    def jacobian(self) -> ca.SX:
        """∂g/∂x (ng, nx), sparse: :attr:`kernel_jacobian` for the rows it covers where the
        model has one, the rest differentiated."""
        n = self.hessian_rows
        top = None if self.kernel_jacobian is None else self.kernel_jacobian()
        if top is None:
            return ca.jacobian(self.g, self.x)
        if self.g.numel() > n:
            return ca.vertcat(top, ca.jacobian(self.g[n:], self.x))
        return top

    def hessian(self, sigma: ca.SX, lam: ca.SX) -> ca.SX:
        """The Hessian (nx, nx) in ``x`` of σ·objective + λᵀg for symbols σ and λ (ng,):
        :attr:`lagrangian_hessian` for the rows it covers, the rest differentiated."""
        n = self.hessian_rows
        if self.lagrangian_hessian is None:
            return ca.hessian(sigma * self.objective + ca.dot(lam, self.g), self.x)[0]
        hess = self.lagrangian_hessian(sigma, lam[:n], self.hessian_factors, None, None)
        if self.g.numel() > n:
            hess = hess + ca.hessian(ca.dot(lam[n:], self.g[n:]), self.x)[0]
        return hess

    def hessian_function(
        self,
        sigma: ca.SX,
        lam: ca.SX,
        compile_kernels: Callable[[list[ca.Function], int], list[ca.Function] | None] | None = None,
        size: int = 0,
    ) -> tuple[ca.Function, bool]:
        """:meth:`hessian` as a Function of (x, p, σ, λ) (symbols σ, λ (ng,)) whose graph calls
        the model's kernels instead of inlining them, and whether it calls them compiled:
        ``compile_kernels(kernel Hessians, size)`` returns them compiled, or None to keep them
        graphs (``size``: the instructions of the model's other functions). Raises ValueError
        for a model without kernels."""
        if self.lagrangian_hessian is None:
            raise ValueError(f"model {self.name!r} has no kernels")
        n = self.hessian_rows
        symbols = (self.x, self.p, sigma, lam)
        compiler = None if compile_kernels is None else (compile_kernels, size)
        core, compiled = self.lagrangian_hessian(
            sigma, lam[:n], self.hessian_factors, symbols, compiler
        )

        def rest() -> ca.SX:
            return ca.hessian(ca.dot(lam[n:], self.g[n:]), self.x)[0]

        return self._plus_rest("hessian", core, symbols, rest), compiled

    def gradient_function(
        self,
        lam: ca.SX,
        compile_kernels: Callable[[list[ca.Function], int], list[ca.Function] | None],
        size: int = 0,
    ) -> ca.Function | None:
        """The gradient in ``x`` of objective + λᵀg for a symbol λ (ng,), a Function of
        (x, p, λ) whose graph calls the model's kernel gradients compiled by
        ``compile_kernels`` (as for :meth:`hessian_function`), the rows of ``g`` beyond the
        kernels' differentiated; None where the model has no kernel gradient or they are not
        compiled."""
        if self.lagrangian_gradient is None:
            return None
        n = self.hessian_rows
        symbols = (self.x, self.p, lam)
        core = self.lagrangian_gradient(
            lam[:n], self.hessian_factors, symbols, (compile_kernels, size)
        )
        if core is None:
            return None

        def rest() -> ca.SX:
            return ca.gradient(ca.dot(lam[n:], self.g[n:]), self.x)

        return self._plus_rest("gradient", core, symbols, rest)

    def _plus_rest(
        self,
        what: str,
        core: ca.Function,
        symbols: tuple[ca.SX, ...],
        rest: Callable[[], ca.SX],
    ) -> ca.Function:
        """``core`` (a Function of ``symbols`` for the first :attr:`hessian_rows` rows of g)
        plus ``rest()``, the same derivative (``what``) of the rows beyond them, an SX
        expression of ``symbols``; ``core`` itself where there are none."""
        if self.g.numel() <= self.hessian_rows:
            return core
        rest_fn = ca.Function(what + "_rest", list(symbols), [rest()])
        args = [ca.MX.sym(f"in{i}", s.sparsity()) for i, s in enumerate(symbols)]
        return ca.Function("lagrangian_" + what, args, [core(*args) + rest_fn(*args)])

    @functools.cached_property
    def nx(self) -> int:
        """Number of decision variables (asked of CasADi once: the solvers' hot paths read
        it)."""
        return int(self.x.numel())
