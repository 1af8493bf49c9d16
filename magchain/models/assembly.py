"""Energies and constraints as families of small local terms, and their Hessian block by block.

A robot's energy is a sum of local terms: one per pair of spheres, per joint, per sphere in the
field. A :class:`Family` is one small CasADi Function, the *kernel*, of a few per-body *blocks*
(for a ball chain a sphere's scaled centre and unit dipole, 6 numbers), applied to many tuples of
blocks (every pair, every joint). :func:`family_values` evaluates a kernel for every tuple at once
through ``Function.map``, and :func:`lagrangian_hessian` assembles the Hessian of a weighted sum
of families from each kernel's own small Hessian, mapped the same way and scattered into the
blocks it touches by one sparse matrix product.

Why: differentiating the expanded sum Σ over all pairs costs one sweep over the whole expression
per variable, O(n) sweeps of an O(n²) graph, so the Hessian of an all-pairs chain is built in
O(n³). Assembled from the kernels, it costs O(n²), the number of pair blocks; the evaluation graph
is the same size either way. The constraint Jacobian likewise (:func:`constraint_jacobian`): the
no-interpenetration rows of all pairs leave no two columns of different spheres compatible, so
the coloring of CasADi's Jacobian needs a sweep per variable.

The blocks must be affine in the decision variables x (true of every model here: the scaled
centres and dipoles are entries of x, or in-plane coordinates times fixed vectors), so that the
Hessian in x is Tᵀ·H_z·T with T = ∂z/∂x and H_z the Hessian in the stacked blocks z.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Family",
    "constraint_jacobian",
    "family_values",
    "lagrangian_hessian",
    "lagrangian_hessian_function",
    "pull_back",
]


@dataclass(frozen=True)
class Family:
    """One kernel applied to many tuples of blocks.

    Attributes
    ----------
    kernel : casadi.Function
        ``kernel(z_1, ..., z_k, inst, shared) -> scalar``: k blocks (columns of the block
        size), one column of per-instance numbers (may be empty), and the model's parameter
        vector.
    index : ndarray of int, shape (m, k)
        Block numbers of each of the m instances.
    inst : casadi.SX or None
        Per-instance numbers, shape (n_inst, m); None when the kernel needs none.
    hessian : casadi.Function or None
        The kernel's Hessian in its stacked local blocks, written out: a Function of the
        kernel's inputs returning the symmetric matrix, structural zeros where the kernel has
        none. None: CasADi differentiates the kernel twice. Families that share a kernel share
        the first one's.
    """

    kernel: ca.Function
    index: NDArray[np.intp]
    inst: ca.SX | None = None
    hessian: ca.Function | None = None

    @property
    def size(self) -> int:
        """Number of instances m."""
        return int(self.index.shape[0])

    def _inst(self) -> ca.SX:
        return ca.SX(0, self.size) if self.inst is None else self.inst


CompilerAndSize = tuple[Callable[[list[ca.Function], int], list[ca.Function] | None], int]
"""(compile, size): ``compile(functions, size)`` returns the kernel functions compiled (the
same functions as C, called from a graph) or None to keep them graphs; ``size`` is the
instructions of the model's other functions, which decide whether the whole graph is compiled
instead (:func:`magchain.solve.codegen.compile_kernels`)."""


def _columns(blocks: ca.SX, idx: NDArray[np.intp]) -> ca.SX:
    return blocks[:, [int(i) for i in idx]]


def _entries(fam: Family, local: NDArray[np.intp], bs: int) -> NDArray[np.intp]:
    """Where the kernel's local entries ``local`` (rows of its stacked blocks of size ``bs``)
    sit among all blocks' entries, for every instance: (m, len(local)); local entry r of
    instance t is entry r % bs of block index[t, r // bs]."""
    return fam.index[:, local // bs] * bs + local % bs


def family_values(fam: Family, blocks: ca.SX, shared: ca.SX) -> ca.SX:
    """The kernel of ``fam`` at every instance, shape (m, 1).

    Parameters
    ----------
    blocks : casadi.SX, shape (block size, number of blocks)
        Every block as a column.
    shared : casadi.SX
        The model's parameter vector (the kernel's last input).
    """
    if fam.size == 0:
        return ca.SX(0, 1)
    mapped = fam.kernel.map(fam.size)
    args = [_columns(blocks, fam.index[:, c]) for c in range(fam.index.shape[1])]
    return mapped(*args, fam._inst(), shared).T


def _kernel_symbols(kernel: ca.Function) -> tuple[list[ca.SX], ca.SX, ca.SX, ca.SX]:
    """Symbols for the kernel's inputs, (its blocks, the per-instance numbers, the shared
    parameters), and the kernel's value at them: what its derivatives are taken of."""
    k = kernel.n_in() - 2
    local = [ca.SX.sym(f"z{c}", kernel.size_in(c)) for c in range(k)]
    inst = ca.SX.sym("inst", kernel.size_in(k))
    shared = ca.SX.sym("shared", kernel.size_in(k + 1))
    return local, inst, shared, kernel(*local, inst, shared)


def _kernel_hessian(
    kernel: ca.Function, written: ca.Function | None = None
) -> tuple[ca.Function, NDArray[np.intp], NDArray[np.intp]]:
    """The structural nonzeros of the lower triangle of the kernel's Hessian in its blocks, as a
    Function of the kernel's inputs, with their (row, column) in the stacked local blocks;
    from the ``written`` Hessian when there is one (:attr:`Family.hessian`)."""
    local, inst, shared, value = _kernel_symbols(kernel)
    if written is None:
        full = ca.hessian(value, ca.vertcat(*local))[0]
    else:
        full = written(*local, inst, shared)
    hess = ca.tril(full)  # the upper half is its mirror
    rows, cols = hess.sparsity().get_triplet()
    nz = ca.vertcat(*hess.nonzeros()) if hess.nnz() else ca.SX(0, 1)
    fun = ca.Function(kernel.name() + "_hess", [*local, inst, shared], [nz])
    return fun, np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)


def pull_back(hess: ca.SX, t: NDArray[np.float64]) -> ca.SX:
    """Tᵀ·H·T: the Hessian in z of a function whose Hessian in w = T·z is ``hess`` (nw, nw),
    for a constant ``t`` (nw, nz); T's zeros are structural (a difference of two blocks costs
    a negation, not a product)."""
    cols, rows = np.nonzero(t.T)  # column by column, the order of a CasADi matrix's nonzeros
    tm = ca.DM(ca.Sparsity.triplet(*t.shape, rows.tolist(), cols.tolist()), t[rows, cols])
    return ca.mtimes([tm.T, hess, tm])


def lagrangian_hessian(
    weighted: Sequence[tuple[Family, ca.SX]],
    blocks: ca.SX,
    shared: ca.SX,
    x: ca.SX,
) -> ca.SX:
    """The Hessian in ``x`` of Σ over families of Σₜ wₜ·kernel(instance t).

    Parameters
    ----------
    weighted : sequence of (Family, casadi.SX)
        Each family with its weights, shape (m, 1) (or a scalar applied to every instance).
    blocks : casadi.SX, shape (block size, number of blocks)
        Every block as a column, affine in ``x`` (module doc).
    shared : casadi.SX
        The model's parameter vector.
    x : casadi.SX
        The decision variables.

    Returns
    -------
    casadi.SX, shape (nx, nx)
        Symmetric, with the sparsity of the blocks the families couple.
    """
    insts = [fam._inst() for fam, _ in weighted]
    weights = [ca.SX(w) for _, w in weighted]
    jac = ca.jacobian(ca.vec(blocks), x)
    out = _assemble([f for f, _ in weighted], weights, insts, blocks, shared, jac, _selection(jac))
    return ca.SX(x.numel(), x.numel()) if out is None else out


def lagrangian_hessian_function(
    weighted: Sequence[tuple[Family, ca.SX]],
    blocks: ca.SX,
    shared: ca.SX,
    x: ca.SX,
    symbols: Sequence[ca.SX],
    compiler: CompilerAndSize | None = None,
) -> tuple[ca.Function, bool]:
    """:func:`lagrangian_hessian` as a Function of ``symbols`` (the SX symbols the blocks,
    weights and per-instance numbers depend on, ``x`` and ``shared`` among them) whose graph
    *calls* each family's kernel Hessian, mapped over its instances, instead of inlining it.

    Inlined, the all-pairs Hessian of a 50-sphere chain is a graph of 1.2 million
    instructions, a second or two to build and too large to compile; called, the graph is a
    few dozen operations around the small kernels, built in milliseconds and generated as
    compact C (a loop over the instances per kernel). The values are the same sums.

    ``compiler`` = (compile, size) (:data:`CompilerAndSize`): the kernel Hessians compiled
    as weighted maps over their instances (:func:`_compiled_maps`), or kept graphs where it
    returns None; the second value returned says which.
    """
    fams = [f for f, _ in weighted]
    jac = ca.jacobian(ca.vec(blocks), x)
    args, blocks_mx, shared_mx, insts, weights, (jac_mx,) = _called_inputs(
        "hessian_inputs", symbols, weighted, blocks, shared, [jac]
    )
    hessians = _kernel_hessians(fams)
    mapped = None
    if compiler is not None:
        funs = {key: fun for key, (fun, rows, _) in hessians.items() if rows.shape[0]}
        mapped = _compiled_maps(weighted, funs, compiler)
    out = _assemble(
        fams, weights, insts, blocks_mx, shared_mx, jac_mx, _selection(jac), hessians, mapped
    )
    compiled = mapped is not None
    n = int(x.numel())
    return ca.Function("lagrangian_hessian", args, [ca.MX(n, n) if out is None else out]), compiled


def lagrangian_gradient_function(
    weighted: Sequence[tuple[Family, ca.SX]],
    blocks: ca.SX,
    shared: ca.SX,
    x: ca.SX,
    symbols: Sequence[ca.SX],
    compiler: CompilerAndSize,
) -> ca.Function | None:
    """The gradient in ``x`` (dense, (nx,)) of Σ over families of Σₜ wₜ·kernel(instance t), as
    a Function of ``symbols`` whose graph calls each family's kernel gradient compiled, mapped
    over its instances, and adds each instance's entries into the variables they belong to.

    The gradient of the expanded sum is an SX graph as long as the sum (600 000 instructions
    at 100 spheres with all pairs, 4.6 ms a call interpreted, too long to compile in seconds);
    called compiled, the kernels make the same terms in C and the graph only moves them. The
    sums are the same but not in the same order as reverse-mode differentiation makes them,
    so the results may differ from the expanded gradient's in the last bits.

    ``compiler`` = (compile, size) as for :func:`lagrangian_hessian_function`. None where the
    kernels are not compiled, or a block entry is not one variable or a constant (a planar
    embedding): then differentiate the sum.
    """
    select = _selection(ca.jacobian(ca.vec(blocks), x))
    used = [(f, w) for f, w in weighted if f.size]
    if select is None or not used:
        return None
    grads = {id(f.kernel): _dense_gradient(f.kernel) for f, _ in used}
    funs = {key: fun for key, (fun, rows) in grads.items() if rows.shape[0]}
    mapped = _compiled_maps(used, funs, compiler)
    if mapped is None:
        return None
    args, blocks_mx, shared_mx, insts, weights, _ = _called_inputs(
        "gradient_inputs", symbols, used, blocks, shared
    )
    bs = int(blocks.shape[0])
    values, targets = [], []
    for (fam, _), inst, w in zip(used, insts, weights, strict=True):
        rows = grads[id(fam.kernel)][1]
        if rows.shape[0] == 0:
            continue
        cols = [_columns(blocks_mx, fam.index[:, c]) for c in range(fam.index.shape[1])]
        vals = _weighted_call(mapped, fam, cols, inst, shared_mx, w)  # (nnz, m)
        values.append(ca.vec(vals))  # instance t, entry r at t * nnz + r
        targets.append(select[_entries(fam, rows, bs)].ravel())
    n = int(x.numel())
    if not values:
        return ca.Function("lagrangian_gradient", args, [ca.MX.zeros(n)])
    to = np.concatenate(targets)
    keep = np.flatnonzero(to >= 0)  # a constant block entry (the base sphere) has no variable
    summed = _added(to[keep], keep, n, ca.vertcat(*values))
    return ca.Function("lagrangian_gradient", args, [ca.densify(summed)])


def _called_inputs(
    name: str,
    symbols: Sequence[ca.SX],
    weighted: Sequence[tuple[Family, Any]],
    blocks: ca.SX,
    shared: ca.SX,
    extra: Sequence[ca.SX] = (),
) -> tuple[list[ca.MX], ca.MX, ca.MX, list[ca.MX], list[ca.MX], list[ca.MX]]:
    """The inputs of a graph that calls the families' kernels, as MX: symbols for ``symbols``
    (the graph's own inputs) and, from one SX function ``name`` of them, the blocks (block
    size, number of blocks), the shared parameters, each family's per-instance numbers and
    weights, and the ``extra`` expressions."""
    k = len(weighted)
    out = [ca.vec(blocks), shared, *[f._inst() for f, _ in weighted]]
    out += [ca.SX(w) for _, w in weighted] + list(extra)
    args = [ca.MX.sym(f"in{i}", sym.sparsity()) for i, sym in enumerate(symbols)]
    got = ca.Function(name, list(symbols), out)(*args)
    blocks_mx = ca.reshape(got[0], *blocks.shape)
    return args, blocks_mx, got[1], got[2 : 2 + k], got[2 + k : 2 + 2 * k], got[2 + 2 * k :]


def _compiled_maps(
    weighted: Sequence[tuple[Family, Any]],
    funs: dict[int, ca.Function],
    compiler: CompilerAndSize,
) -> dict[tuple[int, int, bool], ca.Function] | None:
    """Each function of ``funs`` (by its family's kernel) times the family's weight, mapped
    over each family's instances and compiled, by (kernel, instances, whether the weight is
    one per instance); None where ``compiler`` keeps them graphs. A map takes the blocks of
    every instance, their per-instance numbers and weights, and the shared parameters once
    (and a weight shared by every instance once): ``map(z..., inst, shared, w)``.

    Compiled as maps, the loop over the instances is C: a graph calling a compiled kernel
    through CasADi's map spends about 0.35 µs a call around it, at 100 spheres more than the
    4950 pair kernels' own work, and a graph weighting the values afterwards copies the
    weights out to every entry first. The weight times each value is the product the graph
    makes, so the values are those of the kernels called one by one and weighted."""
    wanted: dict[tuple[int, int, bool], ca.Function] = {}
    for fam, w in weighted:
        key = _map_key(fam, w)
        per_instance = key[2]
        if fam.size and id(fam.kernel) in funs and key not in wanted:
            fun = funs[id(fam.kernel)]
            ins = [ca.SX.sym(f"i{i}", fun.sparsity_in(i)) for i in range(fun.n_in())]
            weight = ca.SX.sym("w")
            value = weight * fun.call(ins)[0]
            times = ca.Function(fun.name() + "_weighted", [*ins, weight], [value])
            shared = [False] * (fun.n_in() - 1) + [True, not per_instance]
            wanted[key] = times.map(fam.size, shared, [False])
    if not wanted:
        return None
    done = compiler[0](list(wanted.values()), compiler[1])
    if done is None:
        return None
    return dict(zip(wanted, done, strict=True))


def _weighted_call(
    mapped: dict[tuple[int, int, bool], ca.Function],
    fam: Family,
    args: Sequence[Any],
    inst: Any,
    shared: Any,
    w: Any,
) -> Any:
    """The family's weighted values (nnz, m) from its compiled map (:func:`_compiled_maps`)."""
    key = _map_key(fam, w)
    return mapped[key](*args, inst, shared, w.T if key[2] else w)


def _map_key(fam: Family, w: Any) -> tuple[int, int, bool]:
    """A compiled map's key (:func:`_compiled_maps`): the family's kernel, its instances, and
    whether its weights are one per instance (else one shared by all)."""
    return id(fam.kernel), fam.size, int(w.numel()) == fam.size and fam.size > 1


def _dense_gradient(kernel: ca.Function) -> tuple[ca.Function, NDArray[np.intp]]:
    """The structural nonzeros of the kernel's gradient in its stacked local blocks (the
    entries it depends on) as a dense column, a Function of the kernel's inputs, and their
    rows in the stacked local blocks."""
    local, inst, shared, value = _kernel_symbols(kernel)
    grad = ca.jacobian(value, ca.vertcat(*local)).T
    rows = np.asarray(grad.sparsity().row(), dtype=np.intp)
    nz = ca.vertcat(*grad.nonzeros()) if grad.nnz() else ca.SX(0, 1)
    return ca.Function(kernel.name() + "_gradient", [*local, inst, shared], [nz]), rows


def constraint_jacobian(
    fams: Sequence[Family], blocks: ca.SX, shared: ca.SX, x: ca.SX
) -> ca.SX | None:
    """∂g/∂x of g = vertcat of the families' values in order (``blocks`` and ``shared`` as in
    :func:`family_values`), assembled row by row from each kernel's gradient: the entries and
    the sparsity of ``ca.jacobian(g, x)``, the same operations on the same inputs, in O(rows)
    instead of a sweep over all of g per variable (``bench/build.md``). None
    when a block entry is not one variable or a constant (a planar embedding): then
    differentiate g."""
    select = _selection(ca.jacobian(ca.vec(blocks), x))
    if select is None:
        return None
    bs = int(blocks.shape[0])
    rows, cols, vals = [], [], []
    grads: dict[int, tuple[ca.Function, NDArray[np.intp]]] = {}
    row0 = 0
    for fam in fams:
        m = fam.size
        if m == 0:
            continue
        if id(fam.kernel) not in grads:
            grads[id(fam.kernel)] = _dense_gradient(fam.kernel)
        fun, local = grads[id(fam.kernel)]  # its structural nonzeros and their rows
        args = [_columns(blocks, fam.index[:, c]) for c in range(fam.index.shape[1])]
        nz = fun.map(m)(*args, fam._inst(), shared).nonzeros()  # instance by instance
        var = select[_entries(fam, local, bs)].ravel()
        keep = np.flatnonzero(var >= 0)  # a constant block entry (the base sphere) has none
        rows.append(row0 + keep // max(local.size, 1))
        cols.append(var[keep])
        vals.extend(nz[int(i)] for i in keep)
        row0 += m
    n = int(x.numel())
    if not vals:
        return ca.SX(row0, n)
    r, c = np.concatenate(rows), np.concatenate(cols)
    order = np.lexsort((r, c))  # the nonzeros of a CasADi matrix go column by column
    sparsity = ca.Sparsity.triplet(row0, n, r.tolist(), c.tolist())
    return ca.SX(sparsity, ca.vertcat(*[vals[int(i)] for i in order]))


def _kernel_hessians(
    fams: Sequence[Family],
) -> dict[int, tuple[ca.Function, NDArray[np.intp], NDArray[np.intp]]]:
    """:func:`_kernel_hessian` of every distinct kernel of ``fams`` (by identity: families that
    share a kernel, contact and no-interpenetration rows, share its Hessian)."""
    out: dict[int, tuple[ca.Function, NDArray[np.intp], NDArray[np.intp]]] = {}
    for fam in fams:
        if fam.size and id(fam.kernel) not in out:
            out[id(fam.kernel)] = _kernel_hessian(fam.kernel, fam.hessian)
    return out


_Term = tuple[NDArray[np.intp], NDArray[np.intp], int, NDArray[np.intp]]
"""One family's terms in :func:`_assemble`: the rows and columns of its entries among the
stacked blocks, (m, nnz) each, its number of weights (m or 1) and the flat indices of its
off-diagonal entries (each also placed at its mirror)."""

STRAIGHT_MAX_TERMS = 10_000
"""Most terms for which :func:`_assemble` sums the Hessian by straight-line code: up to 12
spheres with all pairs (the validation chain has 6192 terms, 12 spheres 9114). Longer chains
keep the sparse product: the code grows as the terms (26 322 at 20 spheres), and a KKT function
that large is compiled without optimization or not at all
(``magchain.solve.codegen.OPTIMIZE_MAX_INSTRUCTIONS``, ``AUTO_MAX_INSTRUCTIONS``)."""


SCATTER_PARTS = 2
"""Functions the straight-line sum of :func:`_assemble` is written as in a graph (ranges of the
Hessian's columns with about as many terms each, :func:`_balanced_columns`): the validation
chain's sum was the longest file of its compiled library, compiled on one core while the other
had finished."""


def _assemble(
    fams: Sequence[Family],
    weights: Sequence[Any],
    insts: Sequence[Any],
    blocks: Any,
    shared: Any,
    jac: Any,
    select: NDArray[np.intp] | None,
    hessians: dict[int, tuple[ca.Function, NDArray[np.intp], NDArray[np.intp]]] | None = None,
    mapped: dict[tuple[int, int, bool], ca.Function] | None = None,
) -> Any:
    """Σ over families of the weighted kernel Hessians scattered into their blocks, mapped to
    x by Jᵀ·H_z·J (``jac`` = ∂vec(blocks)/∂x), or straight into x's Hessian when ``select``
    gives each block entry's variable (:func:`_selection`); SX or MX alike. None when no
    family has a Hessian.

    Up to :data:`STRAIGHT_MAX_TERMS` terms, the weighting and the sums are one SX function of
    the kernels' values and the weights: called from an MX graph it is straight-line code,
    each entry a sum of its terms, instead of a sparse product with a 0/1 matrix and the copies
    around it (43 % of the validation chain's compiled KKT function went to those). Beyond it
    an MX graph adds each term to its entry (:func:`_added`) and an SX one multiplies by the
    0/1 matrix: the same sums, in the same order. ``mapped``: the kernel Hessians compiled as
    weighted maps (:func:`_compiled_maps`), called instead of mapping those of ``hessians``
    and weighting their values in the graph (the same products).
    """
    bs, nb = blocks.shape
    hessians = _kernel_hessians(fams) if hessians is None else hessians
    terms: list[_Term] = []
    args_in: list[Any] = []
    for fam, w, inst in zip(fams, weights, insts, strict=True):
        m = fam.size
        if m == 0:
            continue
        fun, rows, cols = hessians[id(fam.kernel)]
        if rows.shape[0] == 0:  # a term linear in the blocks
            continue
        args = [_columns(blocks, fam.index[:, c]) for c in range(fam.index.shape[1])]
        grow, gcol = _entries(fam, rows, bs), _entries(fam, cols, bs)  # (m, nnz) each
        off = np.flatnonzero((grow != gcol).ravel())  # the strict lower half, mirrored
        if mapped:  # weighted in the compiled map: no weights left to apply
            terms.append((grow, gcol, 0, off))
            args_in += [_weighted_call(mapped, fam, args, inst, shared, w), None]
        else:
            terms.append((grow, gcol, int(w.numel()), off))
            args_in += [fun.map(m)(*args, inst, shared), w]  # values (nnz, m), weights
    if not terms:
        return None
    nz_total = int(bs * nb)
    nx = int(jac.shape[1])
    to, keep, size, n_terms = _destinations(terms, nz_total, select, nx)
    if to.shape[0] <= STRAIGHT_MAX_TERMS:
        scatter = _scatter_matrix(to, keep, size, n_terms)
        symbols: list[Any] = []
        for k, (grow, _, n_weights, _) in enumerate(terms):
            symbols += [
                ca.SX.sym(f"v{k}", grow.shape[1], grow.shape[0]),
                ca.SX.sym(f"w{k}", n_weights) if n_weights else None,
            ]
        summed = ca.reshape(ca.mtimes(scatter, _weighted(terms, symbols)), size, size)
        symbols = [v for v in symbols if v is not None]  # values weighted already: no weights
        args_in = [v for v in args_in if v is not None]
        # in a graph (MX) that may be compiled, the columns in SCATTER_PARTS functions: C
        # files of their own that compile in parallel (each entry the same sum, so the same
        # bits); an SX caller inlines one function (a split would repeat the shared products)
        parts = SCATTER_PARTS if isinstance(args_in[0], ca.MX) else 1
        bounds = _balanced_columns(to, size, parts)
        out = ca.horzcat(
            *[
                ca.Function(f"hessian_scatter_{k}", symbols, [summed[:, int(a) : int(b)]])(*args_in)
                for k, (a, b) in enumerate(itertools.pairwise(bounds))
            ]
        )
    else:
        weighted = _weighted(terms, args_in)
        if isinstance(weighted, ca.MX) and weighted.is_dense():
            summed = _added(to, keep, size * size, weighted)
        else:
            summed = ca.mtimes(_scatter_matrix(to, keep, size, n_terms), weighted)
        out = ca.reshape(summed, size, size)
    return out if select is not None else ca.mtimes(jac.T, ca.mtimes(out, jac))


def _added(to: NDArray[np.intp], keep: NDArray[np.intp], n: int, values: ca.MX) -> ca.MX:
    """The sums of :func:`_scatter_matrix`'s product with the dense ``values``, made as
    sums: each value ``keep[k]`` added in turn to entry ``to[k]`` of a column of ``n``, into
    the product's sparsity (the entries some term reaches), by CasADi's add-nonzeros node
    (the reverse mode of a gather). The sparse product makes the same sums (each entry starts
    at zero and adds its terms in column order, each times 1) but walks the matrix's columns
    and values: at 100 spheres with all pairs it took about a third of the interpreted KKT
    function."""
    reached = np.zeros(n, dtype=bool)
    reached[to] = True
    rows = np.flatnonzero(reached)
    target = ca.Sparsity(n, 1, [0, int(rows.shape[0])], rows.tolist())
    at = np.cumsum(reached)[to] - 1  # each term's entry among the target's nonzeros
    acc = ca.MX.sym("acc", target)
    # keep: the kept terms' indices, ascending; all of them where none was dropped
    picked = values if keep.shape[0] == values.numel() else values.nz[keep.tolist()]
    return ca.jtimes(acc.nz[at.tolist()], acc, picked, True)


def _balanced_columns(to: NDArray[np.intp], size: int, parts: int) -> NDArray[np.intp]:
    """Bounds of ``parts`` ranges of the columns of the (``size``, ``size``) sum of the terms
    going to the column-major entries ``to`` (:func:`_destinations`) with about as many terms
    each: 0, ..., size."""
    per_column = np.bincount(to // size, minlength=size)
    cum = np.cumsum(per_column)
    cuts = np.searchsorted(cum, cum[-1] * np.arange(1, parts) / parts) + 1
    bounds = np.concatenate([[0], np.minimum(cuts, size), [size]])
    # not np.unique: NumPy's asks whether the array is masked, importing numpy.ma (19 ms)
    return np.array(sorted(set(bounds.tolist())), dtype=bounds.dtype)


def _weighted(terms: Sequence[_Term], args: Sequence[Any]) -> Any:
    """The weighted values of every family (``args``: its values (nnz, m) and weights, m or
    1 of them, in turn; SX or MX; no weights, None, for values weighted already), each
    family's followed by the mirrors of its strict lower half: the terms
    :func:`_scatter_matrix` places."""
    entries = []
    for k, (grow, _, n_weights, off) in enumerate(terms):
        m, nnz = grow.shape
        vals, w = args[2 * k], args[2 * k + 1]
        if n_weights:
            rep = ca.repmat(w.T if n_weights == m else w, nnz, 1 if n_weights == m else m)
            vals = vals * rep
        weighted = ca.vec(vals)  # column-major: instance t, entry r at t * nnz + r
        entries.append(weighted)
        if off.size:
            entries.append(weighted[off.tolist()])
    return ca.vertcat(*entries)


def _destinations(
    terms: Sequence[_Term],
    nz_total: int,
    select: NDArray[np.intp] | None,
    nx: int,
) -> tuple[NDArray[np.intp], NDArray[np.intp], int, int]:
    """Where the terms of :func:`_weighted` (:data:`_Term`) go in x's Hessian (nx, nx)
    through ``select``, or in the blocks' Hessian (``nz_total``, ``nz_total``) without it:
    each kept term's entry (column-major) and the term's index, in the terms' order; that
    size, and the number of terms."""
    targets: list[NDArray[np.intp]] = []
    for grow, gcol, _, off in terms:
        targets.append((gcol * nz_total + grow).ravel())  # column-major, matching vec(vals)
        if off.size:  # and the mirror of the strict lower half
            targets.append((grow * nz_total + gcol).ravel()[off])
    target = np.concatenate(targets)
    if select is not None:
        # every block entry is one variable or a constant: straight into x's Hessian (the
        # products with J would only pick entries), without the blocks' own Hessian
        row, col = select[target % nz_total], select[target // nz_total]
        keep = np.flatnonzero((row >= 0) & (col >= 0))
        return col[keep] * nx + row[keep], keep, nx, int(target.shape[0])
    return target, np.arange(target.shape[0]), nz_total, int(target.shape[0])


def _scatter_matrix(to: NDArray[np.intp], keep: NDArray[np.intp], size: int, n_terms: int) -> ca.DM:
    """The 0/1 matrix whose product with the terms sums each into its entry, in order
    (:func:`_destinations`): (size², terms), one entry per kept term."""
    return ca.DM(ca.Sparsity.triplet(size * size, n_terms, to.tolist(), keep.tolist()), 1.0)


def _selection(jac: Any) -> NDArray[np.intp] | None:
    """For ∂vec(blocks)/∂x (SX) a constant 0/1 matrix with at most one 1 per row (each block
    entry one variable or a constant), the variable of each entry (-1: a constant); else
    None."""
    if not jac.is_constant():
        return None
    dm = ca.DM(jac)
    rows, cols = (np.asarray(v, dtype=np.intp) for v in dm.sparsity().get_triplet())
    vals = np.asarray(dm.nonzeros(), dtype=float)
    if np.any(vals != 1.0) or np.bincount(rows, minlength=1).max() > 1:  # an entry twice
        return None
    out = np.full(int(jac.shape[0]), -1, dtype=np.intp)
    out[rows] = cols
    return out
