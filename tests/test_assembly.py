"""The Hessian assembled from the models' kernels equals the Hessian of the summed expression."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from magchain.models.assembly import (
    Family,
    constraint_jacobian,
    family_values,
    lagrangian_hessian,
)
from magchain.models.ball_chain import KERNEL_JACOBIAN_MIN_ROWS, build_ball_chain
from magchain.models.base import N_PARAMS
from magchain.physics.dipole import KM, dipole_coupling, dipole_pair_energy
from magchain.robots import BallChain

ROBOT = BallChain(
    spheres=6,
    sphere_diameter=0.9e-3,
    sphere_moment=5e-4,
    sphere_mass=3e-6,
    skin_youngs_modulus=42.7e3,
    skin_thickness=0.2e-3,
)


@pytest.mark.parametrize(
    "rung", ["full", "k2", "planar", "exact", "planar-k3-gradient-noskin", "uniform-nogravity"]
)
def test_assembled_hessian_equals_expression_hessian(rung):
    m = build_ball_chain(ROBOT, rung=rung)
    sigma = ca.SX.sym("sigma")
    lam = ca.SX.sym("lam", m.g.numel())
    assembled = m.lagrangian_hessian(sigma, lam)
    expanded = ca.hessian(sigma * m.objective + ca.dot(lam, m.g), m.x)[0]
    assert assembled.sparsity() == expanded.sparsity()
    f = ca.Function("h", [m.x, m.p, sigma, lam], [ca.densify(assembled), ca.densify(expanded)])
    rng = np.random.default_rng(1)
    p = rng.normal(size=m.p.numel()) * 1e-2
    p[3:6] = [0.6, 0.0, 0.8]  # unit base direction
    p[9:12] = [0.05, 0.02, -0.03]  # a magnet near the chain
    p[12:15] = [1.0, -2.0, 0.5]
    x = np.asarray(m.initial(p)) + 0.3 * rng.normal(size=m.nx)
    a, b = (v.full() for v in f(x, p, 1.7, rng.normal(size=m.g.numel())))
    assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))
    assert np.array_equal(a, a.T) or rung.startswith("planar")  # mirrored, not recomputed


@pytest.mark.parametrize("rung", ["full", "planar-k3", "exact"])
def test_written_kernel_hessians_equal_the_derived_ones(rung):
    """The pair and skin Hessians written out give the model the Hessian that differentiating
    the kernels gives (``written_hessians=False``), to rounding, with the same sparsity."""
    written = build_ball_chain(ROBOT, rung=rung)
    derived = build_ball_chain(ROBOT, rung=rung, written_hessians=False)
    sigma = ca.SX.sym("sigma")
    lam = ca.SX.sym("lam", written.g.numel())
    hw = written.lagrangian_hessian(sigma, lam)
    hd = ca.substitute(
        derived.lagrangian_hessian(sigma, lam),
        ca.vertcat(derived.x, derived.p),
        ca.vertcat(written.x, written.p),
    )
    assert hw.sparsity() == hd.sparsity()
    f = ca.Function("h", [written.x, written.p, sigma, lam], [ca.densify(hw), ca.densify(hd)])
    rng = np.random.default_rng(3)
    p = rng.normal(size=written.p.numel()) * 1e-2
    p[3:6] = [0.0, 0.6, 0.8]
    p[9:12] = [0.04, -0.02, 0.03]
    p[12:15] = [0.5, 1.0, -2.0]
    for _ in range(3):
        x = np.asarray(written.initial(p)) + 0.3 * rng.normal(size=written.nx)
        a, b = (v.full() for v in f(x, p, 0.9, rng.normal(size=written.g.numel())))
        assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(b))


def test_rows_appended_to_g_are_differentiated_too():
    m = build_ball_chain(ROBOT)
    extra = ca.vertcat(ca.sin(m.x[0]) * m.x[7], m.x[3] ** 3)  # e.g. a lumen's wall rows
    walled = replace(m, g=ca.vertcat(m.g, extra), lbg=np.r_[m.lbg, 0, 0], ubg=np.r_[m.ubg, 1, 1])
    sigma = ca.SX.sym("sigma")
    lam = ca.SX.sym("lam", walled.g.numel())
    want = ca.hessian(sigma * walled.objective + ca.dot(lam, walled.g), walled.x)[0]
    f = ca.Function("h", [m.x, m.p, sigma, lam], [ca.densify(walled.hessian(sigma, lam) - want)])
    rng = np.random.default_rng(4)
    p = np.r_[np.zeros(3), 1.0, 0.0, 0.0, rng.normal(size=12) * 1e-2]
    diff = f(m.initial(p) + 0.2 * rng.normal(size=m.nx), p, 1.0, rng.normal(size=lam.numel()))
    assert float(ca.mmax(ca.fabs(diff))) < 1e-9


LONG = replace(ROBOT, spheres=30)  # 340 to 493 rows: above KERNEL_JACOBIAN_MIN_ROWS


@pytest.mark.parametrize("rung", ["full", "exact", "uniform-nogravity", "k12", "planar"])
def test_the_kernel_jacobian_is_the_differentiated_one_bit_for_bit(rung):
    m = build_ball_chain(LONG, rung=rung)
    assert m.g.numel() >= KERNEL_JACOBIAN_MIN_ROWS
    kernel = m.kernel_jacobian()
    assert (kernel is None) == rung.startswith("planar")  # a plane's blocks are not variables
    got, want = m.jacobian(), ca.jacobian(m.g, m.x)
    assert got.sparsity() == want.sparsity()
    f = ca.Function("j", [m.x, m.p], [got, want])
    rng = np.random.default_rng(5)
    for _ in range(3):
        a, b = f(rng.normal(size=m.nx), rng.normal(size=m.p.numel()))
        np.testing.assert_array_equal(np.asarray(a.nonzeros()), np.asarray(b.nonzeros()))


def test_the_kernel_jacobian_keeps_appended_rows_and_short_chains_differentiate():
    m = build_ball_chain(LONG)
    extra = ca.vertcat(ca.sin(m.x[0]) * m.x[7], m.x[3] ** 3)  # e.g. a lumen's wall rows
    walled = replace(m, g=ca.vertcat(m.g, extra), lbg=np.r_[m.lbg, 0, 0], ubg=np.r_[m.ubg, 1, 1])
    got, want = walled.jacobian(), ca.jacobian(walled.g, walled.x)
    assert got.sparsity() == want.sparsity()
    f = ca.Function("j", [m.x, m.p], [got, want])
    rng = np.random.default_rng(6)
    a, b = f(rng.normal(size=m.nx), rng.normal(size=m.p.numel()))
    np.testing.assert_array_equal(np.asarray(a.nonzeros()), np.asarray(b.nonzeros()))
    short = build_ball_chain(ROBOT)
    assert short.g.numel() < KERNEL_JACOBIAN_MIN_ROWS and short.kernel_jacobian() is None


def test_constraint_jacobian_places_each_instance_gradient_in_its_row():
    # two families sharing blocks, one of them touching the constant block: rows in order
    za, zb = ca.SX.sym("za", 2), ca.SX.sym("zb", 2)
    none, shared = ca.SX.sym("none", 0), ca.SX.sym("p", 1)
    pair = ca.Function("pair", [za, zb, none, shared], [za[0] * zb[1] * shared])
    one = ca.Function("one", [za, none, shared], [za[1] ** 2])
    x = ca.SX.sym("x", 4)
    blocks = ca.horzcat(ca.vertcat(1.0, 2.0), ca.reshape(x, 2, 2))  # block 0 is constant
    fams = [Family(pair, np.array([[0, 1], [1, 2]])), Family(one, np.array([[2], [0]]))]
    got = constraint_jacobian(fams, blocks, shared, x)
    xv, pv = np.array([0.3, -1.1, 0.7, 2.5]), 1.9
    dense = np.asarray(ca.Function("j", [x, shared], [ca.densify(got)])(xv, pv))
    want = np.array(
        [
            [0.0, pv * 1.0, 0.0, 0.0],  # 1 * x1 * p: only x1 (x is column-major in blocks)
            [pv * 2.5, 0.0, 0.0, pv * 0.3],  # x0 * x3 * p
            [0.0, 0.0, 0.0, 2 * 2.5],  # x3 ** 2
            [0.0, 0.0, 0.0, 0.0],  # the constant block: no variable
        ]
    )
    np.testing.assert_allclose(dense, want, rtol=0, atol=1e-15)


def test_family_values_is_the_kernel_at_each_instance():
    za, zb = ca.SX.sym("za", 6), ca.SX.sym("zb", 6)
    none, shared = ca.SX.sym("none", 0), ca.SX.sym("p", 1)
    kernel = ca.Function(
        "pair", [za, zb, none, shared], [ca.dot(za[:3], zb[3:]) * shared + ca.sum1(zb)]
    )
    rng = np.random.default_rng(2)
    z = rng.normal(size=(6, 4))
    index = np.array([[0, 1], [2, 3], [3, 0]])
    vals = family_values(Family(kernel, index), ca.SX(ca.DM(z)), ca.SX(2.0))
    expect = [2.0 * z[:3, i] @ z[3:, j] + z[:, j].sum() for i, j in index]
    assert np.allclose(np.asarray(ca.evalf(vals)).ravel(), expect, rtol=1e-14)


def test_lagrangian_hessian_of_a_linear_family_is_empty():
    za = ca.SX.sym("za", 3)
    x = ca.SX.sym("x", 6)
    kernel = ca.Function("lin", [za, ca.SX.sym("n", 0), ca.SX.sym("p", 0)], [ca.sum1(za)])
    h = lagrangian_hessian(
        [(Family(kernel, np.array([[0], [1]])), 1.0)], ca.reshape(x, 3, 2), ca.SX(0, 1), x
    )
    assert h.shape == (6, 6) and h.nnz() == 0


def test_dipole_coupling_is_the_pair_energy_in_model_units():
    rng = np.random.default_rng(3)
    r, a, b = rng.normal(size=(3, 5, 3))
    # the pair energy is (μ0/4π) times the coupling for moments a and b
    assert np.allclose(dipole_pair_energy(r, a, b), KM * dipole_coupling(r, a, b), rtol=1e-12)


@pytest.mark.parametrize("rung", ["full", "k2", "planar-k3-gradient-noskin", "exact"])
def test_hessian_graph_calling_the_kernels_equals_the_inlined_one(rung):
    # the KKT function of a kernel model calls the mapped kernel Hessians (MX); same numbers
    # as the SX graph with them inlined, with rows appended to g and with term factors
    from magchain.fitting.parameters import factored_model
    from magchain.solve import forward

    base = build_ball_chain(ROBOT, rung=rung)
    extra = ca.vertcat(ca.sin(base.x[0]) * base.x[5], base.x[3] ** 3)
    walled = replace(base, g=ca.vertcat(base.g, extra), lbg=np.r_[base.lbg, 0, 0])
    rng = np.random.default_rng(2)
    factored = [factored_model(base)] if base.p.numel() == N_PARAMS else []
    for m in (walled, *factored):
        sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", m.g.numel())
        graph, compiled = m.hessian_function(sigma, lam)
        assert graph.is_a("MXFunction") and int(graph.n_instructions()) < 200 and not compiled
        want = ca.hessian(sigma * m.objective + ca.dot(lam, m.g), m.x)[0]
        inlined = ca.Function("h", [m.x, m.p, sigma, lam], [m.hessian(sigma, lam), want])
        p = rng.normal(size=m.p.numel()) * 1e-2
        p[3:6] = [0.6, 0.0, 0.8]
        p[12:15] = [1.0, -2.0, 0.5]
        if m.p.numel() > base.p.numel():  # the term factors away from 1
            p[-4:] = [1.3, 0.8, 1.7, 1.1]
        x = np.asarray(m.initial(p)) + 0.3 * rng.normal(size=m.nx)
        args = (x, p, 1.7, rng.normal(size=m.g.numel()))
        a = graph(*args).full()
        b, expanded = (v.full() for v in inlined(*args))
        np.testing.assert_array_equal(a, b)
        assert np.max(np.abs(a - expanded)) <= 1e-12 * np.max(np.abs(expanded))
        kkt = forward._build_functions(m, True)["kkt"]
        kkt_sx = forward._build_functions(m, False)["kkt"]
        assert kkt.is_a("MXFunction") and kkt_sx.is_a("SXFunction")
        for u, v in zip(kkt(*args), kkt_sx(*args), strict=True):
            np.testing.assert_array_equal(u.full(), v.full())


def _hessian_arguments(m, seed: int, count: int = 20):
    """``count`` random arguments (x, p, σ, λ) of ``m``'s Hessian function, x near the
    straight chain in a field across it."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=m.p.numel()) * 1e-2
    p[3:6] = [0.0, 0.6, 0.8]
    for _ in range(count):
        x = np.asarray(m.initial(p)) + 0.3 * rng.normal(size=m.nx)
        yield (x, p, 0.7, rng.normal(size=m.g.numel()))


def test_the_straight_line_sum_is_the_sparse_products_bit_for_bit(monkeypatch):
    """Up to STRAIGHT_MAX_TERMS terms the kernel Hessians are summed by SX functions (the
    columns in SCATTER_PARTS ranges of about as many terms), beyond it by the sparse product:
    the same sums in the same order, the same bits, however many functions write them."""
    from magchain.models import assembly

    m = build_ball_chain(ROBOT)
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", m.g.numel())
    straight, _ = m.hessian_function(sigma, lam)
    monkeypatch.setattr(assembly, "SCATTER_PARTS", 3)
    thirds, _ = m.hessian_function(sigma, lam)
    monkeypatch.setattr(assembly, "SCATTER_PARTS", 1)
    whole, _ = m.hessian_function(sigma, lam)
    monkeypatch.setattr(assembly, "STRAIGHT_MAX_TERMS", 0)
    product, _ = m.hessian_function(sigma, lam)

    def called(f: ca.Function) -> list[ca.Function]:
        return [g for g in f.find_functions() if g.name().startswith("hessian_scatter")]

    assert len(called(straight)) == 2 and len(called(thirds)) == 3 and len(called(whole)) == 1
    assert called(product) == []
    sizes = [int(f.n_instructions()) for f in called(straight)]
    assert max(sizes) < 0.6 * sum(sizes)  # halves of about as many terms
    for args in _hessian_arguments(m, seed=4):
        want = product(*args).full()
        for f in (straight, thirds, whole):
            np.testing.assert_array_equal(f(*args).full(), want)


def test_which_graph_a_kernel_model_gets(monkeypatch):
    from magchain.solve import codegen, forward

    small, large = build_ball_chain(ROBOT), build_ball_chain(replace(ROBOT, spheres=20))
    assert small.nx < forward.KERNEL_GRAPH_MIN_NX <= large.nx
    monkeypatch.setenv(codegen.COMPILE_ENV, "off")  # interpreted: calls only where they pay
    assert not forward.kernel_graph(small) and forward.kernel_graph(large)
    monkeypatch.setenv(codegen.COMPILE_ENV, "auto")
    monkeypatch.setenv("CC", "no-such-compiler-here")
    assert not forward.kernel_graph(small)
    monkeypatch.delenv("CC")
    if codegen.compiler() is not None:  # compiled: each kernel's code once
        assert forward.kernel_graph(small)
    assert not forward.kernel_graph(build_rod_model())  # no kernels


def build_rod_model():
    from magchain.models.rods import build_rod
    from magchain.robots import ParticleRod

    return build_rod(ParticleRod.from_remanence(5e-3, 1e-3, 1e5, 0.5), 4)


def test_beyond_the_straight_sum_the_terms_are_added_as_the_product_sums_them(monkeypatch):
    """Beyond STRAIGHT_MAX_TERMS an MX graph adds each term to its entry (CasADi's
    add-nonzeros, no sparse product left in it) instead of multiplying by the 0/1 matrix:
    the same sums in the same order, the same bits, with the base sphere's constant entries
    dropped from both."""
    from magchain.models import assembly

    m = build_ball_chain(ROBOT)
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", m.g.numel())
    monkeypatch.setattr(assembly, "STRAIGHT_MAX_TERMS", 0)
    added, _ = m.hessian_function(sigma, lam)

    def product(to, keep, n, values):
        return ca.mtimes(assembly._scatter_matrix(to, keep, math.isqrt(n), values.numel()), values)

    monkeypatch.setattr(assembly, "_added", product)
    multiplied, _ = m.hessian_function(sigma, lam)

    def ops(f: ca.Function) -> set[int]:
        return {f.instruction_MX(k).op() for k in range(f.n_instructions())}

    assert ca.OP_ADDNONZEROS in ops(added) and ca.OP_MTIMES not in ops(added)
    assert ca.OP_MTIMES in ops(multiplied)
    assert added.sparsity_out(0) == multiplied.sparsity_out(0)
    for args in _hessian_arguments(m, seed=5):
        a, b = added(*args).full(), multiplied(*args).full()
        assert a.tobytes() == b.tobytes()
