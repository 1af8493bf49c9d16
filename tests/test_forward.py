"""The forward model: NLP energies and derivatives, equilibria against independent references,
invariances, constraints, stability, continuation and failure reporting."""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np
import pytest
from scipy.constants import mu_0
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from magchain.models.base import pack_params
from magchain.models.factory import build_model
from magchain.results import Equilibrium, equilibrium_json, updated
from magchain.robots import BallChain
from magchain.scene import Base, Environment, Gravity, Magnet, UniformField
from magchain.scenes.solvers import solver_for
from magchain.solve.continuation import ContinuationOptions, continue_to, solve_path
from magchain.solve.forward import ForwardSolver, SolverOptions

X = np.array([1.0, 0.0, 0.0])


def _field(strength: float, angle_deg: float, base: Base | None = None, **env) -> np.ndarray:
    """Parameters for a uniform field at ``angle_deg`` from +x in the xy plane."""
    a = math.radians(angle_deg)
    field = UniformField(strength, (math.cos(a), math.sin(a), 0.0))
    return pack_params(base or Base(), Environment(field=field, **env))


def _angle(v: np.ndarray) -> float:
    return math.atan2(v[1], v[0])


def _pair_distances(positions: np.ndarray) -> dict[tuple[int, int], float]:
    n = positions.shape[0]
    return {
        (i, j): float(np.linalg.norm(positions[j] - positions[i]))
        for i in range(n)
        for j in range(i + 2, n)
    }


# -- two spheres against a brute-force minimum ----------------------------------------------


def _two_sphere_minimum(robot, field: np.ndarray, g: np.ndarray) -> tuple[float, float, float]:
    """Ball 2 rolling on clamped ball 1 (dipole +x at the origin), in-plane field and gravity.

    Plain formulas: α is the polar angle of ball 2's centre, β of its dipole; the catheter keeps
    ball 2 in front of the base plane, |α| <= π/2. Returns (α, β, energy in J).
    """
    d, m, mass = robot.sphere_diameter, robot.sphere_moment, robot.sphere_mass
    km = mu_0 / (4.0 * math.pi)
    ei = robot.skin_bending_stiffness

    def energy(a, b):
        dipole = km * m * m / d**3 * (np.cos(b) - 3.0 * np.cos(a) * np.cos(b - a))
        external = -m * (field[0] * (1.0 + np.cos(b)) + field[1] * np.sin(b))
        skin = ei / d * np.abs(a) * np.tan(np.abs(a) / 2.0)
        weight = -mass * d * (g[0] * np.cos(a) + g[1] * np.sin(a))
        return dipole + external + skin + weight

    a, b = np.meshgrid(
        np.linspace(-math.pi / 2, math.pi / 2, 361), np.linspace(-math.pi, math.pi, 721)
    )
    k = np.unravel_index(np.argmin(energy(a, b)), a.shape)
    best = minimize(
        lambda v: energy(v[0], v[1]),
        [a[k], b[k]],
        method="Nelder-Mead",
        bounds=[(-math.pi / 2, math.pi / 2), (None, None)],
        options={"xatol": 1e-10, "fatol": 1e-15, "maxiter": 5000},
    )
    return float(best.x[0]), float(best.x[1]), float(best.fun)


_VALIDATION_MOMENT = 0.0176  # A m^2, an N42 sphere of 3.175 mm


@pytest.mark.parametrize(
    ("moment", "skin", "mass", "strength", "angle_deg", "g"),
    [
        (_VALIDATION_MOMENT, False, 0.0, 0.04, 60.0, (0.0, 0.0)),
        (_VALIDATION_MOMENT, False, 0.0, 0.01, 120.0, (0.0, 0.0)),
        (_VALIDATION_MOMENT, False, 0.0, 0.1, 175.0, (0.0, 0.0)),
        (_VALIDATION_MOMENT, True, 0.0, 0.02, 70.0, (0.0, 0.0)),
        (_VALIDATION_MOMENT, True, 0.0, 0.05, 150.0, (0.0, 0.0)),
        # weakly magnetized heavy balls: gravity wins
        (2e-4, True, 0.13e-3, 0.001, 30.0, (0.0, -9.81)),
        # pointing up (gravity tilted to -y), ball 2 falls until the base plane holds it
        (1e-4, False, 0.13e-3, 0.001, -60.0, (-9.81, -2.0)),
    ],
    ids=[
        "bare-60deg",
        "bare-weak-120deg",
        "bare-strong-175deg",
        "skin-70deg",
        "skin-150deg",
        "weak-sag",
        "weak-catheter",
    ],
)
def test_two_spheres_match_brute_force(moment, skin, mass, strength, angle_deg, g):
    extra = {"skin_youngs_modulus": 42.7e3, "skin_thickness": 0.3e-3} if skin else {}
    robot = BallChain(2, 3.175e-3, moment, sphere_mass=mass, **extra)
    a_rad = math.radians(angle_deg)
    field = strength * np.array([math.cos(a_rad), math.sin(a_rad)])
    alpha, beta, energy = _two_sphere_minimum(robot, field, np.asarray(g))
    eq = solver_for(robot).solve(_field(strength, angle_deg, gravity=Gravity((*g, 0.0))))
    assert eq.success and eq.stable
    np.testing.assert_allclose(eq.positions[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(eq.dipoles[:, 2], 0.0, atol=1e-12)
    assert _angle(eq.positions[1]) == pytest.approx(alpha, abs=1e-6)
    dbeta = (_angle(eq.dipoles[1]) - beta + math.pi) % (2 * math.pi) - math.pi
    assert abs(dbeta) < 1e-6
    assert eq.energy["total"] == pytest.approx(energy, rel=1e-10)


def test_two_bare_spheres_turn_the_dipole_twice_as_far_as_the_centre():
    """Closed form: for ball 2 on clamped ball 1 in any in-plane field, ∂U/∂α = 0 gives
    sin(β − 2α) = 0, i.e. β = 2α on the minimum."""
    robot = BallChain(2, 3.175e-3, _VALIDATION_MOMENT)
    for strength, angle in ((0.005, 40.0), (0.05, 100.0), (0.5, 160.0)):
        eq = solver_for(robot).solve(_field(strength, angle))
        assert _angle(eq.dipoles[1]) == pytest.approx(2.0 * _angle(eq.positions[1]), abs=1e-7)


# -- energies and derivatives of the NLP ------------------------------------------------------


def test_straight_chain_energy_terms_match_hand_values(chain_factory):
    n, mass, b = 5, 0.2e-3, 0.03
    robot = chain_factory(n, skin=True, mass=mass)
    d, m = robot.sphere_diameter, robot.sphere_moment
    e0 = mu_0 / (4 * math.pi) * m * m / d**3
    solver = solver_for(robot)
    # field at 60 deg, gravity along the chain towards its base
    p = _field(b, 60.0, gravity=Gravity((-9.81, 0.0, 0.0)))
    energy = solver.evaluate(solver.initial(p), p)["energy"]
    hand = {
        "chain": -2.0 * e0 * sum((n - k) / k**3 for k in range(1, n)),
        "external": -n * m * b * 0.5,
        "skin": 0.0,
        "gravity": mass * 9.81 * d * n * (n - 1) / 2,
    }
    for key, value in hand.items():
        assert energy[key] == pytest.approx(value, rel=1e-12, abs=1e-18)
    assert energy["total"] == pytest.approx(sum(hand.values()), rel=1e-12)


def test_magnet_on_the_axis_energy_matches_hand_value(chain_factory):
    n, moment, dist = 4, 20.0, 0.05
    robot = chain_factory(n)
    d, m = robot.sphere_diameter, robot.sphere_moment
    magnet = Magnet(0.01, 0.01, moment, (dist, 0.0, 0.0), (1.0, 0.0, 0.0))
    solver = solver_for(robot)
    p = pack_params(Base(), Environment(magnet=magnet))
    energy = solver.evaluate(solver.initial(p), p)["energy"]
    # on the axis of a dipole M the field is 2 (mu0/4pi) M / r^3 along M
    expected = -sum(m * 2e-7 * moment / (dist - k * d) ** 3 for k in range(n))
    assert energy["external"] == pytest.approx(expected, rel=1e-8)


def test_bent_chain_skin_and_chain_energy_match_hand_values(chain_factory):
    robot = chain_factory(3, skin=True)
    d, m = robot.sphere_diameter, robot.sphere_moment
    e0 = mu_0 / (4 * math.pi) * m * m / d**3
    solver = solver_for(robot)
    p = pack_params(Base(), Environment())
    # an L: sphere 2 on the axis, sphere 3 beside it; every dipole +x
    x = np.concatenate([[1.0, 0.0, 0.0, 1.0, 1.0, 0.0], np.tile(X, 2)])
    energy = solver.evaluate(x, p)["energy"]
    # one 90 deg bend: (E I / d) * theta tan(theta/2) = (E I / d) * pi/2
    assert energy["skin"] == pytest.approx(
        robot.skin_bending_stiffness / d * math.pi / 2, rel=1e-12
    )
    # head-to-tail -2, side by side +1, diagonal (1 - 3/2)/2^1.5
    assert energy["chain"] == pytest.approx(e0 * (-2.0 + 1.0 - 0.5 / 2**1.5), rel=1e-12)


def test_nlp_derivatives_are_finite_at_the_straight_chain(validation_robot, rng):
    """Every solve starts straight, where the bend angle's |a×b| has no derivative."""
    model = build_model(validation_robot)
    magnet = Magnet.from_remanence(76.2e-3, 38.1e-3, 1.48, (0.2, 0.0, -0.2), (1.0, 0.0, 0.0))
    env = Environment(field=UniformField(0.01, (0.0, 0.6, 0.8)), magnet=magnet, gravity=Gravity())
    p = pack_params(Base(), env)
    x0 = model.initial(p)
    lam = ca.SX.sym("lam", model.g.numel())
    grad = ca.Function("grad", [model.x, model.p], [ca.gradient(model.objective, model.x)])
    kkt = ca.Function(
        "kkt",
        [model.x, model.p, lam],
        [
            ca.hessian(model.objective, model.x)[0],
            ca.hessian(model.objective + ca.dot(lam, model.g), model.x)[0],
            ca.jacobian(model.g, model.x),
        ],
    )
    skin_hess = ca.Function(
        "skin", [model.x, model.p], [ca.hessian(model.terms["skin"], model.x)[0]]
    )
    g0 = np.asarray(grad(x0, p)).ravel()
    h_obj, h_lag, jac = (np.asarray(v) for v in kkt(x0, p, rng.normal(size=model.g.numel())))
    for name, v in {"gradient": g0, "hessian": h_obj, "lagrangian": h_lag, "jacobian": jac}.items():
        assert np.all(np.isfinite(v)), name
    # the exact Hessian agrees with central differences of the gradient
    step = 1e-6
    fd = np.column_stack(
        [
            (np.asarray(grad(x0 + step * e, p)) - np.asarray(grad(x0 - step * e, p))).ravel()
            / (2 * step)
            for e in np.eye(model.nx)
        ]
    )
    assert np.max(np.abs(fd - h_obj)) < 1e-6 * np.max(np.abs(h_obj))
    # the skin resists bending at straight: its Hessian is positive semidefinite and non-zero
    w = np.linalg.eigvalsh(np.asarray(skin_hess(x0, p)))
    assert w.min() > -1e-12 and w.max() > 1e-3


# -- invariances --------------------------------------------------------------------------------


def test_global_rotation_rotates_the_shape(chain_factory):
    """Uniform field, no gravity: rotating base and field together rotates the equilibrium."""
    robot = chain_factory(6, skin=True)
    solver = solver_for(robot)
    eq = solver.solve(_field(0.02, 70.0))
    rot = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    shift = np.array([0.01, -0.02, 0.005])
    base = Base(position=tuple(shift), direction=tuple(rot @ X))
    field = UniformField(
        0.02, tuple(rot @ [math.cos(math.radians(70.0)), math.sin(math.radians(70.0)), 0.0])
    )
    turned = solver.solve(pack_params(base, Environment(field=field)))
    # the reference shape is really bent, so the check is not about a straight chain
    assert np.linalg.norm(eq.tip[1:]) > 5e-3
    for e in (eq, turned):
        assert e.success and e.stable
    d = robot.sphere_diameter
    np.testing.assert_allclose(turned.positions, eq.positions @ rot.T + shift, atol=1e-9 * d)
    np.testing.assert_allclose(turned.dipoles, eq.dipoles @ rot.T, atol=1e-9)
    np.testing.assert_allclose(turned.tip, rot @ eq.tip + shift, atol=1e-9 * d)
    for key, value in eq.energy.items():
        assert turned.energy[key] == pytest.approx(value, rel=1e-9, abs=1e-15)


def test_sphere_spin_is_not_a_degree_of_freedom(chain_factory, reference_energy):
    """A sphere's spin about its dipole changes no energy, so the model must not carry it: the
    NLP has exactly the 4(n − 1) degrees of freedom of positions on contact and dipole
    directions, and a generic equilibrium has no zero-curvature (spin) mode."""
    n = 5
    robot = chain_factory(n, skin=True)
    model = build_model(robot)
    assert model.nx - model.n_eq == 4 * (n - 1)
    solver = solver_for(robot)
    p = _field(0.02, 50.0)
    eq = solver.solve(p)
    assert eq.success and eq.stable
    jac = ca.Function("j", [model.x, model.p], [ca.jacobian(model.g, model.x)])
    eq_rows = np.asarray(jac(eq.x, p))[: model.n_eq]
    assert np.linalg.matrix_rank(eq_rows) == model.n_eq
    assert eq.min_eigenvalue > 1e-4
    # the energy depends on dipole directions only: any body spin gives the same reference
    env = Environment(
        field=UniformField(0.02, (math.cos(math.radians(50.0)), math.sin(math.radians(50.0)), 0.0))
    )
    ref = reference_energy(robot, Base(), env, eq.positions, eq.dipoles)
    for key, value in eq.energy.items():
        assert ref[key] == pytest.approx(value, rel=1e-9, abs=1e-15)


# -- gravity ------------------------------------------------------------------------------------


@pytest.mark.parametrize("g", [(0.0, 0.0, -9.81), (0.0, 9.81, 0.0)], ids=["down", "sideways"])
def test_gravity_sags_the_chain_along_g(validation_robot, g):
    solver = solver_for(validation_robot)
    eq = solver.solve(pack_params(Base(), Environment(gravity=Gravity(g))))
    assert eq.success and eq.stable
    ghat = np.asarray(g) / 9.81
    side = np.cross(X, ghat)
    sag = eq.positions @ ghat
    # every sphere sags further than the one before it, towards g, and none leaves the plane
    assert np.all(np.diff(sag) > 0.0)
    assert eq.tip @ ghat > 3.0 * validation_robot.sphere_diameter
    np.testing.assert_allclose(eq.positions @ side, 0.0, atol=1e-12)
    assert eq.energy["gravity"] < 0.0


def test_gravity_sag_grows_with_weight(chain_factory):
    light = solver_for(chain_factory(6, skin=True, mass=0.13e-3))
    heavy = solver_for(chain_factory(6, skin=True, mass=0.26e-3))
    p = pack_params(Base(), Environment(gravity=Gravity()))
    z_light, z_heavy = light.solve(p).tip[2], heavy.solve(p).tip[2]
    assert z_heavy < z_light < 0.0


# -- constraints: a tight curl --------------------------------------------------------------

# A hook the 8-sphere bare chain settles into in a 10 mT field at 165 deg, rounded to 0.1 d
_CURL_POSITIONS = [
    [0.7, 0.7, 0.0],
    [-0.2, 1.0, 0.0],
    [0.6, 1.7, 0.0],
    [-0.2, 2.3, 0.0],
    [-1.1, 2.8, 0.0],
    [-2.0, 3.2, 0.0],
    [-2.9, 3.5, 0.0],
]
_CURL_DIPOLES = [
    [0.1, 1.0, 0.0],
    [-0.6, -0.8, 0.0],
    [-0.8, 0.5, 0.0],
    [-0.9, 0.5, 0.0],
    [-0.9, 0.4, 0.0],
    [-0.9, 0.4, 0.0],
    [-0.9, 0.3, 0.0],
]


@pytest.fixture(scope="module")
def curl(chain_factory):
    robot = chain_factory(8)
    solver = solver_for(robot)
    p = _field(0.01, 165.0)
    x0 = np.concatenate([np.ravel(_CURL_POSITIONS), np.ravel(_CURL_DIPOLES)])
    return robot, solver, p, x0, solver.solve(p, x0)


def test_tight_curl_keeps_spheres_apart(curl):
    robot, solver, p, _, eq = curl
    d = robot.sphere_diameter
    assert eq.success and eq.stable
    dist = _pair_distances(eq.positions)
    assert min(dist.values()) >= d * (1.0 - 1e-7)
    touching = {k for k, v in dist.items() if v < d * (1.0 + 1e-6)}
    assert (1, 3) in touching
    # the constraint rows follow the documented order: equalities, pairs (i < j - 1), catheter
    model = solver.model
    pairs = list(dist)
    g = np.asarray(ca.Function("g", [model.x, model.p], [model.g])(eq.x, p)).ravel()
    rows = g[model.n_eq : model.n_eq + len(pairs)]
    np.testing.assert_allclose(rows, [(dist[k] / d) ** 2 - 1.0 for k in pairs], atol=1e-9)
    # each contact carries a compressive force (IPOPT's multiplier of an active lower bound < 0)
    lam = eq.lam_g[model.n_eq : model.n_eq + len(pairs)]
    for k in touching:
        assert lam[pairs.index(k)] < -1e-3


def test_tight_curl_without_the_constraint_interpenetrates(curl):
    """Drop the non-adjacent constraints: the 1/r³ attraction pulls spheres into each other."""
    robot, solver, p, _, eq = curl
    model = solver.model
    n_pairs = (robot.spheres - 1) * (robot.spheres - 2) // 2
    keep = list(range(model.n_eq)) + list(range(model.n_eq + n_pairs, model.g.numel()))
    nlp = {"x": model.x, "p": model.p, "f": model.objective, "g": model.g[keep]}
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": 60}
    free = ca.nlpsol("free", "ipopt", nlp, opts)
    sol = free(x0=eq.x, p=p, lbg=model.lbg[keep], ubg=model.ubg[keep])
    x = np.asarray(sol["x"]).ravel()
    centres = np.vstack([np.zeros(3), x[: 3 * (robot.spheres - 1)].reshape(-1, 3)])
    assert min(_pair_distances(centres).values()) < 0.9
    assert float(sol["f"]) < eq.energy["total"] / model.energy_scale - 1.0


# -- stability: the anti-parallel saddle ----------------------------------------------------


@pytest.fixture(scope="module")
def antiparallel(chain_factory):
    robot = chain_factory(6, skin=True)
    solver = solver_for(robot)
    p = _field(0.05, 180.0)
    return robot, solver, p, solver.solve(p, escape=False), solver.solve(p)


def test_antiparallel_straight_chain_is_a_detected_saddle(antiparallel):
    robot, _, _, saddle, _ = antiparallel
    n, d, m = robot.spheres, robot.sphere_diameter, robot.sphere_moment
    e0 = mu_0 / (4 * math.pi) * m * m / d**3
    assert saddle.success
    assert not saddle.stable and saddle.min_eigenvalue < -1e-3
    assert not saddle.escaped_saddle
    # it is the straight chain with every dipole along +x, against the field
    np.testing.assert_allclose(saddle.positions[:, 1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(saddle.dipoles, np.tile(X, (n, 1)), atol=1e-12)
    assert saddle.energy["chain"] == pytest.approx(
        -2.0 * e0 * sum((n - k) / k**3 for k in range(1, n)), rel=1e-9
    )
    assert saddle.energy["external"] == pytest.approx(n * m * 0.05, rel=1e-9)


def test_antiparallel_saddle_is_escaped_to_a_lower_stable_shape(antiparallel):
    robot, _, _, saddle, eq = antiparallel
    assert eq.success and eq.stable and eq.escaped_saddle
    assert eq.min_eigenvalue > 0.0
    assert eq.energy["total"] < saddle.energy["total"] - 1e-4
    assert np.max(np.linalg.norm(eq.positions[:, 1:], axis=1)) > robot.sphere_diameter
    # the free dipoles have turned towards the field
    assert np.all(eq.dipoles[1:, 0] < 0.0)


def test_axisymmetric_equilibrium_is_stable_at_every_spin_about_the_axis(antiparallel):
    """The field along the base axis: turning the escaped shape about it changes nothing."""
    _, solver, p, _, eq = antiparallel
    for angle in (0.4, 2.0, -2.9):
        rot = Rotation.from_rotvec(angle * X).as_matrix()
        x = (eq.x.reshape(-1, 3) @ rot.T).ravel()
        turned = solver.evaluate(x, p)["energy"]
        assert turned["total"] == pytest.approx(eq.energy["total"], rel=1e-12)
        verdict = solver.stability(x, p, eq.lam_g)
        assert verdict.stable
        assert verdict.min_eigenvalue == pytest.approx(eq.min_eigenvalue, rel=1e-6)


# -- continuation -------------------------------------------------------------------------------


def test_continuation_reaches_the_cold_solution_when_it_is_unique(chain_factory, rng):
    robot = chain_factory(6, skin=True)
    solver = solver_for(robot)
    angles = np.arange(0.0, 61.0, 10.0)
    path = solve_path(solver, [_field(0.02, a) for a in angles])
    cold = solver.solve(_field(0.02, 60.0))
    assert all(e.success and e.stable and not e.snap for e in path)
    assert cold.success and cold.stable
    d = robot.sphere_diameter
    np.testing.assert_allclose(path[-1].positions, cold.positions, atol=1e-7 * d)
    np.testing.assert_allclose(path[-1].dipoles, cold.dipoles, atol=1e-7)
    # and cold solves from perturbed starts agree: the equilibrium is unique near here
    for _ in range(3):
        x0 = solver.initial(_field(0.02, 60.0)) + 0.05 * rng.normal(size=solver.model.nx)
        other = solver.solve(_field(0.02, 60.0), x0)
        np.testing.assert_allclose(other.positions, cold.positions, atol=1e-7 * d)
    # the path really moved: the tip swept through more than 30 deg about the base
    sweep = _angle(path[-1].tip) - _angle(path[0].tip)
    assert sweep > math.radians(30.0)


@pytest.mark.parametrize("predict", [True, False])
def test_continuation_flags_the_snap_when_the_field_passes_the_axis(chain_factory, predict):
    """Rotating a field in the xy plane past 180°: the branch bent to +y ends there (its in-plane
    continuation is a saddle); the chain swings through to the mirror image branch, whether
    legs start from the tangent prediction or from the previous shape."""
    robot = chain_factory(4)
    solver = solver_for(robot)
    opts = ContinuationOptions(predict=predict)
    p90, p175, p185 = (_field(0.05, a) for a in (90.0, 175.0, 185.0))
    start, on_branch = solve_path(solver, [p90, p175], opts)
    assert on_branch.success and on_branch.stable and not on_branch.snap
    assert on_branch.tip[1] > 0.0
    # the branch continued to 185 deg without escape is no longer a minimum
    continued = solver.solve(p185, on_branch.x, on_branch.lam_g, escape=False)
    assert continued.success and not continued.stable and continued.tip[1] > 0.0
    snapped = continue_to(solver, p175, on_branch, p185, opts)
    assert snapped.success and snapped.stable and snapped.snap
    assert snapped.energy["total"] < continued.energy["total"]
    # it landed on the mirror image (in y) of the 175 deg shape
    mirror = np.diag([1.0, -1.0, 1.0])
    d = robot.sphere_diameter
    np.testing.assert_allclose(snapped.positions, on_branch.positions @ mirror, atol=1e-6 * d)
    assert snapped.energy["total"] == pytest.approx(on_branch.energy["total"], rel=1e-9)
    assert start.tip[1] > 0.0


def test_tangent_prediction_error_is_second_order(chain_factory):
    """The predicted equilibrium misses the solved one by O(step²): halving the turn of the
    field divides the error by about four, and the prediction beats the previous shape."""
    robot = chain_factory(8, skin=True)
    solver = solver_for(robot)
    p0 = _field(0.02, 30.0)
    eq = solver.solve(p0)
    errors = []
    for step in (8.0, 4.0, 2.0):
        p1 = _field(0.02, 30.0 + step)
        ref = solver.solve(p1)
        x_pred, _ = solver.predict(eq.x, eq.lam_g, p0, p1)
        errors.append(float(np.max(np.abs(x_pred - ref.x))))
        assert errors[-1] < 0.1 * float(np.max(np.abs(eq.x - ref.x)))
    ratios = [a / b for a, b in itertools.pairwise(errors)]
    assert all(3.0 < r < 5.0 for r in ratios), ratios


def test_continuation_with_and_without_prediction_agree(chain_factory):
    """A long chain turned by a field: both continuations end on the same shape (to the
    Newton tolerance), and the predicted one needs fewer solves."""
    robot = chain_factory(20, skin=True)
    solver = solver_for(robot)
    params = [_field(0.01, a) for a in (20.0, 40.0, 60.0)]
    on = solve_path(solver, params)
    off = solve_path(solver, params, ContinuationOptions(predict=False))
    d = robot.sphere_diameter
    for a, b in zip(on, off, strict=True):
        assert a.success and b.success and a.stable and b.stable and not (a.snap or b.snap)
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-9 * d)
    assert sum(e.substeps for e in on[1:]) < sum(e.substeps for e in off[1:])


# -- failure -------------------------------------------------------------------------------------


def test_non_converging_solve_is_reported_not_raised(chain_factory):
    robot = chain_factory(6, skin=True)
    solver = ForwardSolver(build_model(robot), SolverOptions(max_iter=2))
    eq = solver.solve(_field(0.05, 120.0))
    assert not eq.success
    assert eq.status == "Maximum_Iterations_Exceeded"
    assert not eq.stable
    out = equilibrium_json(eq)
    assert out["success"] is False and out["status"] == "Maximum_Iterations_Exceeded"
    assert np.all(np.isfinite(eq.positions))


def test_solve_path_stops_where_asked(chain_factory):
    robot = chain_factory(4)
    solver = solver_for(robot)
    params = [_field(0.01, a) for a in (10.0, 20.0, 30.0, 40.0)]
    seen = []
    out = solve_path(solver, params, until=lambda i, eq: seen.append(i) or i == 1)
    assert len(out) == 2 and seen == [0, 1]
    full = solve_path(solver, params)
    np.testing.assert_allclose(out[1].positions, full[1].positions, atol=1e-12)


def test_updated_is_dataclasses_replace_and_refuses_unknown_fields():
    import dataclasses

    eq = Equilibrium(
        positions=np.zeros((2, 3)),
        dipoles=np.eye(3)[:2],
        tip=np.ones(3),
        energy={"total": 1.0},
        success=True,
        status="Newton_Converged",
        iterations=3,
        solve_time_s=0.1,
        stable=True,
        min_eigenvalue=2.0,
        x=np.arange(4.0),
        lam_g=np.zeros(2),
        extra={"codegen": "compiled"},
    )
    changes = {"snap": True, "substeps": 4, "min_eigenvalue": float("nan")}
    got, want = updated(eq, **changes), dataclasses.replace(eq, **changes)
    assert type(got) is Equilibrium and got is not eq
    for f in dataclasses.fields(Equilibrium):
        a, b = getattr(got, f.name), getattr(want, f.name)
        assert a is b or a == b or (a != a and b != b), f.name
    assert eq.snap is False and eq.substeps == 1  # the original is untouched
    with pytest.raises(TypeError, match="no field snapped"):
        updated(eq, snapped=True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.snap = False
