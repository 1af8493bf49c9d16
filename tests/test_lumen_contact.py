"""Wall contact in the forward solve, against references that do not use the lumen code.

- a chain (and a rod) in a straight channel pressed on a wall by a field, against the same NLP
  solved by IPOPT with the walls as plain bounds on the node positions (shape and multipliers);
- one sphere rolling on the clamped one against a wall, by hand;
- the whole robot's force and moment balance: magnet forces and torques (dipole formulas
  written here), gravity, the reported wall forces and the base's reaction from the envelope
  theorem (finite differences of the minimum energy in the base pose);
- a lumen too wide to touch gives the free shape; a field turned into a side branch carries the
  chain around the junction.
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

from magchain.lumen import Branch, Lumen
from magchain.lumen.contact import LumenStepper, reassign
from magchain.lumen.scene_solve import lumen_solver, solve_in_lumen
from magchain.models.base import pack_params
from magchain.models.factory import build_model
from magchain.physics.dipole import KM
from magchain.robots import BallChain, TipMagnetRod
from magchain.scene import Base, Environment, Gravity, Magnet, ModelSettings, Scene, UniformField
from magchain.scenes.solve import solve_scene

D = 3.175e-3
W = 5e-3
PENETRATION = 1e-9


def chain(n: int, mass: float = 0.13e-3, skin: float = 42.7e3) -> BallChain:
    return BallChain.from_remanence(
        n, D, 1.32, sphere_mass=mass, skin_youngs_modulus=skin, skin_thickness=0.3e-3
    )


def channel(width: float = W, height: float = W) -> Lumen:
    return Lumen(
        (Branch("main", [[-0.01, 0.0, 0.0], [0.06, 0.0, 0.0]]),), width=width, height=height
    )


def bounded_reference(model, p18, blocks, lo, hi):
    """IPOPT on the model without walls, the walls as bounds on the y, z components of the
    node offset blocks ``blocks`` (x[3b : 3b + 3], in model lengths). Returns (x, lam_x)."""
    nlp = {"x": model.x, "p": model.p, "f": model.objective, "g": model.g}
    solver = ca.nlpsol(
        "ref",
        "ipopt",
        nlp,
        {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12},
    )
    lbx, ubx = np.full(model.nx, -np.inf), np.full(model.nx, np.inf)
    for b in blocks:
        lbx[3 * b + 1 : 3 * b + 3] = lo
        ubx[3 * b + 1 : 3 * b + 3] = hi
    x0 = model.initial(p18)
    sol = solver(x0=x0, p=p18, lbg=model.lbg, ubg=model.ubg, lbx=lbx, ubx=ubx)
    assert solver.stats()["success"]
    return sol["x"].full().ravel(), sol["lam_x"].full().ravel()


def contact_forces(eq, n):
    out = np.zeros((n, 3))
    for c in eq.extra["contacts"]:
        out[c["sphere"]] = c["force"]
    return out


def assert_inside(lumen, eq, radius):
    clear = lumen.clearance(eq.positions[1:], radius)
    assert np.min(clear) >= -PENETRATION


def test_chain_pressed_on_a_wall_matches_bounds_reference():
    robot = chain(6)
    lumen = channel()
    env = Environment(field=UniformField(0.01, (0.0, 1.0, 0.3)), gravity=Gravity())
    scene = Scene(robot, steps=(env,), lumen=lumen)
    (eq,), _ = solve_in_lumen(scene)
    assert eq.success and eq.stable
    assert_inside(lumen, eq, D / 2)
    touching = [c["sphere"] for c in eq.extra["contacts"]]
    assert touching  # the field presses the chain on the +y wall

    model = build_model(robot)
    p18 = pack_params(scene.base, env)
    half = (0.5 * W - 0.5 * D) / D
    x, lam_x = bounded_reference(model, p18, range(robot.spheres - 1), -half, half)
    centres = x[: 3 * (robot.spheres - 1)].reshape(-1, 3) * D
    np.testing.assert_allclose(eq.positions[1:], centres, atol=1e-9)

    # wall force = -(E0/d) * multiplier of the bound, for every sphere and component
    e0 = model.energy_scale
    ref = -(e0 / D) * lam_x[: 3 * (robot.spheres - 1)].reshape(-1, 3)
    ref[:, 0] = 0.0
    got = contact_forces(eq, robot.spheres)[1:]
    np.testing.assert_allclose(got, ref, atol=1e-7 * np.max(np.abs(ref)))
    assert np.max(np.abs(ref)) > 1e-3  # a real contact, N


def test_sphere_pair_against_a_wall_by_hand():
    # sphere 2 rolls on clamped sphere 1 (dipole +x); a field along +y lifts it onto the wall
    robot = BallChain.from_remanence(2, D, 1.32)
    width = D + 2 * 0.4e-3  # the centre's free half-width: 0.4 mm
    lumen = channel(width, W)
    b = 0.2
    scene = Scene(robot, steps=(Environment(field=UniformField(b, (0.0, 1.0, 0.0))),), lumen=lumen)
    (eq,), _ = solve_in_lumen(scene)
    assert eq.success and eq.stable
    h = 0.5 * width - 0.5 * D
    p2 = np.array([np.sqrt(D**2 - h**2), h, 0.0])
    np.testing.assert_allclose(eq.positions[1], p2, atol=1e-10)

    m = robot.sphere_moment
    m1 = m * np.array([1.0, 0.0, 0.0])
    r = p2
    rn = np.linalg.norm(r)
    rh = r / rn
    b1 = KM * (3 * (m1 @ rh) * rh - m1) / rn**3  # sphere 1's field at sphere 2
    btot = b1 + np.array([0.0, b, 0.0])
    m2 = m * btot / np.linalg.norm(btot)  # sphere 2's dipole along the field it sees
    np.testing.assert_allclose(eq.dipoles[1], m2 / m, atol=1e-8)
    f = (3 * KM / rn**4) * (
        (m1 @ rh) * m2 + (m2 @ rh) * m1 + (m1 @ m2) * rh - 5 * (m1 @ rh) * (m2 @ rh) * rh
    )
    # balance in the plane: f + c * r_hat + N * (-y) = 0, c the contact force, N >= 0 the wall
    a = np.array([[rh[0], 0.0], [rh[1], -1.0]])
    _, n_wall = np.linalg.solve(a, -f[:2])
    assert n_wall > 0.0
    got = contact_forces(eq, 2)[1]
    np.testing.assert_allclose(got, [0.0, -n_wall, 0.0], atol=1e-9 * n_wall)


def _magnet_loads(positions, dipoles, moment, magnet, mass, g):
    """Force (N) and torque (N m) of the magnet (a point dipole) and gravity on every sphere."""
    mm = magnet.moment_vector
    forces, torques = [], []
    for p, u in zip(positions, dipoles, strict=True):
        mi = moment * u
        r = p - np.asarray(magnet.position)
        rn = np.linalg.norm(r)
        rh = r / rn
        f = (3 * KM / rn**4) * (
            (mm @ rh) * mi + (mi @ rh) * mm + (mm @ mi) * rh - 5 * (mm @ rh) * (mi @ rh) * rh
        )
        bext = KM * (3 * (mm @ rh) * rh - mm) / rn**3
        forces.append(f + mass * np.asarray(g))
        torques.append(np.cross(mi, bext))
    return np.array(forces), np.array(torques)


def test_whole_robot_force_and_moment_balance():
    robot = chain(6)
    lumen = channel()
    magnet = Magnet.from_remanence(76.2e-3, 38.1e-3, 1.48, (0.03, 0.09, 0.0), (0.0, 1.0, 0.0))
    env = Environment(magnet=magnet, gravity=Gravity((0.0, 0.0, -9.81)))
    base = Base((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    scene = Scene(robot, base=base, steps=(env,), lumen=lumen)
    solver, walls = lumen_solver(scene, "full")
    stepper = LumenStepper(solver, walls)
    p18 = pack_params(base, env)
    eq = stepper.first(p18)
    assert eq.success and eq.stable and eq.extra["contacts"]
    assert_inside(lumen, eq, D / 2)
    walls_f = contact_forces(eq, robot.spheres)
    fext, text = _magnet_loads(
        eq.positions, eq.dipoles, robot.sphere_moment, magnet, robot.sphere_mass, (0, 0, -9.81)
    )

    def energy(p):  # the minimum energy at other base poses, same pieces, from this shape
        out = solver.solve(walls.full(p, stepper.assignment), eq.x, eq.lam_g)
        assert out.success
        return out.energy["total"]

    eps = 1e-6
    reaction = np.zeros(3)
    torque = np.zeros(3)
    for k in range(3):
        pp, pm = p18.copy(), p18.copy()
        pp[k] += eps
        pm[k] -= eps
        reaction[k] = (energy(pp) - energy(pm)) / (2 * eps)
        ang = 1e-6
        axis = np.eye(3)[k]
        u = np.asarray(base.direction)
        pp, pm = p18.copy(), p18.copy()
        pp[3:6] = u + ang * np.cross(axis, u)
        pm[3:6] = u - ang * np.cross(axis, u)
        torque[k] = (energy(pp) - energy(pm)) / (2 * ang)
    total = fext.sum(0) + walls_f.sum(0) + reaction
    scale = np.abs(walls_f).sum() + np.abs(fext).sum()
    assert np.linalg.norm(total) < 1e-6 * scale
    arms = eq.positions - np.asarray(base.position)
    moment = np.cross(arms, fext + walls_f).sum(0) + text.sum(0) + torque
    assert np.linalg.norm(moment) < 1e-6 * scale * D


def test_wide_lumen_gives_the_free_shape():
    robot = chain(6)
    steps = (
        Environment(field=UniformField(0.02, (0.0, 0.6, 0.8)), gravity=Gravity()),
        Environment(field=UniformField(0.02, (-0.6, 0.0, 0.8)), gravity=Gravity()),
    )
    free = solve_scene(Scene(robot, steps=steps))
    wide = Lumen((Branch("main", [[-0.1, 0, 0], [0.2, 0, 0]]),), width=0.2, height=0.2)
    walled = solve_scene(Scene(robot, steps=steps, lumen=wide))
    for a, b in zip(free.steps, walled.steps, strict=True):
        assert b.success and b.extra["contacts"] == []
        np.testing.assert_allclose(b.positions, a.positions, atol=1e-9)


def test_field_turned_into_a_side_branch_carries_the_chain_round_the_junction():
    # four spheres, a side branch at 90 degrees 6.5 mm from the base; a strong field turned
    # from +x through +y: the last sphere jumps into the side branch at about 105 degrees
    robot = chain(4, mass=0.0)
    lumen = Lumen(
        (
            Branch("main", [[-0.01, 0.0, 0.0], [0.0065, 0.0, 0.0], [0.03, 0.0, 0.0]]),
            Branch("side", [[0.0065, 0.0, 0.0], [0.0065, 0.03, 0.0]]),
        ),
        width=W,
        height=W,
    )
    angles = np.radians(np.linspace(0.0, 135.0, 10))
    steps = tuple(Environment(field=UniformField(0.2, (np.cos(a), np.sin(a), 0.0))) for a in angles)
    scene = Scene(robot, steps=steps, lumen=lumen)
    solver, walls = lumen_solver(scene, "full")
    stepper = LumenStepper(solver, walls)
    params = [pack_params(scene.base, env) for env in steps]
    eq = stepper.first(params[0])
    moved = 0
    for a, b in itertools.pairwise(params):
        eq = stepper.step(a, eq, b)
        moved += stepper.rounds
        assert eq.success and eq.stable
        assert_inside(lumen, eq, D / 2)
    assert moved > 0  # some sphere passed from one piece to another, held, and was re-solved
    assert lumen.locate(eq.tip).branch == "side"
    # the last shape is stationary for the union: no node would be better in another piece
    assert reassign(walls, eq.positions, eq.lam_g, stepper.assignment) == (
        stepper.assignment,
        False,
    )


def test_rod_in_a_channel_matches_bounds_reference():
    robot = TipMagnetRod.from_remanence(20e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, 1.48)
    lumen = channel(2.0e-3, 2.0e-3)
    env = Environment(field=UniformField(0.04, (0.0, 1.0, 0.0)))
    scene = Scene(robot, steps=(env,), lumen=lumen, model=ModelSettings("s10"))
    (eq,), _ = solve_in_lumen(scene)
    assert eq.success and eq.stable and eq.extra["contacts"]
    assert_inside(lumen, eq, 0.5e-3)
    model = build_model(robot, "s10")
    n_seg = 11  # ten flexible segments and the magnet
    p18 = pack_params(scene.base, env)
    half = (1.0e-3 - 0.5e-3) / 1e-3
    x, lam_x = bounded_reference(model, p18, range(n_seg, 2 * n_seg), -half, half)
    nodes = x[3 * n_seg :].reshape(-1, 3) * 1e-3
    np.testing.assert_allclose(eq.positions[1:], nodes, atol=1e-9)
    e0 = model.energy_scale
    ref = -(e0 / 1e-3) * lam_x[3 * n_seg :].reshape(-1, 3)
    ref[:, 0] = 0.0
    got = contact_forces(eq, n_seg + 1)[1:]
    np.testing.assert_allclose(got, ref, atol=1e-6 * np.max(np.abs(ref)))


@pytest.mark.parametrize("rung", ["k2", "exact"])
def test_other_rungs_keep_the_chain_inside(rung):
    robot = chain(5)
    lumen = channel()
    magnet = Magnet.from_remanence(76.2e-3, 38.1e-3, 1.48, (0.02, 0.09, 0.0), (0.0, 1.0, 0.0))
    env = Environment(magnet=magnet, gravity=Gravity())
    scene = Scene(robot, steps=(env,), lumen=lumen, model=ModelSettings(rung))
    (eq,), choice = solve_in_lumen(scene)
    assert eq.success and eq.stable and eq.extra["contacts"]
    assert choice.name == rung
    assert_inside(lumen, eq, D / 2)


def test_walls_are_active_constraints_of_the_stability_test():
    # a field against the chain: free, the straight chain is a saddle and the chain folds back;
    # in a channel 0.1 mm wider than a sphere it buckles onto the walls, and that shape is a
    # minimum only because the walls are active constraints (without them it is not)
    from magchain.scenes.solvers import solver_for

    robot = chain(4, mass=0.0)
    lumen = channel(D + 0.1e-3, D + 0.1e-3)
    env = Environment(field=UniformField(0.05, (-1.0, 0.0, 0.0)))
    free = solve_scene(Scene(robot, steps=(env,))).steps[0]
    assert free.stable and free.tip[0] < 0.0  # folded back past the base
    scene = Scene(robot, steps=(env,), lumen=lumen)
    (eq,), _ = solve_in_lumen(scene)
    assert eq.success and eq.stable and eq.min_eigenvalue > 0.0
    assert eq.tip[0] > 3 * D and len(eq.extra["contacts"]) >= 2
    assert_inside(lumen, eq, D / 2)
    _, walls = lumen_solver(scene, "full")
    verdict = solver_for(robot).stability(
        eq.x, pack_params(scene.base, env), eq.lam_g[: walls.g_start]
    )
    assert not verdict.stable
