"""Shapes of chains of more than two spheres, and of a heavy rod, against references written
from first principles (tests/chain_reference.py; the rod's elastica here), not through the model
builder nor the robots' derived quantities. Every chain scene here is symmetric about the
chain's plane and its solution stays in it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from chain_reference import TERMS, PlanarChain
from scipy.integrate import solve_bvp

from magchain.models.base import pack_params
from magchain.robots import BallChain, ParticleRod
from magchain.scene import Base, Environment, Gravity, ModelSettings
from magchain.scene_io import load_scene
from magchain.scenes.solve import solve_scene
from magchain.scenes.solvers import solver_for

D, BR = 3.175e-3, 1.32
"""The validation spheres: diameter (m) and remanence (T)."""


def _compare(ref: PlanarChain, v, eq, pos_atol: float, energy_rtol: float) -> None:
    p, _ = ref.shape(v)
    assert eq.success and eq.stable
    np.testing.assert_allclose(eq.positions, p, rtol=0, atol=pos_atol)
    terms = ref.terms(v)
    for key in TERMS:
        assert eq.energy[key] == pytest.approx(
            terms[key], rel=energy_rtol, abs=energy_rtol * ref.e0
        )
    assert eq.energy["total"] == pytest.approx(sum(terms.values()), rel=energy_rtol)


# -- the validation chain ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def validation_solved(problems_dir):
    """The shipped downward validation scene with the dipole magnet, solved by continuation."""
    scene = load_scene(problems_dir / "validation_down.toml")
    scene = replace(scene, model=ModelSettings("full"))
    return scene, solve_scene(scene)


@pytest.mark.parametrize("step", [0, 4], ids=["psi-0", "psi-90"])
def test_validation_chain_matches_the_first_principles_minimum(validation_solved, step):
    """Ten spheres, skin, gravity and the magnet (the paper's Sec. IV.A numbers, as written in
    the scene file, not read from the robot)."""
    scene, result = validation_solved
    mag = scene.steps[step].magnet
    ref = PlanarChain(
        10, D, BR, mass=0.13e-3, E=42.7e3, t=0.5e-3, g=(0.0, 0.0, -9.81),
        magnet=(np.asarray(mag.position), mag.moment * np.asarray(mag.direction)),
    )  # fmt: skip
    starts = [np.zeros(18), np.random.default_rng(step).normal(0.0, 0.3, 18)]
    best = ref.minimize(starts)
    _compare(ref, best.x, result.steps[step], pos_atol=1e-7, energy_rtol=1e-7)


# -- a curl held by contacts ----------------------------------------------------------------------
def test_curled_ring_with_touching_spheres_matches_the_reference():
    """Nine bare spheres, no load: a ring is a minimum (lower than many open shapes) in which
    non-adjacent spheres touch and the chain rests on the catheter. magchain, started near the
    reference ring, must settle on the same shape and energy with the same contacts."""
    n = 9
    ref = PlanarChain(n, D, BR, e2=(0.0, 1.0, 0.0))
    k = np.arange(1, n)
    ring = np.concatenate([2 * np.pi * k / n, 2 * np.pi * k / n + np.pi / n])  # a regular 9-gon
    rng = np.random.default_rng(9)
    starts = [ring, ring + rng.normal(0.0, 0.01, ring.size)]
    best = ref.minimize(starts)
    c = ref.constraints(best.x).real
    touching = np.abs(c[n - 1 :]) < 1e-7
    assert touching.sum() >= 2  # the premise: contacts between non-adjacent spheres are active
    p, u = ref.shape(best.x)
    solver = solver_for(BallChain.from_remanence(n, D, BR))
    x0 = np.concatenate([(p[1:] / D).ravel(), u[1:].ravel()])  # centres / d, then dipoles
    kick = 0.02 * rng.normal(size=(2 * (n - 1), 3))
    kick[:, 2] = 0.0  # in the plane: the ring's plane is a plane of symmetry
    x0 = x0 + kick.ravel()
    eq = solver.solve(pack_params(Base(), Environment()), x0=x0)
    assert eq.success and eq.stable
    assert eq.energy["total"] == pytest.approx(best.fun * ref.e0, rel=1e-7)
    np.testing.assert_allclose(eq.positions, p, atol=2e-4)
    gaps = np.linalg.norm(eq.positions[ref.fi] - eq.positions[ref.fj], axis=1) / D - 1.0
    np.testing.assert_allclose(gaps[touching], 0.0, atol=1e-7)


# -- gravity alone -------------------------------------------------------------------------------
def test_gravity_sag_of_a_skinned_chain_matches_the_reference():
    """Six heavy spheres in a skin, no field: the chain sags under its weight against its own
    magnetic stiffness and the skin's."""
    n, mass = 6, 1e-3
    robot = BallChain.from_remanence(n, D, BR, sphere_mass=mass, skin_youngs_modulus=42.7e3,
                                     skin_thickness=0.5e-3)  # fmt: skip
    eq = solver_for(robot).solve(
        pack_params(Base(), Environment(gravity=Gravity((0.0, 0.0, -9.81))))
    )
    ref = PlanarChain(n, D, BR, mass=mass, E=42.7e3, t=0.5e-3, g=(0.0, 0.0, -9.81))
    best = ref.minimize(
        [np.zeros(2 * (n - 1)), np.random.default_rng(6).normal(0.0, 0.3, 2 * (n - 1))]
    )
    assert best.x[n - 2] < -0.2  # the premise: a real sag (the last link tilted > 11°)
    _compare(ref, best.x, eq, pos_atol=1e-7, energy_rtol=1e-7)


# -- a heavy rod ---------------------------------------------------------------------------------
def test_heavy_rod_matches_the_large_deflection_cantilever():
    """A particle rod with no field, loaded by its weight q per length: the elastica
    EI θ''(s) = q (L − s) cos θ, θ(0) = 0, θ'(L) = 0 (θ the tangent's angle above +x), solved
    here with scipy; tip (∫cos θ, ∫sin θ). The load tilts the tip by tens of degrees, far from
    the linear cantilever."""
    L, od, E, q = 20e-3, 1e-3, 128.2e3, 1.6e-4 * 9.81
    rod = ParticleRod(L, od, E, 1e-9, q / 9.81)
    EI = E * math.pi * od**4 / 64.0
    s = np.linspace(0.0, L, 401)

    def rhs(s, y):
        return np.vstack([y[1], q * (L - s) * np.cos(y[0]) / EI])

    bvp = solve_bvp(rhs, lambda a, b: np.array([a[0], b[1]]), s, np.zeros((2, s.size)), tol=1e-10)
    assert bvp.success
    theta = bvp.sol(s)[0]
    tip = np.array([np.trapezoid(np.cos(theta), s), np.trapezoid(np.sin(theta), s)])
    assert theta[-1] < -0.25  # the premise: a large deflection
    eq = solver_for(rod, "s40").solve(
        pack_params(Base(), Environment(gravity=Gravity((0.0, 0.0, -9.81))))
    )
    assert eq.success and eq.stable
    assert eq.tip[[0, 2]] == pytest.approx(tip, abs=1e-3 * L)
