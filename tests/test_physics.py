"""Physics kernels against hand-computed values, closed forms and magpylib."""

from __future__ import annotations

import math

import casadi as ca
import magpylib as magpy
import numpy as np
import pytest

from magchain.physics.bending import (
    bend_angle,
    bend_energy,
    bend_energy_hessian_sym,
    bend_energy_sym,
    theta_over_sin,
)
from magchain.physics.dipole import (
    KM,
    cylinder_moment,
    dipole_coupling_hessian_sym,
    dipole_coupling_sym,
    dipole_energy,
    dipole_field,
    dipole_field_sym,
    dipole_pair_energy,
    dipole_pair_energy_sym,
    sphere_moment,
)
from magchain.physics.gravity import gravity_energy
from magchain.robots import BallChain, tube_second_moment

# -- moments -----------------------------------------------------------------------------------


def test_sphere_moment_of_the_validation_spheres():
    # N42 sphere, d = 3.175 mm, Br = 1.32 T: V = pi d^3/6 = 1.67583e-8 m^3, |m| = Br V / mu0
    assert sphere_moment(3.175e-3, 1.32) == pytest.approx(1.76033e-2, rel=1e-5)


def test_cylinder_moment_of_the_validation_magnet():
    # N52 cylinder 76.2 mm x 38.1 mm, Br = 1.48 T: V = pi D^2 L/4 = 1.73750e-4 m^3
    assert cylinder_moment(76.2e-3, 38.1e-3, 1.48) == pytest.approx(204.633, rel=1e-5)


def test_moments_scale_with_volume_and_remanence():
    m = sphere_moment(1e-3, 1.0)
    assert sphere_moment(2e-3, 1.0) == pytest.approx(8.0 * m, rel=1e-14)
    assert sphere_moment(1e-3, 0.5) == pytest.approx(0.5 * m, rel=1e-14)
    c = cylinder_moment(1e-3, 1e-3, 1.0)
    assert cylinder_moment(2e-3, 1e-3, 1.0) == pytest.approx(4.0 * c, rel=1e-14)
    assert cylinder_moment(1e-3, 3e-3, 1.0) == pytest.approx(3.0 * c, rel=1e-14)


def test_skin_stiffness_of_the_validation_chain():
    # tube ID 3.175 mm, OD 3.775 mm: I = pi (OD^4 - ID^4)/64 = 4.98047e-12 m^4
    assert tube_second_moment(3.175e-3, 3.775e-3) == pytest.approx(4.98047e-12, rel=1e-5)
    chain = BallChain(10, 3.175e-3, 0.0176, skin_youngs_modulus=42.7e3, skin_thickness=0.3e-3)
    assert chain.skin_bending_stiffness == pytest.approx(42.7e3 * 4.98047e-12, rel=1e-5)
    assert BallChain(10, 3.175e-3, 0.0176).skin_bending_stiffness == 0.0


# -- dipole field ------------------------------------------------------------------------------


def test_dipole_field_on_axis_and_in_the_equatorial_plane():
    m = np.array([0.0, 0.0, 1.0])  # 1 A m^2 along z; mu0/4pi = 1e-7 T m/A
    on_axis = dipole_field([0.0, 0.0, 0.1], m)
    equator = dipole_field([0.1, 0.0, 0.0], m)
    np.testing.assert_allclose(on_axis, [0.0, 0.0, 2.0e-4], rtol=1e-8, atol=1e-18)
    np.testing.assert_allclose(equator, [0.0, 0.0, -1.0e-4], rtol=1e-8, atol=1e-18)
    assert KM == pytest.approx(1e-7, rel=1e-9)


def test_dipole_field_of_a_sphere_matches_magpylib_outside_it(rng):
    d, br = 3.175e-3, 1.32
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    centre = np.array([1e-3, 2e-3, -1e-3])
    sphere = magpy.magnet.Sphere(polarization=br * direction, diameter=d, position=centre)
    # observers between 0.55 d and 20 d from the centre, all directions
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    obs = centre + dirs * d * rng.uniform(0.55, 20.0, size=(200, 1))
    expected = sphere.getB(obs)
    got = dipole_field(obs - centre, sphere_moment(d, br) * direction)
    scale = np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.max(np.abs(got - expected) / scale) < 1e-10


def test_point_dipole_approaches_the_cylinder_magnet_as_inverse_square():
    """The cylinder's first correction to its dipole field is the octupole, relative (D/R)²."""
    dia, length, br = 76.2e-3, 38.1e-3, 1.48
    cyl = magpy.magnet.Cylinder(polarization=(0.0, 0.0, br), dimension=(dia, length))
    m = np.array([0.0, 0.0, cylinder_moment(dia, length, br)])
    theta = np.linspace(0.0, np.pi, 91)
    scaled = []
    for ratio in (4.0, 8.0, 16.0):
        obs = ratio * dia * np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], 1)
        exact = cyl.getB(obs)
        err = np.max(
            np.linalg.norm(dipole_field(obs, m) - exact, axis=1) / np.linalg.norm(exact, axis=1)
        )
        scaled.append(err * ratio**2)
    assert scaled[-1] * 16.0**-2 < 1.2e-3
    # err * (R/D)^2 tends to a constant: the dipole term is right and the next term is 1/R^2
    assert scaled[0] == pytest.approx(scaled[2], rel=0.02)
    assert 0.2 < scaled[2] < 0.3


def test_dipole_field_symbolic_matches_numpy(rng):
    r_sym, m_sym = ca.SX.sym("r", 3), ca.SX.sym("m", 3)
    f = ca.Function("b", [r_sym, m_sym], [dipole_field_sym(r_sym, m_sym)])
    for _ in range(20):
        r, m = rng.normal(size=3) * 1e-2, rng.normal(size=3)
        np.testing.assert_allclose(np.asarray(f(r, m)).ravel(), dipole_field(r, m), rtol=1e-12)


# -- dipole energy -----------------------------------------------------------------------------


def test_pair_energy_of_hand_computed_arrangements():
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    r = 0.01 * x  # 1 cm apart, 1 A m^2 each: KM m^2 / r^3 = 0.1 J
    assert dipole_pair_energy(r, x, x) == pytest.approx(-0.2, rel=1e-8)  # head to tail
    assert dipole_pair_energy(r, x, -x) == pytest.approx(0.2, rel=1e-8)  # head to head
    assert dipole_pair_energy(r, y, y) == pytest.approx(0.1, rel=1e-8)  # side by side
    assert dipole_pair_energy(r, y, -y) == pytest.approx(-0.1, rel=1e-8)  # antiparallel
    assert dipole_pair_energy(r, x, y) == pytest.approx(0.0, abs=1e-12)


def test_two_touching_validation_spheres():
    d = 3.175e-3
    m = sphere_moment(d, 1.32)
    u = np.array([1.0, 0.0, 0.0])
    # -2 (mu0/4pi) m^2 / d^3 = -1.93636e-3 J
    assert dipole_pair_energy(d * u, m * u, m * u) == pytest.approx(-1.93636e-3, rel=1e-5)


def test_pair_energy_is_symmetric_and_matches_the_field_energy(rng):
    for _ in range(20):
        r, m1, m2 = rng.normal(size=3) * 1e-2, rng.normal(size=3), rng.normal(size=3)
        e12 = dipole_pair_energy(r, m1, m2)
        assert dipole_pair_energy(-r, m2, m1) == pytest.approx(e12, rel=1e-12)
        assert dipole_energy(m1, dipole_field(-r, m2)) == pytest.approx(e12, rel=1e-12)


def test_pair_energy_symbolic_matches_numpy(rng):
    r_s, a_s, b_s = ca.SX.sym("r", 3), ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    f = ca.Function("u", [r_s, a_s, b_s], [dipole_pair_energy_sym(r_s, a_s, b_s)])
    for _ in range(20):
        r, m1, m2 = rng.normal(size=3) * 1e-2, rng.normal(size=3), rng.normal(size=3)
        assert float(f(r, m1, m2)) == pytest.approx(dipole_pair_energy(r, m1, m2), rel=1e-12)


def test_dipole_energy_in_a_uniform_field():
    assert dipole_energy([2.0, 0.0, 0.0], [0.04, 0.0, 0.0]) == pytest.approx(-0.08)
    assert dipole_energy([2.0, 0.0, 0.0], [-0.04, 0.0, 0.0]) == pytest.approx(0.08)
    assert dipole_energy([2.0, 0.0, 0.0], [0.0, 0.04, 0.0]) == pytest.approx(0.0)


# -- bending -----------------------------------------------------------------------------------

_ANGLES = [1e-7, 1e-4, 0.05, math.acos(0.99) - 1e-6, math.acos(0.99) + 1e-6, 0.5, 1.0, 2.0, 3.0]


def _links(theta: float, la: float = 1.0, lb: float = 1.0):
    a = la * np.array([1.0, 0.0, 0.0])
    b = lb * np.array([math.cos(theta), math.sin(theta), 0.0])
    return a, b


@pytest.mark.parametrize(
    ("theta", "expected"),
    [
        (math.pi / 2, math.pi / 2),
        (math.pi / 3, math.pi / (3 * math.sqrt(3))),
        (2 * math.pi / 3, 2 * math.pi / math.sqrt(3)),
    ],
    ids=["90deg", "60deg", "120deg"],
)
def test_bend_energy_hand_values(theta, expected):
    # E I / l = 2e-6 N m^2 / 1e-3 m = 2e-3 J per unit theta tan(theta/2)
    a, b = _links(theta, 2.0, 0.5)
    assert float(bend_energy(a, b, 2e-6, 1e-3)) == pytest.approx(2e-3 * expected, rel=1e-12)
    assert float(bend_angle(a, b)) == pytest.approx(theta, rel=1e-12)


@pytest.mark.parametrize("theta", _ANGLES, ids=[f"{t:.3g}" for t in _ANGLES])
def test_bend_energy_numpy_and_casadi_match_closed_form(theta):
    a_s, b_s = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    f = ca.Function("e", [a_s, b_s], [bend_energy_sym(a_s, b_s)])
    a, b = _links(theta, 1.3, 0.7)
    exact = theta * math.tan(theta / 2)
    assert float(bend_energy(a, b, 1.0, 1.0)) == pytest.approx(exact, rel=1e-11)
    assert float(f(a, b)) == pytest.approx(exact, rel=1e-11)


def test_theta_over_sin_is_continuous_at_the_series_switch():
    h = np.array([1e-2 - 1e-12, 1e-2 + 1e-12])
    left, right = theta_over_sin(h)
    assert left == pytest.approx(right, rel=1e-12)
    assert theta_over_sin(0.0) == pytest.approx(1.0, rel=1e-15)


def test_bend_energy_derivatives_at_straight_are_finite_and_correct():
    """At θ = 0: zero gradient, and the Hessian of θ²/2 (θ ≈ |a⊥ − b⊥| for unit links)."""
    a_s, b_s = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    e = bend_energy_sym(a_s, b_s)
    v = ca.vertcat(a_s, b_s)
    f = ca.Function("d", [a_s, b_s], [ca.gradient(e, v), ca.hessian(e, v)[0]])
    ex = np.array([1.0, 0.0, 0.0])
    grad, hess = (np.asarray(o) for o in f(ex, ex))
    assert np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))
    np.testing.assert_allclose(grad, 0.0, atol=1e-14)
    p = np.diag([0.0, 1.0, 1.0])
    np.testing.assert_allclose(hess, np.block([[p, -p], [-p, p]]), atol=1e-12)


def test_bend_energy_gradient_matches_finite_differences_near_straight(rng):
    a_s, b_s = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    e = bend_energy_sym(a_s, b_s)
    f = ca.Function("e", [a_s, b_s], [e, ca.gradient(e, b_s)])
    a = np.array([1.0, 0.0, 0.0])
    for theta in (1e-3, 0.1, 0.14, 0.15, 1.0):  # acos(0.99) = 0.1415: both sides of the switch
        _, b = _links(theta)
        b = b + 1e-3 * rng.normal(size=3)
        grad = np.asarray(f(a, b)[1]).ravel()
        h = 1e-6
        fd = [(float(f(a, b + h * k)[0]) - float(f(a, b - h * k)[0])) / (2 * h) for k in np.eye(3)]
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)


def test_written_bend_hessian_is_casadis_on_both_sides_of_the_switch(rng):
    """The Hessian written out (U'' ∇c∇cᵀ − U' ∇²c) equals CasADi's second derivative of the
    energy, from straight (the series branch) through θ = 3 (the exact branch), for links of
    any length; and at straight it is the θ²/2 Hessian of the test above."""
    a_s, b_s = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    v = ca.vertcat(a_s, b_s)
    written = ca.Function("w", [v], [bend_energy_hessian_sym(a_s, b_s)])
    derived = ca.Function("d", [v], [ca.hessian(bend_energy_sym(a_s, b_s), v)[0]])
    for theta in (0.0, 1e-6, 1e-3, 0.1, 0.1414, 0.1416, 0.5, 1.5, 3.0):
        for _ in range(5):
            _, b = _links(theta)
            rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # any plane, any lengths
            x = np.r_[rot @ [1.0, 0.0, 0.0] * rng.uniform(0.5, 2.0), rot @ b * rng.uniform(0.5, 2)]
            w, d = np.asarray(written(x)), np.asarray(derived(x))
            assert np.all(np.isfinite(w))
            np.testing.assert_allclose(w, d, rtol=0, atol=1e-13 * max(np.abs(d).max(), 1.0))
            assert np.array_equal(w, w.T)
    ex = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    p = np.diag([0.0, 1.0, 1.0])
    np.testing.assert_allclose(np.asarray(written(ex)), np.block([[p, -p], [-p, p]]), atol=1e-15)


def test_written_dipole_coupling_hessian_is_casadis(rng):
    """The coupling's Hessian in (r, a, b) written out equals CasADi's second derivative, with
    the a–a and b–b blocks structural zeros (the coupling is bilinear in the two dipoles)."""
    r, a, b = (ca.SX.sym(n, 3) for n in "rab")
    v = ca.vertcat(r, a, b)
    h = dipole_coupling_hessian_sym(r, a, b)
    assert h[3:6, 3:6].nnz() == 0 and h[6:9, 6:9].nnz() == 0
    written = ca.Function("w", [v], [ca.densify(h)])
    derived = ca.Function("d", [v], [ca.hessian(dipole_coupling_sym(r, a, b), v)[0]])
    for _ in range(50):
        x = np.r_[rng.normal(size=3) * rng.uniform(0.5, 5.0), rng.normal(size=6)]
        w, d = np.asarray(written(x)), np.asarray(derived(x))
        np.testing.assert_allclose(w, d, rtol=0, atol=1e-13 * np.abs(d).max())
        assert np.array_equal(w, w.T)


# -- gravity -----------------------------------------------------------------------------------


def test_gravity_energy_hand_value_and_sign():
    g = (0.0, 0.0, -9.81)
    # U = sum m g z for masses at heights z: 1 g at +1 m, 2 g at -2 m
    u = gravity_energy([1e-3, 2e-3], g, [[0.0, 0.0, 1.0], [5.0, -3.0, -2.0]])
    assert u == pytest.approx(1e-3 * 9.81 * 1.0 + 2e-3 * 9.81 * (-2.0), rel=1e-12)
    # lifting against gravity costs energy, moving sideways costs none
    masses, pos = [1e-3, 2e-3], np.zeros((2, 3))
    up = pos + np.array([0.0, 0.0, 0.1])
    lift = gravity_energy(masses, g, up) - gravity_energy(masses, g, pos)
    assert lift == pytest.approx(3e-3 * 9.81 * 0.1, rel=1e-12)
    assert gravity_energy([1e-3], g, [[4.0, -2.0, 0.0]]) == 0.0
