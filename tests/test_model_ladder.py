"""The model ladder: the exact cylinder field, the rung grammar, and each rung against the
reference (exact field, all pairs) — errors shrink toward it, the planar rung is exact on planar
scenes and its stability is judged in 3-D."""

from __future__ import annotations

import itertools
import math

import casadi as ca
import magpylib as magpy
import numpy as np
import pytest
from scipy.constants import mu_0
from scipy.spatial.transform import Rotation

from magchain.errors import InputError
from magchain.models.ball_chain import (
    ChainRung,
    energy_gradients,
    external_gradient,
    symmetry_plane,
)
from magchain.models.base import pack_params
from magchain.models.factory import build_model
from magchain.physics.cylinder import (
    cylinder_field,
    cylinder_field_and_gradient,
    dipole_error,
    dipole_field_and_gradient,
    unit_axial_field,
    unit_axial_field_numpy,
)
from magchain.physics.dipole import cylinder_moment, dipole_field
from magchain.physics.elliptic import CEL_TOL, cel
from magchain.physics.native import native_field
from magchain.robots import BallChain
from magchain.scene import Base, Environment, Gravity, Magnet, UniformField
from magchain.scenes.ladder import RESAMPLE_TOL, exact_sampler, rung_solver
from magchain.solve.continuation import continue_to
from magchain.solve.toolchain import compiler

D_MAG, L_MAG, BR_MAG = 76.2e-3, 38.1e-3, 1.48  # the validation experiment's N52 magnet


# -- the exact cylinder field ----------------------------------------------------------------
def _biot_savart_cylinder(points, diameter, length, remanence, n_z=96, n_phi=192):
    """B of an axially magnetized cylinder (axis z, centred at 0) as the field of its surface
    current sheet K = Br/μ0 (A/m), by Gauss-Legendre quadrature in z and the trapezoid rule in φ:
    independent of magpylib and of the closed form."""
    r0 = diameter / 2.0
    k_sheet = remanence / mu_0
    zg, wz = np.polynomial.legendre.leggauss(n_z)
    zs = 0.5 * length * zg
    wz = 0.5 * length * wz
    phi = np.linspace(0.0, 2.0 * np.pi, n_phi, endpoint=False)
    wphi = 2.0 * np.pi / n_phi
    out = []
    for q in np.atleast_2d(points):
        src = np.stack(
            np.broadcast_arrays(r0 * np.cos(phi)[None, :], r0 * np.sin(phi)[None, :], zs[:, None]),
            axis=-1,
        )
        tangent = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=-1)[None]
        rel = q - src
        dist = np.linalg.norm(rel, axis=-1, keepdims=True)
        integrand = np.cross(tangent, rel) / dist**3
        w = (wz[:, None] * wphi * r0)[..., None]
        out.append(mu_0 / (4.0 * np.pi) * k_sheet * np.sum(w * integrand, axis=(0, 1)))
    return np.array(out)


def test_cylinder_field_matches_independent_biot_savart_integration():
    pts = np.array([[0.0, 0.0, 0.06], [0.05, 0.0, 0.03], [0.08, 0.02, -0.01], [0.03, -0.04, 0.0]])
    ours = cylinder_field(pts, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1))
    ref = _biot_savart_cylinder(pts, D_MAG, L_MAG, BR_MAG)
    np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=1e-9)


def test_cylinder_field_on_axis_closed_form():
    z = np.array([0.03, 0.05, 0.1, 0.3])
    a, h = D_MAG / 2.0, L_MAG / 2.0
    bz = BR_MAG / 2.0 * ((z + h) / np.hypot(z + h, a) - (z - h) / np.hypot(z - h, a))
    pts = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    ours = cylinder_field(pts, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1))
    np.testing.assert_allclose(ours[:, 2], bz, rtol=1e-12)
    np.testing.assert_allclose(ours[:, :2], 0.0, atol=1e-15)


def test_cylinder_field_pose_matches_magpylib_object(rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    centre = np.array([0.02, -0.01, 0.05])
    pts = centre + 0.15 * rng.normal(size=(30, 3))
    rot = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])[0]
    magnet = magpy.magnet.Cylinder(
        polarization=(0, 0, BR_MAG), dimension=(D_MAG, L_MAG), position=centre, orientation=rot
    )
    ours = cylinder_field(pts, D_MAG, L_MAG, BR_MAG, centre, axis)
    np.testing.assert_allclose(ours, magnet.getB(pts), rtol=1e-10, atol=1e-14)


def test_both_backends_of_the_closed_form_agree_to_round_off(rng, monkeypatch):
    """magchain's own evaluation of the closed form against magpylib's kernel: inside the
    magnet, on its axis, on the cylinder through its rim and in its end planes included."""
    from magpylib.core import magnet_cylinder_axial_Bfield

    n = 4000
    z0 = np.full(n, L_MAG / D_MAG)  # half length in radii
    r = np.abs(rng.normal(size=n)) * 3.0
    z = rng.normal(size=n) * 2.0
    r[:200] = 0.0
    r[200:400] = 1.0
    z[400:600] = z0[0] * rng.choice([-1.0, 1.0], 200)
    z[200:600] = np.where(np.abs(np.abs(z[200:600]) - z0[0]) < 1e-3, z[200:600] + 0.01, z[200:600])
    b_r, b_z = unit_axial_field(z0, r, z)
    ref = magnet_cylinder_axial_Bfield(z0, r, z)
    scale = np.hypot(ref[0], ref[2])
    np.testing.assert_allclose(b_r, ref[0], rtol=0, atol=1e-13 * scale.max())
    assert np.max(np.hypot(b_r - ref[0], b_z - ref[2]) / scale) < 1e-12
    pts = 0.1 * rng.normal(size=(30, 3))
    ours = cylinder_field(pts, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0.6, 0.0, 0.8))
    monkeypatch.setenv("MAGCHAIN_FIELD", "magpylib")
    theirs = cylinder_field(pts, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0.6, 0.0, 0.8))
    assert not np.array_equal(ours, theirs)  # the environment did switch the backend
    np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-16)


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_the_compiled_cylinder_field_is_numpys_to_the_last_bit(rng, monkeypatch):
    """axial.c against the NumPy closed form: every value equal (NaN where NumPy has NaN, on the
    edge circles), on the axis, on the rim's cylinder, in the end planes, inside and far off,
    for the unit cylinder and for a magnet at a pose; with the compile policy off NumPy
    evaluates."""
    n = 3000
    z0 = np.full(n, L_MAG / D_MAG)
    r = np.abs(rng.normal(size=n)) * 3.0
    z = rng.normal(size=n) * 2.0
    r[:100], r[100:200], z[200:300] = 0.0, 1.0, z0[0]
    r[300:310], z[300:310] = 1.0, z0[0]  # the edge circle: NaN
    r[310:400] = 1e3 * r[310:400] + 10.0  # far off
    monkeypatch.setenv("MAGCHAIN_COMPILE", "on")
    native = native_field()
    assert native is not None
    with np.errstate(all="ignore"):  # NumPy's warnings at the edge circles
        want = unit_axial_field_numpy(z0, r, z)
    got = native.unit_axial(z0, r, z, CEL_TOL)
    for g, w in zip(got, want, strict=True):
        assert np.array_equal(g, w, equal_nan=True)
    assert np.isnan(got[0][300:310]).all() and np.isfinite(got[0][:300]).all()
    centre, axis = np.array([0.3, -0.05, 0.1]), np.array([0.6, 0.0, 0.8])
    pts = centre + 0.1 * rng.normal(size=(500, 3))
    pts[:50] = centre + np.outer(rng.normal(size=50), axis)  # on the axis
    pts[50:100] = centre + 0.01 * rng.normal(size=(50, 3))  # inside
    args = (pts, D_MAG, L_MAG, BR_MAG, centre, axis)
    compiled = cylinder_field(*args), cylinder_field_and_gradient(*args)
    monkeypatch.setenv("MAGCHAIN_COMPILE", "off")
    assert native_field() is None
    numpy = cylinder_field(*args), cylinder_field_and_gradient(*args)
    assert np.array_equal(compiled[0], numpy[0])
    assert all(np.array_equal(c, w) for c, w in zip(compiled[1], numpy[1], strict=True))


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_the_compiled_dipole_field_and_gradient_are_numpys_to_the_last_bit(rng, monkeypatch):
    """axial.c's point dipole against the NumPy expressions: field and gradient equal to the
    last bit at observers near and far (1 mm to 1 m), for moments of 0.1 to 1e3 A m², and for
    one observer; with the compile policy off NumPy evaluates."""
    cases = []
    for k in range(40):
        n = 1 if k == 0 else 25
        pts = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3.0, 0.0)
        cases.append((pts, rng.normal(size=3) * 0.1, rng.normal(size=3) * 10.0 ** (k % 5 - 1)))
    monkeypatch.setenv("MAGCHAIN_COMPILE", "on")
    assert native_field() is not None
    compiled = [dipole_field_and_gradient(*c) for c in cases]
    monkeypatch.setenv("MAGCHAIN_COMPILE", "off")
    assert native_field() is None
    for c, (b, g) in zip(cases, compiled, strict=True):
        b_np, g_np = dipole_field_and_gradient(*c)
        assert b.shape == b_np.shape and g.shape == g_np.shape == (c[0].shape[0], 3, 3)
        assert np.array_equal(b, b_np) and np.array_equal(g, g_np)
    pts, pos, m = cases[1]  # and the gradient is the field's: central differences
    h = 1e-6 * float(np.min(np.linalg.norm(pts - pos, axis=1)))
    for j, e in enumerate(np.eye(3)):
        fd = (dipole_field(pts + h * e - pos, m) - dipole_field(pts - h * e - pos, m)) / (2 * h)
        scale = np.max(np.abs(compiled[1][1][:, :, j]))
        np.testing.assert_allclose(compiled[1][1][:, :, j], fd, atol=1e-6 * scale)


def test_bulirsch_cel_against_closed_forms_and_carlson():
    """cel against K and E (SciPy), and for p < 0 (a principal value) against Carlson's forms:
    cel(kc, p, a, b) = a R_F(0, kc², 1) + (b − p a)/3 R_J(0, kc², 1, p)."""
    from scipy.special import ellipe, ellipk, elliprf, elliprj

    m = np.linspace(0.0, 0.999999, 60)
    kc = np.sqrt(1.0 - m)
    np.testing.assert_allclose(cel(kc, 1.0, 1.0, 1.0), ellipk(m), rtol=1e-14)
    np.testing.assert_allclose(cel(kc, 1.0, 1.0, kc**2), ellipe(m), rtol=1e-14)
    p = np.linspace(-2.0, 3.0, 60)
    p = p[p != 0.0]
    kc = np.full(p.shape, 0.3)
    ref = elliprf(0.0, kc**2, 1.0) + (0.5 - p) / 3.0 * elliprj(0.0, kc**2, 1.0, p)
    np.testing.assert_allclose(cel(kc, p, 1.0, 0.5), ref, rtol=1e-12)
    assert np.isnan(cel(0.0, 1.0, 1.0, 1.0))  # diverges at kc = 0


def test_an_unknown_field_backend_is_bad_input(monkeypatch):
    monkeypatch.setenv("MAGCHAIN_FIELD", "comsol")
    with pytest.raises(InputError, match="MAGCHAIN_FIELD"):
        exact_sampler((D_MAG, L_MAG))
    with pytest.raises(InputError, match="MAGCHAIN_FIELD"):
        cylinder_field([[0.1, 0.0, 0.0]], D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1))


def test_cylinder_tends_to_its_dipole_far_away_as_one_over_r_squared():
    m = cylinder_moment(D_MAG, L_MAG, BR_MAG)
    errs = []
    for k in (4.0, 8.0, 16.0):
        q = k * D_MAG * np.array([[np.sin(0.7), 0.0, np.cos(0.7)]])
        exact = cylinder_field(q, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1))
        dip = dipole_field(q, [0.0, 0.0, m])
        errs.append(float(np.linalg.norm(dip - exact) / np.linalg.norm(exact)))
    assert errs[2] < 1e-3
    # the first correction to the dipole is the octupole: relative error ∝ (D/r)²
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.05)
    assert errs[1] / errs[2] == pytest.approx(4.0, rel=0.05)


def test_field_gradients_are_curl_and_divergence_free_and_match_differences(rng):
    pts = np.array([[0.05, 0.01, 0.06], [0.1, -0.03, 0.02], [-0.04, 0.08, -0.05]])
    _, g = cylinder_field_and_gradient(pts, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1))
    scale = np.abs(g).max()
    np.testing.assert_allclose(np.trace(g, axis1=1, axis2=2), 0.0, atol=1e-8 * scale)
    np.testing.assert_allclose(g, np.transpose(g, (0, 2, 1)), atol=1e-8 * scale)
    h = 1e-6
    fd = np.stack(
        [
            (
                cylinder_field(pts + h * e, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1))
                - cylinder_field(pts - h * e, D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1))
            )
            / (2 * h)
            for e in np.eye(3)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-9 * scale)
    mom = np.array([3.0, -1.0, 2.0])
    bd, gd = dipole_field_and_gradient(pts, (0.0, 0.0, 0.0), mom)
    fdd = np.stack(
        [
            (dipole_field(pts + h * e, mom) - dipole_field(pts - h * e, mom)) / (2 * h)
            for e in np.eye(3)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(bd, dipole_field(pts, mom))
    np.testing.assert_allclose(gd, fdd, rtol=1e-6, atol=1e-9 * np.abs(gd).max())


def test_the_papers_two_percent_claim_fails_for_the_validation_magnet():
    """The dipole model is far off at one diameter for a flat magnet."""
    angles = np.linspace(0.0, np.pi / 2, 19)
    at = lambda k: k * D_MAG * np.column_stack([np.sin(angles), 0 * angles, np.cos(angles)])  # noqa: E731
    err_1d = dipole_error(at(1.0), D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1)).max()
    err_4d = dipole_error(at(4.0), D_MAG, L_MAG, BR_MAG, (0, 0, 0), (0, 0, 1)).max()
    assert 0.25 < err_1d < 0.35  # ~30 % on axis at one diameter, not < 2 %
    assert err_4d < 0.02


def test_exact_sampler_uses_moment_from_parameters_and_is_zero_without_a_magnet():
    mag = Magnet.from_remanence(D_MAG, L_MAG, BR_MAG, (0.2, 0.0, -0.1), (1.0, 0.0, 0.0))
    p = pack_params(Base(), Environment(magnet=mag))
    pts = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0]])
    b, _ = exact_sampler((D_MAG, L_MAG))(pts, p)
    ref = cylinder_field(pts, D_MAG, L_MAG, BR_MAG, mag.position, mag.direction)
    np.testing.assert_allclose(b, ref, rtol=1e-12)
    b0, g0 = exact_sampler((D_MAG, L_MAG))(pts, pack_params(Base(), Environment()))
    assert not np.any(b0) and not np.any(g0)


# -- the rung grammar ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("given", "canonical"),
    [
        ("full", "full"),
        ("dipole", "full"),
        ("k3-planar", "planar-k3"),
        ("noskin-exact-k2-planar", "planar-k2-exact-noskin"),
        ("gradient-nogravity", "gradient-nogravity"),
    ],
)
def test_rung_names_are_canonical(given, canonical):
    assert ChainRung.parse(given).name == canonical


@pytest.mark.parametrize(
    "bad", ["", "k0", "k", "planar-planar", "exact-uniform", "fast", "full-k2"]
)
def test_bad_rung_names_are_input_errors(bad, chain_factory):
    with pytest.raises(InputError) as err:
        build_model(chain_factory(3), bad)
    assert err.value.key == "model.fidelity"


def test_symmetry_plane_of_loads():
    base = Base()
    planar = Environment(field=UniformField(0.04, (0.0, 0.0, 1.0)), gravity=Gravity())
    assert np.allclose(np.abs(symmetry_plane(pack_params(base, planar))), [0, 0, 1])
    tilted = Environment(field=UniformField(0.04, (0.0, 1.0, 1.0)), gravity=Gravity())
    assert symmetry_plane(pack_params(base, tilted)) is None
    # without mass, gravity does not break the symmetry
    assert symmetry_plane(pack_params(base, tilted), gravity=False) is not None


# -- NumPy energy gradients (used by the error estimate) -------------------------------------
def test_numpy_energy_gradients_match_the_symbolic_model(chain_factory, rng):
    robot = chain_factory(6, skin=True, mass=1e-4)
    mag = Magnet.from_remanence(D_MAG, L_MAG, BR_MAG, (0.05, 0.02, -0.12), (0.3, 0.0, 1.0))
    env = Environment(magnet=mag, gravity=Gravity((0.0, 0.3, -9.81)))
    p = pack_params(Base(), env)
    model = build_model(robot, "full")
    x = model.initial(p) + 0.15 * rng.normal(size=model.nx)
    grad = {
        k: ca.Function("g", [model.x, model.p], [ca.gradient(v, model.x)])
        for k, v in model.terms.items()
    }
    ours = energy_gradients(robot, x, p)
    np.testing.assert_allclose(
        ours["pairs"].sum(axis=0), grad["chain"](x, p).full().ravel(), atol=1e-10
    )
    np.testing.assert_allclose(
        ours["skin"], grad["skin"](x, p).full().ravel(), rtol=1e-7, atol=1e-12
    )
    np.testing.assert_allclose(ours["gravity"], grad["gravity"](x, p).full().ravel(), atol=1e-12)
    from magchain.models.ball_chain import chain_state

    pos = chain_state(robot, x, p).positions
    b, g = dipole_field_and_gradient(pos, mag.position, mag.moment_vector)
    ext = external_gradient(robot, x, p, b, g)
    np.testing.assert_allclose(ext, grad["external"](x, p).full().ravel(), rtol=1e-8, atol=1e-10)


# -- rungs against the reference -------------------------------------------------------------
def _validation(psi_deg: float) -> tuple[BallChain, np.ndarray]:
    psi = math.radians(psi_deg)
    robot = BallChain.from_remanence(
        10, 3.175e-3, 1.32, sphere_mass=0.13e-3, skin_youngs_modulus=42.7e3, skin_thickness=0.5e-3
    )
    mag = Magnet.from_remanence(
        D_MAG,
        L_MAG,
        BR_MAG,
        (0.35 - 0.15 * math.sin(psi), 0.0, 0.15 * math.cos(psi) - 0.2),
        (1, 0, 0),
    )
    return robot, pack_params(Base(), Environment(magnet=mag, gravity=Gravity()))


def _err(a, b) -> float:
    return float(np.max(np.linalg.norm(a.positions - b.positions, axis=1)))


@pytest.fixture(scope="module")
def validation_30():
    robot, p = _validation(30.0)
    ref = rung_solver(robot, "exact", "ipopt", (D_MAG, L_MAG), resample_tol=1e-11).solve(p)
    return robot, p, ref


def test_neighbour_truncation_error_shrinks_toward_all_pairs(validation_30):
    robot, p, _ = validation_30
    full = rung_solver(robot, "full", "ipopt").solve(p)
    errs = [_err(rung_solver(robot, f"k{k}", "ipopt").solve(p), full) for k in (1, 2, 4, 8)]
    assert all(a > b for a, b in itertools.pairwise(errs))
    assert errs[0] > 1e-4 and errs[-1] < 0.2 * errs[0]
    k9 = rung_solver(robot, "k9", "ipopt").solve(p)  # k(n-1) is all pairs
    assert _err(k9, full) < 1e-9


def test_exact_rung_is_a_fixed_point_of_the_exact_field(validation_30):
    """At the exact rung's solution the exact model's gradient has no component along the
    constraints' tangent space; at the dipole solution it has."""
    robot, p, ref = validation_30
    from scipy.linalg import null_space

    from magchain.models.ball_chain import chain_state

    model = build_model(robot, "full")
    jac = ca.Function("j", [model.x, model.p], [ca.jacobian(model.g, model.x)])

    def tangential_residual(x):
        pos = chain_state(robot, x, p).positions
        b, g = exact_sampler((D_MAG, L_MAG))(pos, p)
        gr = energy_gradients(robot, x, p)
        r = gr["pairs"].sum(0) + gr["skin"] + gr["gravity"] + external_gradient(robot, x, p, b, g)
        z = null_space(jac(x, p).full()[: model.n_eq])
        return float(np.abs(z.T @ r).max()), float(np.abs(r).max())

    dip = rung_solver(robot, "full", "ipopt").solve(p)
    at_exact, scale = tangential_residual(ref.x)
    at_dipole, _ = tangential_residual(dip.x)
    assert at_exact < 1e-6 * scale
    assert at_dipole > 1e3 * at_exact
    assert ref.extra["resample_converged"]


def test_exact_prediction_starts_from_the_params_of_its_solve_not_a_new_sample(monkeypatch):
    """A continuation leg of the exact rung predicts from the parameters its start equilibrium
    was solved with (one field sample, at the loads it goes to), and lands where a prediction
    from a fresh sample at both loads does: the two start points differ by what the resampling
    left (RESAMPLE_TOL), the equilibria they converge to not at all within the tolerance."""
    robot, pa = _validation(30.0)
    pb = _validation(31.0)[1]
    solver = rung_solver(robot, "exact", magnet=(D_MAG, L_MAG))
    start = solver.solve(pa)
    assert start.success and start.extra["resample_converged"]
    kept = solver.solved_params(pa, start.x)
    assert kept is not None and solver.solved_params(pb, start.x) is None
    assert solver.solved_params(pa, start.x + 1e-9) is None
    sampled = solver.params(solver.reduced, pa, start.x)
    assert np.max(np.abs(kept - sampled)) < 1e-3 * np.max(np.abs(sampled[18:]))
    calls = []
    exact = solver.exact
    monkeypatch.setattr(solver, "exact", lambda pts, p: calls.append(1) or exact(pts, p))
    reused = solver.predict(start.x, start.lam_g, pa, pb)
    assert len(calls) == 1  # the loads it goes to only
    fresh = solver.inner.predict(
        start.x, start.lam_g, sampled, solver.params(solver.reduced, pb, start.x)
    )
    assert reused is not None and fresh is not None
    monkeypatch.setattr(solver, "exact", exact)
    ends = []
    for use in (True, False):
        if not use:
            monkeypatch.setattr(solver, "solved_params", lambda p, x: None)
        solver.solve(pa, start.x, start.lam_g)  # the same start kept
        ends.append(continue_to(solver, pa, start, pb))
    assert all(e.success and e.stable for e in ends)
    assert _err(*ends) < 1e-9
    pos = [solver.positions(x, pb) for x in (reused[0], fresh[0], start.x)]
    moved = np.max(np.linalg.norm(ends[1].positions - pos[2], axis=1))
    off = np.max(np.linalg.norm(ends[1].positions - pos[1], axis=1))
    apart = np.max(np.linalg.norm(pos[0] - pos[1], axis=1))
    assert 1e-4 < moved and 0.0 < off < 0.1 * moved  # a leg that moves it, a second-order miss
    assert apart < min(RESAMPLE_TOL, 1e-2 * off)


def test_dipole_error_shrinks_as_the_magnet_recedes():
    robot, _ = _validation(0.0)
    errs = []
    for dist in (0.12, 0.24, 0.48):
        mag = Magnet.from_remanence(D_MAG, L_MAG, BR_MAG, (0.015, 0.0, -dist), (1, 0, 0))
        # keep the field at the chain comparable: scale the moment with distance³
        mag = Magnet(D_MAG, L_MAG, mag.moment * (dist / 0.12) ** 3, mag.position, mag.direction)
        p = pack_params(Base(), Environment(magnet=mag, gravity=Gravity()))
        exact = rung_solver(robot, "exact", "ipopt", (D_MAG, L_MAG)).solve(p)
        dip = rung_solver(robot, "full", "ipopt").solve(p)
        errs.append(_err(dip, exact))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.1 * errs[0]


@pytest.mark.parametrize(("planar", "spatial"), [("planar", "full"), ("planar-exact", "exact")])
def test_planar_rung_equals_3d_rung_on_a_planar_scene(validation_30, planar, spatial):
    robot, p, _ = validation_30
    shape = (D_MAG, L_MAG)
    a = rung_solver(robot, planar, "ipopt", shape).solve(p)
    b = rung_solver(robot, spatial, "ipopt", shape).solve(p)
    assert a.success and b.success and a.stable and b.stable
    assert _err(a, b) < 1e-8
    np.testing.assert_allclose(a.energy["total"], b.energy["total"], rtol=1e-9)
    assert a.x.shape == b.x.shape  # results are in the 3-D layout
    # the 3-D multipliers of the planar solution are a valid 3-D KKT point
    assert a.min_eigenvalue == pytest.approx(b.min_eigenvalue, rel=1e-5)


def test_planar_minimum_unstable_out_of_plane_is_judged_in_3d():
    """Turn the field past anti-parallel: the chain curled toward +z is still an in-plane
    minimum at 190°, but turning it about the base axis toward the field lowers the energy."""
    robot = BallChain.from_remanence(
        8, 0.9e-3, 1.48, skin_youngs_modulus=42.7e3, skin_thickness=0.05e-3
    )

    def p_at(deg):
        a = math.radians(deg)
        return pack_params(
            Base(), Environment(field=UniformField(0.04, (math.cos(a), 0, math.sin(a))))
        )

    planar = rung_solver(robot, "planar", "ipopt")
    spatial = rung_solver(robot, "full", "ipopt")
    start = continue_to(planar, p_at(150.0), planar.solve(p_at(150.0)), p_at(178.0))
    assert start.stable and start.tip[2] > 0.0
    pl = planar.solve(p_at(190.0), start.x, start.lam_g, escape=False)
    sp = spatial.solve(p_at(190.0), start.x, start.lam_g, escape=False)
    assert pl.success and sp.success and _err(pl, sp) < 1e-8
    assert not pl.stable and not sp.stable
    assert pl.min_eigenvalue == pytest.approx(sp.min_eigenvalue, rel=1e-4)
    # the in-plane (2-D) test alone would have called it stable
    xr = planar.reduced.meta["to_reduced"](pl.x, planar.params(planar.reduced, p_at(190.0), pl.x))
    pm = planar.params(planar.reduced, p_at(190.0), pl.x)
    assert planar.inner.stability(xr, pm, pl.lam_g).stable
    # with escape the 3-D rung takes over and finds the stable shape curled toward the field
    esc = planar.solve(p_at(190.0), start.x, start.lam_g)
    assert esc.stable and esc.escaped_saddle and esc.tip[2] < 0.0
