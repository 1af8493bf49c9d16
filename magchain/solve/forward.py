"""Forward statics: the minimum-energy shape for given loads, with IPOPT.

:class:`ForwardSolver` builds the NLP graph and the IPOPT solvers once for a model; every solve
after that only changes the parameter vector, the start point and the multipliers. It is the
``"ipopt"`` method of :mod:`magchain.solve.methods`; the other methods subclass it and replace
how the NLP itself is solved (:meth:`ForwardSolver._nlpsol_call`) or try a solve of their own
first (:meth:`ForwardSolver._own_solve`), keeping the start point, the stability test, the saddle
escape and the result.

Cold solves and the reach box
-----------------------------
(The default method, ``"newton"``, solves small problems from the straight chain by projected
Newton descent, :mod:`magchain.solve.descent`, and reaches IPOPT only when that gives up.)
From the straight chain the Newton steps of the first iterations are huge: the loads bend the
chain by several sphere diameters, the Hessian there is indefinite, and an unguarded IPOPT
step throws the spheres tens of diameters away, then spends hundreds of iterations untangling
the chain (289 iterations at ψ = 60° for the validation chain). Every block of x is a node's
offset from the base or a unit direction, and no node of an inextensible robot can be farther
from the base than in the straight configuration, so the box ``|x_j| <= |block(x_straight)| +
REACH_MARGIN`` contains every configuration. Given to IPOPT as variable bounds, its
fraction-to-the-boundary rule keeps the early steps inside it (10–25 iterations instead). The
box is never active at a physical solution; if a solution comes within half the margin of it
(a model that does not follow the convention), the solve is repeated without it.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..cache import BuildCache, same_bits
from ..models.base import N_PARAMS, PARAM_SLICES, SymbolicModel
from ..results import ENERGY_TERMS, Equilibrium
from .fastcall import DenseCall
from .ipopt import MAX_WALL_TIME_S, ipopt_options, nlp_status
from .kkt import KKTPattern
from .stability import StabilityVerdict, active_set, reduced_hessian
from .threads import single_threaded
from .toolchain import compile_policy, compiler, graph_size

__all__ = [
    "GAVE_UP_STATUS",
    "REACH_MARGIN",
    "ForwardSolver",
    "Found",
    "NlpOutcome",
    "SolverOptions",
    "axial_generator",
    "axisymmetric_loads",
    "model_functions",
    "reach_box",
]

_ONE = np.ones(1)
GAVE_UP_STATUS = "Own_Solve_Gave_Up"
"""``Equilibrium.status`` of a solve asked not to fall back to IPOPT whose method's own solve
gave up (:meth:`ForwardSolver.solve` with ``fallback=False``)."""
REACH_MARGIN = 0.5
"""Margin of the reach box beyond the straight configuration, in model lengths."""


@dataclass(frozen=True)
class SolverOptions:
    """Options of :class:`ForwardSolver` and the methods derived from it.

    Attributes
    ----------
    tol : float
        Convergence tolerance on the scaled problem (IPOPT's ``tol``, the SQP's KKT
        tolerance, scipy's ``ftol``/``gtol``).
    max_iter : int
        Iteration limit per solve.
    max_wall_time : float
        Wall-time limit of each IPOPT call in s (:mod:`magchain.solve.ipopt`); a solve that
        reaches it ends with the status ``Maximum_WallTime_Exceeded``.
    hessian : str
        ``"exact"`` or ``"limited-memory"`` (IPOPT's quasi-Newton).
    warm_mu : float
        Initial barrier parameter of a warm-started solve.
    escape_step : float
        Largest change of a scaled variable when leaving a saddle along negative curvature;
        when neither direction leads to a stable shape, ten times that is tried.
    escape_max_iter : int
        Iteration limit of each solve that leaves a saddle (IPOPT-based methods).
    escape_descent_max_iter : int
        Newton method: iterations of the projected Newton descent that leaves a saddle, tried
        before the IPOPT escape solve (the fall from a saddle to the next minimum is a long
        path, which IPOPT from a perturbed point crosses in thousands of iterations).
    feasibility_tol : float
        Largest constraint violation (scaled) accepted as converged.
    reach_box : bool
        Bound the variables by the reach box (module doc) to keep early steps physical.
    newton_tol : float
        Newton method: KKT residual (scaled) at which the iteration stops.
    newton_max_iter : int
        Newton method: iterations before the step is handed to IPOPT.
    newton_max_step : float
        Newton method: largest change of a scaled variable in one iteration before the step
        is handed to IPOPT (a step that long is not a local correction).
    newton_active_updates : int
        Newton method: how many times a continuation step whose active set changed (a contact
        opened or closed) is retried on the updated set before it is handed to IPOPT (default
        0: handed over at once; solves in a lumen use a few).
    descent_max_iter : int
        Newton method, solves without multipliers (:mod:`magchain.solve.descent`): iterations
        before the solve is handed to IPOPT.
    descent_max_step : float
        Newton method, solves without multipliers: largest change of a scaled variable in one
        iteration (longer steps are shortened, not refused).
    newton_subdivide : bool
        Newton method in continuation (:func:`magchain.solve.continuation.continue_to`): a leg
        Newton gives up on is subdivided, and IPOPT solves only legs of the shortest length
        (default False: IPOPT solves the leg at once). Solves in a lumen set it: there a leg
        Newton cannot take is usually one where contacts change, which half the load change
        takes Newton through for a fraction of an IPOPT solve.
    compiled_descent : bool
        Newton method, solves without multipliers, where its functions are compiled: take the
        projected Newton descent as one C call (:mod:`magchain.solve.descent_kernel`), a few
        times faster, with the Python descent's iterates bit for bit (it calls NumPy's BLAS as
        NumPy does, and its first descent is checked against the Python one). Default True;
        False: always the Python descent.
    """

    tol: float = 1e-10
    max_iter: int = 500
    max_wall_time: float = MAX_WALL_TIME_S
    hessian: str = "exact"
    warm_mu: float = 1e-7
    escape_step: float = 0.1
    escape_max_iter: int = 3000
    escape_descent_max_iter: int = 300
    feasibility_tol: float = 1e-7
    reach_box: bool = True
    newton_tol: float = 1e-10
    newton_max_iter: int = 10
    newton_max_step: float = 0.5
    newton_active_updates: int = 0
    descent_max_iter: int = 60
    descent_max_step: float = 4.0
    newton_subdivide: bool = False
    compiled_descent: bool = True

    def ipopt(self, warm: bool) -> dict[str, Any]:
        """The nlpsol options dictionary."""
        opts = ipopt_options(
            self.tol,
            self.max_iter,
            self.max_wall_time,
            hessian_approximation=self.hessian,
        )
        if self.hessian == "limited-memory":  # the default init. stalls on this problem
            opts["ipopt.limited_memory_initialization"] = "scalar2"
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


@dataclass(frozen=True)
class NlpOutcome:
    """What one NLP solve returned (scaled variables, the solver's own words).

    Attributes
    ----------
    x, lam_g : ndarray
        Solution and constraint multipliers (Lagrangian f + λᵀg).
    f : float
        Objective (E0 units).
    ok : bool
        Converged and feasible within ``feasibility_tol``.
    status : str
        The solver's return status.
    iterations : int
        Its iteration count.
    """

    x: NDArray[np.float64]
    lam_g: NDArray[np.float64]
    f: float
    ok: bool
    status: str
    iterations: int


Found = tuple[NlpOutcome, StabilityVerdict, dict[str, Any]]
"""What a method's own solve found (:meth:`ForwardSolver._own_solve`): the outcome, the
verdict of a stable point, and the shape evaluated there (:meth:`ForwardSolver.evaluate`)."""


def reach_box(model: SymbolicModel, p: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Half-widths (shape (nx,)) of a box about the base that holds every configuration.

    ``model.meta["x_bound"]`` when the model gives one; else, for the stack-of-3-vectors
    convention, each block's length in the straight configuration plus ``REACH_MARGIN``;
    None when x is not a stack of 3-vectors.
    """
    given = model.meta.get("x_bound")
    if given is not None:
        return np.broadcast_to(np.asarray(given, dtype=float), (model.nx,)).copy()
    if model.nx % 3:
        return None
    x0 = np.asarray(model.initial(np.asarray(p, dtype=float)), dtype=float).reshape(-1, 3)
    return np.repeat(np.linalg.norm(x0, axis=1) + REACH_MARGIN, 3)


_BASE_DIR, _FIELD, _MAG_MOM, _MAG_POS, _BASE_POS, _GRAVITY = (
    PARAM_SLICES[k] for k in ("base_dir", "field", "mag_mom", "mag_pos", "base_pos", "gravity")
)


def axisymmetric_loads(p: NDArray[np.float64], gravity: bool = True) -> bool:
    """Whether the loads of ``p`` are symmetric about the base axis: the uniform field, the
    magnet's offset from the base and its moment, and gravity (unless ``gravity`` is False) all
    parallel to the base direction (or zero)."""
    # in Python floats: a few µs less than NumPy's scalars, and it runs on every verdict
    q = np.asarray(p, dtype=float)[:N_PARAMS].tolist()
    u = q[_BASE_DIR]
    mom = q[_MAG_MOM]
    vecs = [q[_FIELD], mom]
    if any(mom):
        vecs.append([a - b for a, b in zip(q[_MAG_POS], q[_BASE_POS], strict=True)])
    if gravity:
        vecs.append(q[_GRAVITY])
    for v in vecs:
        nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        c = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
        if nv > 0.0 and math.sqrt(c[0] ** 2 + c[1] ** 2 + c[2] ** 2) > 1e-9 * nv:
            return False
    return True


def axial_generator(
    model: SymbolicModel, x: NDArray[np.float64], p: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """The rotation about the base axis at ``x``, when the loads are symmetric about it
    (:func:`axisymmetric_loads`; gravity counts if the model keeps it).

    Models stack x as 3-vectors in the base-centred frame, so the generator is u × block.
    A planar model (``meta["to_spatial"]``) has no continuous symmetry in its plane, nor has
    a model whose ``meta["axisymmetric"]`` is False (e.g. one with walls).
    """
    if "to_spatial" in model.meta or not model.meta.get("axisymmetric", True):
        return None
    if not axisymmetric_loads(p, model.meta.get("gravity", True)):
        return None
    u = p[PARAM_SLICES["base_dir"]]
    b = np.asarray(x, dtype=float).reshape(-1, 3)
    gen = np.empty_like(b)
    gen[:, 0] = u[1] * b[:, 2] - u[2] * b[:, 1]
    gen[:, 1] = u[2] * b[:, 0] - u[0] * b[:, 2]
    gen[:, 2] = u[0] * b[:, 1] - u[1] * b[:, 0]
    return gen.ravel()


_FUNCTIONS: BuildCache[dict[str, ca.Function]] = BuildCache()


def model_functions(model: SymbolicModel) -> Mapping[str, ca.Function]:
    """The CasADi Functions every method of ``model`` evaluates, built once per model.

    ``shape(x, p) -> (positions, dipoles, tip, terms, g)``; ``hess_lag(x, p, σ, λ)``, the upper
    triangle of the Hessian of σ·f + λᵀg in IPOPT's convention (given to every IPOPT instance,
    which then does not generate its own); ``kkt(x, p, σ, λ) -> (hessian, jacobian, g)``
    (what the Newton steps and the second-order test use; no gradient, which the residual
    has); ``hessian(x, p, σ, λ)``, the same Hessian alone (the same graph without the other
    outputs: the same bits in fewer interpreted instructions, for the descent's steps);
    ``residual(x, p, λ) -> (∇f + Jᵀλ, g)``; ``constraints(x, p) -> (g, ∂c/∂x)``, c the
    equalities; ``objective(x, p) -> (f, ∇f)``.
    Hessians and Jacobians keep their sparsity (:class:`~magchain.solve.fastcall.DenseCall`
    returns them dense). Generating the Hessian is most of the cost of building a solver for a
    long chain, so the methods of one model share them (the cache lives as long as the model);
    ``hess_lag`` and ``hessian`` are built when first looked up (only IPOPT needs the first,
    only an interpreted descent the second).
    """
    graph = kernel_graph(model)
    return _FUNCTIONS.of(model, lambda: _build_functions(model, graph), graph)


KERNEL_GRAPH_MIN_NX = 100
"""Fewest variables from which a kernel model's Hessian calls its kernels even when it will be
interpreted (:func:`kernel_graph`)."""


def kernel_graph(model: SymbolicModel) -> bool:
    """Whether ``model``'s KKT Hessian is a graph that calls its kernels (mapped over their
    instances) rather than one that inlines them, for a model with kernels
    (:attr:`~magchain.models.base.SymbolicModel.lagrangian_hessian`): where it may be compiled
    (a C compiler, and ``$MAGCHAIN_COMPILE`` not ``off``), since its C code has each kernel
    once instead of once per instance; and from :data:`KERNEL_GRAPH_MIN_NX` variables, where
    building the inlined graph costs more than interpreting the calls (at 10 spheres the
    interpreted calls take 1.7 times as long as the inlined graph, at 50 spheres 1.2 times,
    while building it takes 0.7 s instead of 1.7 s)."""
    if model.lagrangian_hessian is None:
        return False
    if model.nx >= KERNEL_GRAPH_MIN_NX:
        return True
    return compile_policy() != "off" and compiler() is not None


KERNEL_GRADIENT_MIN_NX = 200
"""Fewest variables (34 spheres) from which a model whose KKT Hessian calls compiled kernels
has its residual's gradient from the compiled kernel gradients too
(:func:`~magchain.models.assembly.lagrangian_gradient_function`), not the interpreted
gradient of the expanded sum: 1.7 against 4.7 ms a call at 100 spheres, and the expanded
gradient (0.4 s to build there) is not built. The sums are made in another order, so the
residual may differ in the last bits; no shipped scene has a chain this long (the design
comparison's longest has 23 spheres). Where the kernels are compiled, the size the policy
weighs counts the residual as the objective's gradient and the constraint Jacobian."""


def _kernel_residual(grad: ca.Function, g: ca.Function) -> ca.Function:
    """``residual(x, p, λ) -> (∇f + Jᵀλ, g)`` from the kernel gradient ``grad`` (x, p, λ)
    and the constraints ``g`` (x, p)."""
    args = [ca.MX.sym(f"in{i}", grad.sparsity_in(i)) for i in range(3)]
    return ca.Function("residual", args, [grad(*args), g(args[0], args[1])])


def _build_functions(model: SymbolicModel, graph: bool) -> Mapping[str, ca.Function]:
    x, p, g = model.x, model.p, model.g
    terms = ca.vertcat(*[model.terms[k] for k in ENERGY_TERMS])
    shape = ca.Function(
        "shape",
        [x, p],
        [ca.densify(model.positions), ca.densify(model.dipoles), model.tip, terms, g],
    )
    lam_f = ca.SX.sym("lam_f")
    lam = ca.SX.sym("lam", g.numel())
    symbols = [x, p, lam_f, lam]
    # sparse outputs: densified in the graph, a 40-segment rod's functions had 3x the instructions
    rest = [model.jacobian(), g]

    def expanded_residual() -> ca.Function:
        grad1 = ca.gradient(model.objective + ca.dot(lam, g), x)
        return ca.Function("residual", [x, p, lam], [grad1, g])

    c = g[: model.n_eq]
    constraints = ca.Function("constraints", [x, p], [g, ca.jacobian(c, x)])
    objective = ca.Function("objective", [x, p], [model.objective, ca.gradient(model.objective, x)])
    # the Hessian assembled from the model's kernels where it has them (O(n²) for all pairs,
    # not O(n³)), by a graph that calls them (kernel_graph) or with them inlined
    kernels = "inlined"
    residual: ca.Function | None = None
    if graph:
        kkt_rest = ca.Function("kkt_rest", symbols, rest)
        # the graph's size without the kernels: what a compiler of the whole would be given
        others = [shape, kkt_rest, constraints, objective]
        kernel_gradient = (
            model.nx >= KERNEL_GRADIENT_MIN_NX and model.lagrangian_gradient is not None
        )
        if kernel_gradient:  # the residual, ∇f + Jᵀλ, taken as the size of ∇f and J
            size = sum(graph_size(f) for f in [*others, objective, kkt_rest])
        else:
            residual = expanded_residual()
            size = sum(graph_size(f) for f in [*others, residual])
        compile_kernels = _KERNEL_COMPILER[0] if _KERNEL_COMPILER else None
        hess_fn, compiled = model.hessian_function(lam_f, lam, compile_kernels, size)
        kernels = "compiled" if compiled else "graphs"
        if compiled and kernel_gradient:
            grad_fn = model.gradient_function(lam, compile_kernels, size)
            if grad_fn is not None:
                residual = _kernel_residual(grad_fn, ca.Function("g", [x, p], [g]))
        args = [ca.MX.sym(f"in{i}", v.sparsity()) for i, v in enumerate(symbols)]
        hess_mx = hess_fn(*args)
        kkt = ca.Function("kkt", args, [hess_mx, *kkt_rest(*args)])
        inputs, hess = args, hess_mx
    else:
        inputs, hess = symbols, model.hessian(lam_f, lam)
        kkt = ca.Function("kkt", symbols, [hess, *rest])

    def hess_lag() -> ca.Function:
        names = ["x", "p", "lam_f", "lam_g"]
        return ca.Function("nlp_hess_l", inputs, [ca.triu(hess)], names, ["triu_hess_gamma_x_x"])

    def hessian() -> ca.Function:
        return ca.Function("hessian", inputs, [hess])

    built = {
        "shape": shape,
        "kkt": kkt,
        "residual": expanded_residual() if residual is None else residual,
        "constraints": constraints,
        "objective": objective,
    }
    return _Functions(built, {"hess_lag": hess_lag, "hessian": hessian}, kernels)


KernelCompiler = Callable[[list[ca.Function], int], list[ca.Function] | None]
"""``compile(kernels, size) -> compiled or None``: the kernel Hessians of a model compiled, or
None where they stay graphs (``size``: the instructions of the model's other functions)."""
_KERNEL_COMPILER: list[KernelCompiler] = []


def register_kernel_compiler(compile_kernels: KernelCompiler) -> None:
    """Set what compiles the kernel Hessians a kernel graph calls (:mod:`magchain.solve.codegen`
    registers its own when imported: it compiles them where the whole graph is too large to
    be compiled, so that at least the kernels run as C)."""
    _KERNEL_COMPILER[:] = [compile_kernels]


class _Functions(Mapping[str, ca.Function]):
    """The functions of :func:`model_functions`: some built at once, the others (IPOPT's
    Hessian, a graph as large as the KKT function's) when first looked up."""

    def __init__(
        self,
        built: dict[str, ca.Function],
        later: dict[str, Callable[[], ca.Function]],
        kernels: str = "inlined",
    ) -> None:
        self._built, self._later = dict(built), dict(later)
        self.kernels = kernels
        """How the KKT Hessian has the kernels: ``"inlined"``, called as ``"graphs"``, or
        called ``"compiled"``."""

    def __getitem__(self, name: str) -> ca.Function:
        if name not in self._built:
            self._built[name] = self._later.pop(name)()  # KeyError for an unknown name
        return self._built[name]

    def __iter__(self) -> Iterator[str]:
        return iter([*self._built, *self._later])

    def __len__(self) -> int:
        return len(self._built) + len(self._later)


class ForwardSolver:
    """The statics of one model, built once and solved for any parameters (IPOPT).

    Parameters
    ----------
    model : SymbolicModel
    options : SolverOptions
    """

    method = "ipopt"
    plugin = "ipopt"
    result_extra: dict[str, Any] = {}  # noqa: RUF012 (read-only default; instances replace it)
    """Keys every result of this solver carries in ``Equilibrium.extra``."""
    chord_kernel: Any = None
    """The tangent prediction's factorization and solve and Newton's chord iteration compiled
    (:class:`~magchain.solve.chord.ChordKernel`), or None: in Python, the same operations."""
    test_kernel: Any = None
    """The full second-order test compiled (:class:`~magchain.solve.second_order.
    SecondOrderKernel`), or None: in Python, the same eigenvalue and direction."""

    def __init__(self, model: SymbolicModel, options: SolverOptions | None = None) -> None:
        self.model = model
        self.options = options or SolverOptions()
        if self.options.hessian != "exact" and type(self).method == "ipopt":
            self.method = "ipopt-lbfgs"
        t0 = time.perf_counter()
        self._build_functions()
        self._build_solvers()
        self.build_time_s = time.perf_counter() - t0

    @property
    def name(self) -> str:
        """The method's registry name."""
        return self.method

    @property
    def kkt_function(self) -> ca.Function:
        """The KKT function :meth:`kkt` and :meth:`kkt_at` evaluate."""
        return self._kkt

    # -- building ----------------------------------------------------------------------------
    def _build_functions(self) -> None:
        funcs = model_functions(self.model)
        self._shape = funcs["shape"]
        self._kkt = funcs["kkt"]
        self._shape_call = DenseCall(self._shape)
        self._kkt_call = DenseCall(self._kkt)
        self._residual = funcs["residual"]
        self._residual_call = DenseCall(self._residual)
        self._last_kkt: tuple[NDArray[np.float64], ...] | None = None
        """(x, p, λ, hess, jac, g) of the last :meth:`kkt_at`: a stability test of the same point
        reuses it, and a continuation step takes it as its first Newton matrix."""
        self._kept_verdict: tuple[Any, ...] | None = None
        """(hess, rows, symmetry, active, verdict) of the last :meth:`verdict`: a planner's
        state at the same point takes the verdict instead of testing again
        (:meth:`kept_verdict`)."""
        self._chord: tuple[NDArray[np.float64], ...] | None = None
        """(x, hess, jac, g, rows, factorization) of the last :meth:`predict`: the predicted
        point, the KKT matrix it was predicted with, the linearized g there, the active rows and
        the factorized KKT matrix: a Newton step's first matrix from that point."""

    def _nlpsol_options(self, warm: bool) -> dict[str, Any]:
        opts = self.options.ipopt(warm)
        if self.options.hessian == "exact":
            opts["hess_lag"] = model_functions(self.model)["hess_lag"]
        return opts

    def _nlp_problem(self) -> Any:
        """What ``casadi.nlpsol`` solves: the model's NLP (a compiled library's path in
        :mod:`magchain.solve.codegen`)."""
        model = self.model
        return {"x": model.x, "p": model.p, "f": model.objective, "g": model.g}

    def _build_solvers(self) -> None:
        """Build what :meth:`solve` calls. IPOPT's cold and warm solvers are built on first
        use instead (:attr:`_cold`, :attr:`_warm`): each costs a derivative graph of the whole
        NLP, a second or more for a long chain, and a continuation that a method's own solve
        takes throughout never calls them. Methods on other NLP solvers set both here."""

    def prepare(self) -> None:
        """Build IPOPT's solvers now, not at their first use (a benchmark's build time)."""
        _ = self._cold, self._warm

    @functools.cached_property
    def _cold(self) -> Any:
        """IPOPT (the method's ``plugin``) for a solve from a start point alone."""
        return ca.nlpsol("cold", self.plugin, self._nlp_problem(), self._nlpsol_options(False))

    @functools.cached_property
    def _warm(self) -> Any:
        """IPOPT for a solve warm-started with multipliers."""
        return ca.nlpsol("warm", self.plugin, self._nlp_problem(), self._nlpsol_options(True))

    _escape_solver: Any = None

    def _escape_nlpsol(self) -> Any:
        """The cold IPOPT solver with ``escape_max_iter`` (built on first use); ``_cold`` for
        other plugins."""
        if self.plugin != "ipopt":
            return self._cold
        if self._escape_solver is None:
            opts = self._nlpsol_options(False)
            opts["ipopt.max_iter"] = self.options.escape_max_iter
            self._escape_solver = ca.nlpsol("escape", self.plugin, self._nlp_problem(), opts)
        return self._escape_solver

    # -- pieces ------------------------------------------------------------------------------
    def initial(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """The straight start point for parameters ``p``."""
        return self.model.initial(np.asarray(p, dtype=float))

    def kkt(
        self, x: NDArray[np.float64], p: NDArray[np.float64], lam_g: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], ...]:
        """Hessian of the Lagrangian (nx, nx), constraint Jacobian (ng, nx) and g (ng,) at ``x``
        (scaled units, Lagrangian f + λᵀg)."""
        return self._kkt_call(x, p, _ONE, lam_g)

    @functools.cached_property
    def _kkt_pattern(self) -> KKTPattern:
        """The structure of the model's KKT matrices (band LU where it is narrow)."""
        hess, jac = (self._kkt.sparsity_out(i).get_triplet() for i in (0, 1))
        return KKTPattern(hess, jac, self.model.nx, int(self.model.g.numel()))

    def factor_kkt(
        self, hess: NDArray[np.float64], jac: NDArray[np.float64], idx: NDArray[np.intp]
    ) -> Any:
        """The KKT matrix of ``hess`` and the rows ``idx`` of ``jac`` (both from :meth:`kkt`),
        factorized: a solver of the system, or None when it is singular (band LU when the
        model's structure makes it narrow, :class:`~magchain.solve.kkt.KKTPattern`)."""
        return self._kkt_pattern.factor(hess, jac, idx)

    def kkt_at(
        self, x: NDArray[np.float64], p: NDArray[np.float64], lam_g: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], ...]:
        """Hessian of the Lagrangian, constraint Jacobian and g at (``x``, ``p``, ``lam_g``),
        kept until the next call: evaluated again only at another point."""
        kept = self.kept_kkt(x, p, lam_g)
        if kept is not None:
            return kept
        at = (x, p, lam_g)
        hess, jac, g = self.kkt(x, p, lam_g)
        self._last_kkt = (*(np.array(v, dtype=float) for v in at), hess, jac, g)
        return hess, jac, g

    def kept_kkt(
        self, x: NDArray[np.float64], p: NDArray[np.float64], lam_g: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], ...] | None:
        """What :meth:`kkt_at` keeps, when it was last called at (``x``, ``p``, ``lam_g``)
        (the stability test of the last solve), else None; evaluates nothing."""
        c = self._last_kkt
        at = (x, p, lam_g)
        if c is not None and all(same_bits(u, v) for u, v in zip(c[:3], at, strict=True)):
            return c[3:]
        return None

    def predict(
        self,
        x: NDArray[np.float64],
        lam_g: NDArray[np.float64],
        p_from: NDArray[np.float64],
        p_to: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The tangent predictor: the first-order estimate of the equilibrium at loads ``p_to``
        on the branch of the equilibrium (``x``, ``lam_g``) at ``p_from``.

        On the active set A of (x, λ), the implicit function theorem
        (:mod:`magchain.solve.sensitivity`) gives the move as the solution of

            [ H    J_Aᵀ ] [ δx ]     [ ∇ₓL(x, λ, p_to)     ]
            [ J_A  0    ] [ δλ ] = − [ g_A(x, p_to) − b_A  ],

        with H and J_A at ``p_from``, the right side taken as the change of the KKT conditions
        from ``p_from`` to ``p_to`` (they vanish at ``p_from``, up to the tolerance and to
        multipliers a solve did not compute: the prediction does not correct those): to first
        order, the first iteration of Newton's method from (x, λ) at ``p_to``. Returns the
        predicted (x, λ) in scaled units, or None when the matrix is singular (at a fold, or
        under loads symmetric about the base axis).
        The matrix is kept as the chord of a Newton step that starts from the prediction.
        """
        model = self.model
        x = np.asarray(x, dtype=float)
        lam = np.asarray(lam_g, dtype=float)
        p_from, p_to = np.asarray(p_from, dtype=float), np.asarray(p_to, dtype=float)
        hess, jac, g = self.kkt_at(x, p_from, lam)
        idx = np.flatnonzero(active_set(g, model.lbg, lam, model.n_eq))
        kernel = self.chord_kernel  # the same in C, where it is compiled
        done = None if kernel is None else kernel.predict(hess, jac, idx, x, lam, p_from, p_to)
        if done is not None:
            lu, step, g_to = done
            if lu is None:
                return None
        else:
            lu = self.factor_kkt(hess, jac, idx)
            if lu is None:
                return None
            grad_to, g_to = self._residual_call(x, p_to, lam)
            grad_from, g_from = self._residual_call(x, p_from, lam)
            # the change of the conditions alone: what is left of them at p_from (multipliers a
            # descent did not compute, a tolerance) is not the load's to correct
            step = lu(-np.concatenate([grad_to - grad_from, g_to[idx] - g_from[idx]]))
        if not np.all(np.isfinite(step)):
            return None
        dx = step[: model.nx]
        x_pred, lam_pred = x + dx, lam.copy()
        lam_pred[idx] += step[model.nx :]
        self._chord = (x_pred, hess, jac, g_to + jac @ dx, idx, lu)
        return x_pred, lam_pred

    @single_threaded
    def stability(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam_g: NDArray[np.float64],
        certify: bool = False,
    ) -> StabilityVerdict:
        """Reduced-Hessian test at ``x`` with multipliers ``lam_g`` (``certify``: only the
        verdict is needed, :func:`magchain.solve.stability.reduced_hessian`)."""
        hess, jac, g = self.kkt_at(x, p, lam_g)
        lam = np.asarray(lam_g, dtype=float).ravel()
        active = active_set(g, self.model.lbg, lam, self.model.n_eq)
        sym = self.symmetry_generator(x, p)
        return self.verdict(hess, jac, np.flatnonzero(active), sym, active, certify)

    def verdict(
        self,
        hess: NDArray[np.float64],
        jac: NDArray[np.float64],
        idx: NDArray[np.intp],
        symmetry: NDArray[np.float64] | None,
        active: NDArray[np.bool_],
        certify: bool,
    ) -> StabilityVerdict:
        """The second-order test of ``hess`` on the rows ``idx`` of ``jac``
        (:func:`~magchain.solve.stability.reduced_hessian`, ``symmetry``, ``active`` and
        ``certify`` as there), its certificate a band Cholesky factorization where the model's
        structure makes the matrix a narrow band
        (:meth:`~magchain.solve.kkt.KKTPattern.certify`)."""
        verdict = reduced_hessian(
            hess,
            jac[idx],
            symmetry,
            active,
            certify,
            band=lambda: self._kkt_pattern.certify(hess, jac, idx),
            kernel=self.test_kernel,
        )
        self._kept_verdict = (hess, idx, symmetry, active, verdict)
        return verdict

    def kept_verdict(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam_g: NDArray[np.float64],
        symmetry: NDArray[np.float64] | None,
    ) -> StabilityVerdict | None:
        """The full second-order test (not a certificate) :meth:`verdict` last made, when it
        tested what :meth:`kept_kkt` keeps for (``x``, ``p``, ``lam_g``) on that point's active
        set with ``symmetry``: bit for bit what
        :func:`~magchain.solve.stability.reduced_hessian_test` of those values returns; else
        None. Evaluates nothing."""
        kept, v = self.kept_kkt(x, p, lam_g), self._kept_verdict
        if kept is None or v is None:
            return None
        hess, idx, sym, active, verdict = v
        if hess is not kept[0] or np.isnan(verdict.min_eigenvalue):
            return None
        if (sym is None) != (symmetry is None) or (
            sym is not None and not np.array_equal(sym, symmetry)
        ):
            return None
        lam = np.asarray(lam_g, dtype=float).ravel()
        now = active_set(kept[2], self.model.lbg, lam, self.model.n_eq)
        if not np.array_equal(active, now) or not np.array_equal(idx, np.flatnonzero(now)):
            return None
        return verdict

    def symmetry_generator(
        self, x: NDArray[np.float64], p: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """The rotation about the base axis at ``x`` when the loads are symmetric about it
        (:func:`axial_generator`)."""
        return axial_generator(self.model, x, p)

    def evaluate(self, x: NDArray[np.float64], p: NDArray[np.float64]) -> dict[str, Any]:
        """Positions (m), dipoles, tip (m), energy terms (J) and constraint values g at ``x``."""
        return self.shape_of(self._shape_call(x, p))

    def shape_of(self, outputs: tuple[NDArray[np.float64], ...]) -> dict[str, Any]:
        """What :meth:`evaluate` returns, from the outputs of the model's ``shape`` function
        (positions, dipoles, tip, energy terms in E0, g)."""
        pos, dip, tip, terms, g = outputs
        e = self.model.energy_scale * terms
        energy = dict(zip(ENERGY_TERMS, e.tolist(), strict=True))
        energy["total"] = float(sum(energy.values()))
        return {"positions": pos, "dipoles": dip, "tip": tip, "energy": energy, "g": g}

    def positions(self, x: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sphere centres (rod nodes) (n, 3) in m at ``x``."""
        return self._shape_call(x, p)[0]

    def violation(self, g: NDArray[np.float64]) -> float:
        """Largest constraint violation of constraint values ``g`` (scaled)."""
        n_eq = self.model.n_eq
        viol = np.concatenate([np.abs(g[:n_eq]), np.maximum(self.model.lbg[n_eq:] - g[n_eq:], 0.0)])
        return float(np.max(viol, initial=0.0))

    # -- one NLP solve -----------------------------------------------------------------------
    def _nlp_solve(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64],
        lam_g0: NDArray[np.float64] | None,
        warm: bool,
        escape: bool = False,
    ) -> NlpOutcome:
        """Solve the NLP once from ``x0`` (warm-started with ``lam_g0`` when ``warm``; with the
        escape iteration limit when ``escape``)."""
        box = reach_box(self.model, p) if self.options.reach_box else None
        out = self._nlpsol_call(p, x0, lam_g0, warm, box, escape)
        if box is not None and np.any(np.abs(out.x) > box - 0.5 * REACH_MARGIN):
            out = self._nlpsol_call(p, x0, lam_g0, warm, None, escape)
        return out

    def _nlpsol_call(self, p, x0, lam_g0, warm, box, escape=False) -> NlpOutcome:
        args: dict[str, Any] = {"x0": x0, "p": p, "lbg": self.model.lbg, "ubg": self.model.ubg}
        if box is not None:
            args["lbx"], args["ubx"] = -box, box
        solver = self._escape_nlpsol() if escape else self._cold
        if warm and lam_g0 is not None:
            solver = self._warm
            args["lam_g0"] = lam_g0
            args["lam_x0"] = np.zeros(self.model.nx)
        try:
            sol = solver(**args)
            outcome = nlp_status(solver)
        except RuntimeError as exc:  # a solver that fails by raising, not by a status
            nlp_status(solver)  # a Ctrl-C that surfaced as the error raises it again
            status = f"Error: {str(exc).strip().splitlines()[-1][:120]}"
            return NlpOutcome(
                np.array(x0, float),
                np.zeros(self.model.lbg.shape[0]),
                float("nan"),
                False,
                status,
                -1,
            )
        x = sol["x"].full().ravel()
        g = sol["g"].full().ravel()
        ok = outcome.success and self.violation(g) < self.options.feasibility_tol
        return NlpOutcome(
            x,
            sol["lam_g"].full().ravel(),
            float(sol["f"]),
            ok,
            outcome.status,
            outcome.iterations,
        )

    # -- the solve ---------------------------------------------------------------------------
    @single_threaded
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
        """Minimize the energy for parameters ``p``.

        Parameters
        ----------
        p : ndarray, shape (18,)
            Parameter vector (:func:`magchain.models.pack_params`).
        x0 : ndarray or None
            Start point (scaled); None: the straight robot.
        lam_g0 : ndarray or None
            Constraint multipliers of a previous solution; with ``warm`` they warm-start IPOPT
            (after a method's own solve, :meth:`_own_solve`, when it has one).
        warm : bool
            Use IPOPT's warm start when ``lam_g0`` is given.
        stability : bool
            Run the second-order test.
        escape : bool
            When the stationary point found is unstable, perturb along the most negative
            curvature direction (both ways) and solve again; keep the lower stable result.
        certify : bool
            Only the stability verdict is needed, not the eigenvalue: a stable result may carry
            ``min_eigenvalue`` NaN (certified, :mod:`magchain.solve.stability`).
        fallback : bool
            When the method's own solve gives up, solve by IPOPT; False: return the failure
            (status :data:`GAVE_UP_STATUS`, ``extra["fallback"]`` the reason) instead.
        """
        t0 = time.perf_counter()
        p = np.asarray(p, dtype=float)
        if x0 is None:
            x0, lam_g0 = self.initial(p), None
        x0 = np.asarray(x0, dtype=float)
        lam = np.asarray(lam_g0, dtype=float) if warm and lam_g0 is not None else None
        found, extra = self._own_solve(p, x0, lam, certify)
        if found is not None:
            out, verdict, shape = found
            return self._finish(p, out, t0, True, False, verdict=verdict, shape=shape)
        if not fallback and extra is not None:  # the own solve gave up; no IPOPT wanted
            gave_up = NlpOutcome(
                x0, np.zeros(self.model.lbg.shape[0]), float("nan"), False, GAVE_UP_STATUS, 0
            )
            return self._finish(p, gave_up, t0, False, False, extra=extra)
        out = self._nlp_solve(p, x0, lam_g0, warm)
        return self._finish(p, out, t0, stability, escape, extra=extra, certify=certify)

    def _own_solve(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64],
        lam_g0: NDArray[np.float64] | None,
        certify: bool = False,
    ) -> tuple[Found | None, dict[str, Any] | None]:
        """A solve without the NLP solver, tried first by :meth:`solve`: a continuation step
        from (``x0``, ``lam_g0``), or with ``lam_g0`` None a solve from ``x0`` alone. Returns
        ``(found, None)`` for a stable point, or ``(None, extra)`` with what the NLP solve's
        result then carries in ``Equilibrium.extra`` (``certify``: as in :meth:`solve`).
        Here: none."""
        return None, None

    def _finish(
        self,
        p: NDArray[np.float64],
        out: NlpOutcome,
        t0: float,
        stability: bool,
        escape: bool,
        verdict: StabilityVerdict | None = None,
        extra: dict[str, Any] | None = None,
        shape: dict[str, Any] | None = None,
        certify: bool = False,
    ) -> Equilibrium:
        """Stability test, saddle escape and the result for a solved NLP (``verdict`` and
        ``shape``, when given, are those of ``out``)."""
        if verdict is None and stability and out.ok:
            verdict = self.stability(out.x, p, out.lam_g, certify)
        escaped = False
        if verdict is not None and not verdict.stable and escape:
            found = self._escape(p, out, verdict)
            if found is not None:
                out, verdict = found
                escaped = True
                shape = None
        if shape is None:
            shape = self.evaluate(out.x, p)
        return Equilibrium(
            positions=shape["positions"],
            dipoles=shape["dipoles"],
            tip=shape["tip"],
            energy=shape["energy"],
            success=out.ok,
            status=out.status,
            iterations=out.iterations,
            solve_time_s=time.perf_counter() - t0,
            stable=bool(verdict.stable) if verdict is not None else False,
            min_eigenvalue=verdict.min_eigenvalue if verdict is not None else float("nan"),
            x=out.x,
            lam_g=out.lam_g,
            escaped_saddle=escaped,
            method=self.method,
            model=self.model.rung,
            extra={**self.result_extra, **(extra or {})},
        )

    def _escape(
        self, p: NDArray[np.float64], out: NlpOutcome, verdict: StabilityVerdict
    ) -> tuple[NlpOutcome, StabilityVerdict] | None:
        """Leave an unstable stationary point along its most negative curvature, both ways,
        first by ``escape_step`` then by ten times that; the lower stable result, or None."""
        unit = verdict.direction / max(float(np.max(np.abs(verdict.direction))), 1e-12)
        for size in (self.options.escape_step, 10.0 * self.options.escape_step):
            best: tuple[NlpOutcome, StabilityVerdict] | None = None
            for sign in (1.0, -1.0):
                found = self._escape_from(p, out.x + sign * size * unit)
                if found is None:
                    continue
                cand, vt = found
                if vt.stable and (best is None or cand.f < best[0].f - 1e-12):
                    best = (cand, vt)
            if best is not None:
                return best
        return None

    def _escape_from(
        self, p: NDArray[np.float64], x0: NDArray[np.float64]
    ) -> tuple[NlpOutcome, StabilityVerdict] | None:
        """One solve of the saddle escape from the perturbed point ``x0`` (scaled): the solved
        point and its stability verdict, or None when the solve failed. Here: IPOPT with the
        escape iteration limit."""
        cand = self._nlp_solve(p, x0, None, False, escape=True)
        if not cand.ok:
            return None
        return cand, self.stability(cand.x, p, cand.lam_g)

    def with_options(self, **changes: Any) -> ForwardSolver:
        """A new solver of the same model and method with some options changed."""
        return type(self)(self.model, replace(self.options, **changes))
