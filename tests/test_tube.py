"""The passive tube a robot is mounted on (magchain.models.tube): closed forms and invariances."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from magchain.models.base import pack_params
from magchain.models.factory import build_model
from magchain.models.tube import mount_on_tube, tube_cells
from magchain.navigation.settings import Tube
from magchain.robots import TipMagnetRod
from magchain.scene import Base, Environment, UniformField
from magchain.solve.forward import ForwardSolver

TUBE = Tube(2.7e-3, 1.9e-3, 0.3e9)


def test_tube_stiffness_and_cells():
    ei = 0.3e9 * np.pi * ((2.7e-3) ** 4 - (1.9e-3) ** 4) / 64.0
    assert TUBE.bending_stiffness == pytest.approx(ei, rel=1e-14)
    h = np.array([1.0, 2.0, 3.0])
    cells = tube_cells(h)
    np.testing.assert_allclose(cells, [0.5, 1.5, 2.5, 1.5])
    assert cells.sum() == pytest.approx(h.sum())


def _rod() -> TipMagnetRod:
    # a soft rod with a strong tip magnet: its bend is comparable with the tube's
    return TipMagnetRod.from_remanence(20e-3, 2e-3, 2e6, 1.8e-3, 2e-3, 1.32)


@pytest.mark.parametrize("segments", [8, 16])
def test_tip_torque_bends_tube_and_rod_as_arcs(segments):
    """A uniform field puts a pure moment M = m·B·sin(ψ − θ) on the tip magnet; tube and rod
    then bend as circular arcs, θ = M·(L_tube/EI_tube + L_rod/EI_rod) (exact, any deflection)."""
    rod = _rod()
    l_tube = 30e-3
    ei_tube = 1e-4  # soft enough that tube and rod share the bend
    model = mount_on_tube(
        build_model(rod, "s20"), np.full(segments, l_tube / segments), ei_tube, TUBE.radius
    )
    solver = ForwardSolver(model)
    psi = np.radians(60.0)
    b = 0.01
    env = Environment(field=UniformField(b, (np.cos(psi), np.sin(psi), 0.0)))
    eq = solver.solve(pack_params(Base(), env))
    assert eq.success and eq.stable
    compliance = l_tube / ei_tube + rod.rod_length / rod.bending_stiffness
    m = rod.magnet_moment
    theta = brentq(lambda t: t - m * b * np.sin(psi - t) * compliance, 0.0, psi)
    d = eq.dipoles[rod_rows(model)]
    got = np.arctan2(d[-1, 1], d[-1, 0])
    assert got == pytest.approx(theta, rel=2e-4)
    # the tube's share of the bend: its end direction turned by M·L_tube/EI_tube
    tube_end = eq.dipoles[-1]
    mom = m * b * np.sin(psi - theta)
    assert np.arctan2(tube_end[1], tube_end[0]) == pytest.approx(mom * l_tube / ei_tube, rel=2e-4)


def rod_rows(model) -> slice:
    return slice(0, model.meta["tube"].n_robot)


def test_mounted_model_is_invariant_under_a_rigid_move_of_the_clamp():
    """Moving and turning the clamp moves the whole solution rigidly; energy unchanged."""
    rod = _rod()
    model = mount_on_tube(build_model(rod, "s10"), np.full(6, 4e-3), 2e-4, TUBE.radius)
    solver = ForwardSolver(model)
    b = np.array([0.0, 0.01, 0.0])
    eq0 = solver.solve(pack_params(Base(), Environment(field=UniformField(0.01, b / 0.01))))
    ang = np.radians(35.0)
    rot = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    shift = np.array([0.01, -0.02, 0.005])
    env = Environment(field=UniformField(0.01, tuple(rot @ (b / 0.01))))
    eq1 = solver.solve(pack_params(Base(tuple(shift), tuple(rot[:, 0])), env))
    np.testing.assert_allclose(eq1.positions, eq0.positions @ rot.T + shift, atol=1e-9)
    assert eq1.energy["total"] == pytest.approx(eq0.energy["total"], rel=1e-8)


def test_straight_without_loads():
    model = mount_on_tube(build_model(_rod(), "s5"), np.full(4, 5e-3), 2e-4, TUBE.radius)
    eq = ForwardSolver(model).solve(pack_params(Base(), Environment()))
    assert eq.success
    np.testing.assert_allclose(eq.positions[:, 1:], 0.0, atol=1e-12)
    assert eq.energy["skin"] == pytest.approx(0.0, abs=1e-15)
