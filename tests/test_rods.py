"""The two comparison designs: data, scene keys, the independent references and the rod models.

The references (closed-form arc, boundary-value problem) are checked against their own physics
(the equilibrium equation, a first integral, the linear limit), then the discretized models are
checked against the references, converging at second order in the number of segments.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.constants import mu_0

from magchain.cli import main
from magchain.errors import InputError, SceneError
from magchain.models.base import N_PARAMS, pack_params
from magchain.models.factory import build_model
from magchain.models.rods import build_rod, joint_cells, rod_rung, segment_lengths
from magchain.physics.bending import bend_angle
from magchain.references import particle_rod_bvp, tip_magnet_arc
from magchain.robots import ParticleRod, TipMagnetRod, rod_second_moment
from magchain.scene import Base, Environment, Gravity, UniformField
from magchain.scene_io import load_scene
from magchain.scenes.solvers import length_solver_for, solver_for
from magchain.solve.continuation import solve_path
from magchain.workspace import turning_radii

B = 0.04
"""The comparison's field strength, T."""


def tip_rod(length: float = 20e-3, **kwargs) -> TipMagnetRod:
    """Table I's tip-magnet rod: 1 mm Ecoflex rod, 0.9 x 1 mm N52 magnet."""
    return TipMagnetRod.from_remanence(length, 1e-3, 42.7e3, 0.9e-3, 1e-3, 1.48, **kwargs)


def particle_rod(length: float = 20e-3, **kwargs) -> ParticleRod:
    """Table I's particle rod: 1 mm Ecoflex + 150 wt% NdFeB, E = 128.2 kPa, Br = 0.59 T."""
    return ParticleRod.from_remanence(length, 1e-3, 128.2e3, 0.59, **kwargs)


def field_params(strength: float, angle_deg: float, gravity=None) -> np.ndarray:
    """Parameters of a uniform field at ``angle_deg`` from +x in the x-y plane."""
    a = math.radians(angle_deg)
    field = UniformField(strength, (math.cos(a), math.sin(a), 0.0)) if strength > 0 else None
    return pack_params(Base(), Environment(field=field, gravity=gravity))


def turn(robot, rung: str, angles_deg, strength: float = B):
    """Equilibria as the field turns through ``angles_deg`` from 0 (continuation)."""
    solver = solver_for(robot, rung)
    return solve_path(solver, [field_params(strength, a) for a in angles_deg])


# -- designs ------------------------------------------------------------------------------------
def test_table_one_moments():
    """Br·V/μ0: the particle rod's 0.37 A m of Table I; the tip magnet's 0.75 mA m² (Table I's
    0.67 mA m² is what Br = 1.32 T would give)."""
    tm, pr = tip_rod(), particle_rod()
    assert tm.magnet_moment == pytest.approx(1.48 * math.pi * 0.45e-3**2 * 1e-3 / mu_0)
    assert tm.magnet_moment == pytest.approx(0.749e-3, rel=1e-3)
    assert 1.32 / 1.48 * tm.magnet_moment == pytest.approx(0.67e-3, rel=5e-3)
    assert pr.moment_per_length == pytest.approx(0.37, rel=5e-3)
    assert tm.bending_stiffness == pytest.approx(42.7e3 * math.pi * 1e-12 / 64)
    assert rod_second_moment(2e-3) == pytest.approx(16 * rod_second_moment(1e-3))
    assert tm.rod_length == pytest.approx(19e-3)
    assert tm.design == "tip_magnet_rod" and pr.design == "particle_rod"
    assert tm.outer_diameter == pr.outer_diameter == 1e-3


@pytest.mark.parametrize(
    ("make", "key"),
    [
        (lambda: tip_rod(length=1e-3), "length"),
        (lambda: tip_rod(length=0.5e-3), "length"),
        (lambda: TipMagnetRod.from_remanence(0.02, 1e-3, 42.7e3, 1.2e-3, 1e-3, 1.48),
         "magnet_diameter"),
        (lambda: TipMagnetRod.from_remanence(0.02, 1e-3, -1.0, 0.9e-3, 1e-3, 1.48),
         "youngs_modulus"),
        (lambda: TipMagnetRod.from_remanence(0.02, 1e-3, 42.7e3, 0.9e-3, 1e-3, 0.0),
         "magnet_remanence"),
        (lambda: tip_rod(magnet_mass=-1e-6), "magnet_mass"),
        (lambda: TipMagnetRod(20e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, float("nan")), "magnet_moment"),
        (lambda: ParticleRod(0.0, 1e-3, 128.2e3, 0.37), "length"),
        (lambda: ParticleRod(20e-3, "1mm", 128.2e3, 0.37), "outer_diameter"),
        (lambda: ParticleRod(20e-3, 1e-3, 0.0, 0.37), "youngs_modulus"),
        (lambda: ParticleRod(20e-3, 1e-3, 128.2e3, -0.37), "moment_per_length"),
        (lambda: particle_rod(mass_per_length=float("inf")), "mass_per_length"),
    ],
    ids=[
        "tip-no-flexible-part", "tip-shorter-than-magnet", "tip-magnet-wider-than-rod",
        "tip-negative-modulus", "tip-zero-remanence", "tip-negative-mass", "tip-nan-moment",
        "particle-zero-length", "particle-string-diameter", "particle-zero-modulus",
        "particle-negative-moment", "particle-infinite-mass",
    ],
)  # fmt: skip
def test_bad_design_parameters(make, key):
    with pytest.raises(InputError) as info:
        make()
    assert info.value.key == key


def _scene(tmp_path, robot_table: str):
    path = tmp_path / "rod.toml"
    path.write_text(f"[robot]\n{robot_table}\n[field]\nstrength = 0.04\ndirection = [0, 1, 0]\n")
    return path


TIP_TABLE = """design = "tip_magnet_rod"
length = 20e-3
outer_diameter = 1e-3
youngs_modulus = 42.7e3
magnet_diameter = 0.9e-3
magnet_length = 1e-3
"""


def test_scene_keys_of_both_rods(tmp_path, problems_dir):
    robot = load_scene(_scene(tmp_path, TIP_TABLE + "magnet_moment = 0.67e-3\n")).robot
    assert robot == TipMagnetRod(20e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, 0.67e-3)
    assert load_scene(problems_dir / "tip_magnet_rod.toml").robot == tip_rod()
    assert load_scene(problems_dir / "particle_rod.toml").robot == particle_rod()
    table = 'design = "particle_rod"\nlength = 0.01\nouter_diameter = 1e-3\n'
    table += "youngs_modulus = 128.2e3\nmoment_per_length = 0.37\nmass_per_length = 2e-3\n"
    assert load_scene(_scene(tmp_path, table)).robot == ParticleRod(0.01, 1e-3, 128.2e3, 0.37, 2e-3)


@pytest.mark.parametrize(
    ("table", "key"),
    [
        (TIP_TABLE, "robot.magnet_remanence"),
        (TIP_TABLE + "magnet_remanence = 1.48\nmagnet_moment = 7e-4\n", "robot.magnet_moment"),
        (TIP_TABLE.replace("length = 20e-3\n", "") + "magnet_remanence = 1.48\n", "robot.length"),
        (TIP_TABLE + "magnet_remanence = 1.48\nsegments = 40\n", "robot.segments"),
        (TIP_TABLE.replace("20e-3", "1e-3") + "magnet_remanence = 1.48\n", "robot.length"),
        ('design = "particle_rod"\nlength = 0.01\nouter_diameter = 1e-3\nyoungs_modulus = 1e5\n',
         "robot.remanence"),
    ],
    ids=["no-moment", "both-moments", "no-length", "unknown-key", "too-short",
         "particle-no-moment"],
)  # fmt: skip
def test_bad_rod_scene_names_file_and_key(tmp_path, table, key):
    path = _scene(tmp_path, table)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.key == key
    assert str(path) in str(info.value)


def test_rungs_and_mesh():
    tm, pr = tip_rod(), particle_rod()
    assert rod_rung(tm, "full") == (40, 1.0) and rod_rung(pr, "full")[0] == 40
    assert rod_rung(pr, "s12") == (12, 1.0) and rod_rung(pr, "g12")[1] > 1.0
    for bad in ("k3", "s0", "sx", "g", "planar"):
        with pytest.raises(InputError) as info:
            build_model(pr, bad)
        assert info.value.key == "model.fidelity"
    for grading in (1.0, 30.0):
        ell = segment_lengths(0.02, 16, grading)
        assert ell.sum() == pytest.approx(0.02)
        assert ell[-1] / ell[0] == pytest.approx(grading ** (15 / 16))
        assert np.all(np.diff(ell) >= 0.0)
    with pytest.raises(InputError):
        build_rod(pr, 10, grading=0.5)
    model = build_model(tm, "s8")
    # 8 flexible segments and the magnet: a tangent and a node each, 1 + 3 equalities each
    assert model.nx == 6 * 9 and model.n_eq == 4 * 9 and model.g.numel() == model.n_eq
    assert model.meta["joint_cells"] == pytest.approx([1.1875e-3] + [2.375e-3] * 7 + [1.1875e-3])


# -- the tip-magnet rod: a circular arc ----------------------------------------------------------
@pytest.mark.parametrize("angle_deg", [10.0, 90.0, 150.0, 180.0])
def test_tip_magnet_arc_solves_its_equation_on_the_stable_branch(angle_deg):
    rod = tip_rod()
    arc = tip_magnet_arc(rod, B, math.radians(angle_deg))
    k = rod.magnet_moment * B * rod.rod_length / rod.bending_stiffness
    psi, theta = math.radians(angle_deg), arc.tip_angle
    assert theta == pytest.approx(k * math.sin(psi - theta), abs=1e-12)
    assert 1.0 + k * math.cos(psi - theta) > 0.0  # d²U/dθ² > 0: stable
    assert 0.0 < theta < math.pi
    # the flexible part is an arc of radius 1/κ about (0, 1/κ); the magnet is straight
    centre = np.array([0.0, 1.0 / arc.curvature])
    radii = np.linalg.norm(arc.xy[:-1] - centre, axis=1)
    assert radii == pytest.approx(1.0 / arc.curvature, rel=1e-12)
    assert np.linalg.norm(arc.xy[-1] - arc.xy[-2]) == pytest.approx(rod.magnet_length)


def test_tip_magnet_arc_linear_limit():
    """A weak field: θ ≈ k sin ψ/(1 + k cos ψ) for k << 1, tip deflection ≈ θ L_r/2 + θ L_m."""
    rod = tip_rod()
    strength = 1e-6
    k = rod.magnet_moment * strength * rod.rod_length / rod.bending_stiffness
    arc = tip_magnet_arc(rod, strength, math.radians(60.0))
    s, c = math.sin(math.radians(60)), math.cos(math.radians(60))
    assert arc.tip_angle == pytest.approx(k * s / (1 + k * c), rel=1e-3)
    expected_y = arc.tip_angle * (rod.rod_length / 2 + rod.magnet_length)
    assert arc.tip[1] == pytest.approx(expected_y, rel=1e-3)


def test_tip_magnet_model_is_an_arc_and_converges_at_second_order():
    """Only the magnet's couple loads the rod, so every joint carries the same moment: the
    interior joint angles are equal, the two half cells' joints equal each other; the tip
    converges to the closed form as N^-2."""
    rod = tip_rod()
    angles = [0.0, 30.0, 60.0, 90.0]
    ref = tip_magnet_arc(rod, B, math.radians(90.0)).tip
    errors = []
    for n in (8, 16, 32):
        eq = turn(rod, f"s{n}", angles)[-1]
        assert eq.success and eq.stable
        links = np.vstack([[1.0, 0.0, 0.0], np.diff(eq.positions, axis=0)])
        theta = bend_angle(links[:-1], links[1:])
        assert theta[1:-1] == pytest.approx(np.full(n - 1, theta[1]), rel=1e-6)
        assert theta[0] == pytest.approx(theta[-1], rel=1e-6)
        assert abs(eq.tip[2]) < 1e-12
        errors.append(float(np.linalg.norm(eq.tip[:2] - ref)))
    assert errors[-1] < 1e-5
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5


def test_tip_magnet_rod_buckles_only_above_k_one():
    """At 180° the straight rod is stable while k = m|B|L_r/(E·I) < 1 and a saddle above."""
    rod = tip_rod()
    critical = rod.bending_stiffness / (rod.magnet_moment * B)  # flexible length with k = 1
    for factor, bent in ((0.8, False), (1.25, True)):
        short = tip_rod(length=rod.magnet_length + factor * critical)
        solver = solver_for(short, "s10")
        straight = solver.solve(field_params(B, 180.0), escape=False)
        assert straight.success and straight.stable is not bent
        reached = turn(short, "s10", range(0, 181, 15))[-1]
        ref = tip_magnet_arc(short, B, math.pi)
        assert bool(ref.tip_angle > 0.1) is bent
        assert reached.tip[1] == pytest.approx(ref.tip[1], abs=0.01 * short.length)


# -- the particle rod: a boundary-value problem --------------------------------------------------
def test_particle_bvp_first_integral_and_boundary_conditions():
    """θ'²/2 + λ cos(ψ − θ) is constant along the rod (λ = M|B|/(E·I)); θ(0) = 0, θ'(L) = 0."""
    rod = particle_rod()
    lam = rod.moment_per_length * B / rod.bending_stiffness
    for sol in particle_rod_bvp(rod, B, np.radians([45.0, 90.0, 135.0, 180.0])):
        psi = sol.angle
        energy = 0.5 * sol.curvature**2 + lam * np.cos(psi - sol.theta)
        assert np.ptp(energy) < 1e-5 * lam
        assert sol.theta[0] == 0.0 or abs(sol.theta[0]) < 1e-12
        assert abs(sol.curvature[-1]) < 1e-6 * abs(sol.curvature[0])
        assert sol.residual < 1e-6
        # arc length: the centerline is inextensible
        seg = np.linalg.norm(np.diff(sol.xy, axis=0), axis=1)
        assert seg.sum() == pytest.approx(rod.length, rel=1e-6)


def test_particle_bvp_linear_limit():
    """A weak field: θ(s) = λ sin ψ (L s − s²/2) (the linearized clamped-free beam)."""
    rod = particle_rod()
    strength = 1e-7
    lam = rod.moment_per_length * strength / rod.bending_stiffness
    (sol,) = particle_rod_bvp(rod, strength, [math.radians(70.0)])
    s, length = sol.s, rod.length
    expected = lam * math.sin(math.radians(70.0)) * (length * s - 0.5 * s**2)
    assert sol.theta == pytest.approx(expected, rel=2e-3, abs=1e-12)


def test_particle_model_converges_to_the_bvp():
    """Graded and equal segments both converge to the BVP tip at second order; grading toward
    the clamp (where a 40 mT field bends the rod within ~0.65 mm) is ~10x more accurate."""
    rod = particle_rod()
    angles = [0.0, 30.0, 60.0, 90.0]
    ref = particle_rod_bvp(rod, B, np.radians(angles))[-1].tip
    errs = {}
    for kind in ("s", "g"):
        errs[kind] = []
        for n in (10, 20, 40):
            eq = turn(rod, f"{kind}{n}", angles)[-1]
            assert eq.success and eq.stable
            errs[kind].append(float(np.linalg.norm(eq.tip[:2] - ref)))
    g = errs["g"]
    assert g[0] / g[1] > 3.0 and g[1] / g[2] > 3.0
    assert all(e_s > 3.0 * e_g for e_s, e_g in zip(errs["s"], g, strict=True))
    assert g[-1] < 1e-5  # 10 µm on 20 mm with the default rung (g40)


def test_particle_rod_critical_length_in_an_antiparallel_field():
    """θ'' + λ sin θ = 0 with θ(0) = 0, θ'(L) = 0 has a bent solution only for L > (π/2)/√λ:
    a shorter rod turned to 180° comes back straight, a longer one stays bent."""
    rod = particle_rod()
    lc = 0.5 * math.pi * math.sqrt(rod.bending_stiffness / (rod.moment_per_length * B))
    assert lc == pytest.approx(1.026e-3, rel=1e-3)  # so the 1 mm rod of the comparison is straight
    for factor, bent in ((0.9, False), (1.1, True)):
        short = particle_rod(length=factor * lc)
        eqs = turn(short, "s40", range(0, 181, 15))  # curvature spread along: equal segments
        assert all(eq.success and eq.stable for eq in eqs)
        assert bool(eqs[-1].tip[1] > 0.1 * short.length) is bent
        assert max(eq.tip[1] for eq in eqs) > 0.2 * short.length  # it did bend on the way
        ref = particle_rod_bvp(short, B, np.radians(np.arange(0, 181, 15.0)))[-1]
        assert eqs[-1].tip[:2] == pytest.approx(ref.tip, abs=1e-3 * short.length)


def test_particle_rod_under_gravity_is_a_cantilever():
    """No field, a weak uniform load q = μg: tip deflection qL⁴/(8EI); elastic energy = −W/2."""
    rod = particle_rod(mass_per_length=1e-6)
    solver = solver_for(rod, "s40")
    eq = solver.solve(field_params(0.0, 0.0, Gravity((0.0, 0.0, -9.81))))
    w = 1e-6 * 9.81 * rod.length**4 / (8 * rod.bending_stiffness)
    assert eq.success and eq.stable
    assert -eq.tip[2] == pytest.approx(w, rel=2e-3)
    assert eq.energy["skin"] == pytest.approx(-0.5 * eq.energy["gravity"], rel=2e-3)
    assert eq.energy["external"] == 0.0 and eq.energy["chain"] == 0.0


def test_straight_rod_energy_is_the_magnetic_energy_of_its_moments():
    """Field along the rod: U = −M L |B| (particle), −m |B| (tip magnet); no bending energy."""
    for rod, moment in ((particle_rod(), particle_rod().moment_per_length * 20e-3),
                        (tip_rod(), tip_rod().magnet_moment)):  # fmt: skip
        eq = solver_for(rod, "s8").solve(field_params(B, 0.0))
        assert eq.energy["external"] == pytest.approx(-moment * B, rel=1e-12)
        assert eq.energy["skin"] == pytest.approx(0.0, abs=1e-15)
        assert eq.tip == pytest.approx([rod.length, 0.0, 0.0], abs=1e-12)


def test_magchain_solve_on_a_rod_scene(problems_dir, tmp_path):
    out = tmp_path / "tip.json"
    assert main(["solve", str(problems_dir / "tip_magnet_rod.toml"), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["design"] == "tip_magnet_rod"
    rod = tip_rod()
    scene = load_scene(problems_dir / "tip_magnet_rod.toml")
    assert scene.robot == rod
    for env, step in zip(scene.steps, data["steps"], strict=True):
        pos, dip = np.array(step["positions"]), np.array(step["dipoles"])
        assert step["success"] and step["stable"]
        assert pos.shape == dip.shape == (42, 3)  # base, 40 rod nodes, the magnet's end
        assert pos[-1] == pytest.approx(step["tip"])
        assert np.linalg.norm(dip, axis=1) == pytest.approx(np.ones(42))
        assert np.linalg.norm(pos[-1] - pos[-2]) == pytest.approx(rod.magnet_length, rel=1e-6)
        e = step["energy"]
        b = env.field_vector
        # the magnet is the last segment: −m u·B; the rod's particles carry no moment
        assert e["external"] == pytest.approx(-rod.magnet_moment * dip[-1] @ b, rel=1e-9, abs=1e-15)
        assert e["chain"] == 0.0 and e["gravity"] == 0.0
        assert e["skin"] > 0.0 or np.linalg.norm(pos[:, 2]) < 1e-9
        assert e["total"] == pytest.approx(e["external"] + e["skin"], rel=1e-12)
    # the field turns in the x-z plane; the last step (180°) against the closed-form arc
    ref = tip_magnet_arc(rod, B, math.pi).tip
    assert np.array(data["steps"][-1]["tip"])[[0, 2]] == pytest.approx(ref, abs=2e-5)


# -- what sets each design's turning radius (docs/designs.md) -----------------------
def test_particle_rod_clamp_curvature_is_set_by_the_material_not_the_length():
    """First integral at ψ = 180° with the free end aligned (θ(L) → π): θ'(0)² = 4M|B|/(E·I),
    so the tightest turn, at the clamp, has radius ½·√(E·I/(M|B|)) = 0.327 mm whatever the
    length; the discretized model (graded mesh) finds it at its first joint."""
    rod = particle_rod()
    half_lm = 0.5 * math.sqrt(rod.bending_stiffness / (rod.moment_per_length * B))
    assert half_lm == pytest.approx(0.3266e-3, rel=1e-3)
    path = np.radians(np.arange(0.0, 180.1, 15.0))
    for length in (5e-3, 20e-3):
        end = particle_rod_bvp(particle_rod(length=length), B, path)[-1]
        assert end.theta[-1] == pytest.approx(math.pi, abs=1e-2)  # the far part lies along B
        lam = rod.moment_per_length * B / rod.bending_stiffness
        exact = 2.0 * lam * (1.0 + math.cos(math.pi - end.theta[-1]))  # the first integral
        assert end.curvature[0] == pytest.approx(math.sqrt(exact), rel=1e-6)
        assert 1.0 / end.curvature[0] == pytest.approx(half_lm, rel=1e-4)
        assert np.all(np.diff(np.abs(end.curvature)) <= 1e-9 * end.curvature[0])  # max at clamp
    short = particle_rod(length=5e-3)  # 7.7 times √(E·I/(M|B|)): long enough, and quick
    eqs = turn(short, "g20", np.degrees(path))
    assert all(eq.success and eq.stable for eq in eqs)
    cells = build_model(short, "g20").meta["joint_cells"]
    radii = turning_radii(eqs[-1].positions, np.array([1.0, 0.0, 0.0]), cells)
    assert int(np.argmin(radii)) == 0  # the first joint, at the clamp
    assert radii.min() == pytest.approx(half_lm, rel=5e-3)


def test_tip_magnet_turning_radius_grows_with_the_rod_and_not_with_the_magnet():
    """θ = k sin(ψ − θ) keeps the magnet short of the field (θ < ψ), so at 180° the flexible
    part is an arc of radius L_r/θ > L_r/π, and for k >> 1 it tends to L_r/π: the turning radius
    is set by the rod's length. A weaker magnet (Table I's 0.67 mA m² instead of 0.75 mA m²)
    hardly changes it."""
    radii = []
    for length in (2e-3, 5e-3, 10e-3, 20e-3):
        rod = tip_rod(length=length)
        k = rod.magnet_moment * B * rod.rod_length / rod.bending_stiffness
        arc = tip_magnet_arc(rod, B, math.pi)
        assert 0.0 < arc.tip_angle < math.pi
        radius = 1.0 / arc.curvature
        assert radius > rod.rod_length / math.pi
        # α = π − θ solves α + k sin α = π, so α ≈ π/(1 + k) and R ≈ L_r/(π − π/(1 + k))
        assert radius == pytest.approx(rod.rod_length * (1 + k) / (math.pi * k), rel=1e-3)
        weaker = replace(rod, magnet_moment=0.67e-3)
        assert 1.0 / tip_magnet_arc(weaker, B, math.pi).curvature == pytest.approx(
            radius, rel=0.15 / k
        )
        radii.append(radius)
    assert np.all(np.diff(radii) > 0.0)
    assert radii[-1] == pytest.approx(19e-3 / math.pi, rel=5e-3)  # 6.05 mm at full length


@pytest.mark.parametrize(
    ("table", "key"),
    [
        (TIP_TABLE.replace("42.7e3", "-42.7e3") + "magnet_remanence = 1.48\n",
         "robot.youngs_modulus"),
        (TIP_TABLE.replace("magnet_diameter = 0.9e-3", "magnet_diameter = 1.2e-3")
         + "magnet_remanence = 1.48\n", "robot.magnet_diameter"),
        ('design = "particle_rod"\nlength = 0.01\nouter_diameter = 1e-3\nyoungs_modulus = 1e5\n'
         "remanence = 0.59\nmoment_per_length = 0.37\n", "robot.moment_per_length"),
        ('design = "particle_rod"\nlength = 0.01\nouter_diameter = 1e-3\nyoungs_modulus = 1e5\n'
         "remanence = 0.59\nsegments = 40\n", "robot.segments"),
    ],
    ids=["tip-negative-modulus", "tip-magnet-wider-than-rod", "particle-both-moments",
         "particle-unknown-key"],
)  # fmt: skip
def test_bad_rod_scene_exits_2_with_one_line(tmp_path, capsys, table, key):
    """``magchain solve`` on a bad rod scene: exit status 2, one line naming file and key."""
    path = _scene(tmp_path, table)
    out = tmp_path / "out.json"
    assert main(["solve", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{path}: {key}:" in err
    assert not out.exists()


def test_a_start_already_at_rest_is_certified_not_solved():
    """A 40-segment rod (too large for the descent): straight in a field along it, the cold
    solve is Newton's certificate at the start, the same shape IPOPT finds; straight against
    the field it is a stationary saddle, which IPOPT and the saddle escape leave as before;
    in a field across it, it is not at rest at all."""
    robot = tip_rod()
    solver = solver_for(robot, "s40")
    assert not solver.descent_applies
    along = field_params(B, 0.0)
    eq = solver.solve(along)
    assert eq.status == "Newton_Converged" and eq.iterations == 0 and eq.stable
    ipopt = solver_for(robot, "s40", method="ipopt").solve(along)
    assert ipopt.status == "Solve_Succeeded" and ipopt.stable
    np.testing.assert_allclose(eq.positions, ipopt.positions, atol=1e-9 * robot.outer_diameter)
    against = field_params(B, 180.0)
    assert solver.rest_multipliers(against, solver.initial(against)) is not None
    flipped = solver.solve(against)
    assert flipped.status != "Newton_Converged" and flipped.escaped_saddle and flipped.stable
    across = field_params(B, 30.0)
    assert solver.rest_multipliers(across, solver.initial(across)) is None


@pytest.mark.parametrize("make", [tip_rod, particle_rod], ids=["tip_magnet", "particle"])
def test_one_model_with_the_length_as_parameter_is_the_model_at_each_length(make):
    # the workspace's rod model (length appended to p, built at 20 mm) against the model built
    # at each length: same straight start, joint cells, energies in J and equilibria, with
    # gravity so that the masses' scaling with the length is checked too
    template = make(20e-3, mass_per_length=2e-3)
    family, extra20 = length_solver_for(template, "s12", 20e-3)
    assert family.model.p.numel() == N_PARAMS + 1 and extra20[0] == template.rod_length
    g = Gravity((0.0, -9.81, 0.0))
    for length in (4e-3, 13e-3):
        robot = replace(template, length=length)
        own = solver_for(robot, "s12")
        solver, extra = length_solver_for(robot, "s12", 20e-3)
        assert solver is family  # one model serves every length
        p = field_params(B, 120.0, g)
        pe = np.concatenate([p, extra])
        np.testing.assert_allclose(family.initial(pe), own.initial(p), rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            joint_cells(family.model, pe), joint_cells(own.model, p), rtol=1e-14
        )
        x = own.initial(p) + 0.01 * np.sin(np.arange(own.model.nx))
        e_fam, e_own = family.evaluate(x, pe)["energy"], own.evaluate(x, p)["energy"]
        for term in ("external", "skin", "gravity"):
            assert e_fam[term] == pytest.approx(e_own[term], rel=1e-12, abs=1e-22)
        a, b = family.solve(pe), own.solve(p)
        assert a.success and b.success and a.stable == b.stable
        np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-11)
