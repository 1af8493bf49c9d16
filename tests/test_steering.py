"""Steering policies (magchain.navigation.steering): the path, the field rule, the magnet pose."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.constants import mu_0

from magchain.errors import InputError
from magchain.navigation.steering import PathPolicy, branch_path, magnet_pose_for_field
from magchain.physics.dipole import dipole_field

ANGLE = np.radians(150.0)
SIDE = np.array([np.cos(ANGLE), np.sin(ANGLE), 0.0])
BRANCHES = {
    "main": np.array([[-0.02, 0.0, 0.0], [0.0, 0.0, 0.0], [0.03, 0.0, 0.0]]),
    "side": np.array([[0.0, 0.0, 0.0], 0.03 * SIDE]),
    "twig": np.array([0.015 * SIDE, 0.015 * SIDE + [0.0, 0.01, 0.0]]),
}


def test_path_follows_branches_from_their_first_points():
    path = branch_path(BRANCHES, "main", "twig")
    assert path.branches == ("main", "side", "twig")
    np.testing.assert_allclose(
        path.points,
        [[-0.02, 0, 0], [0, 0, 0], 0.015 * SIDE, 0.015 * SIDE + [0, 0.01, 0]],
        atol=1e-15,
    )
    np.testing.assert_allclose(path.starts, [0.0, 0.02, 0.035], atol=1e-15)


@pytest.mark.parametrize(
    ("target", "entrance", "match"),
    [("nowhere", "main", "no branch named"), ("main", "side", "cannot be reached")],
)
def test_bad_target_names_the_key(target, entrance, match):
    with pytest.raises(InputError, match=match) as err:
        branch_path(BRANCHES, entrance, target)
    assert err.value.key == "steer.target"


def test_policy_turns_at_the_junction():
    path = branch_path(BRANCHES, "main", "side")
    pol = PathPolicy(path, BRANCHES, 0.04, lead=0.0, turn=2.5e-3)
    far = pol.command(np.array([-0.01, 3e-4, 0.0]), "main")
    np.testing.assert_allclose(far.direction, [1.0, 0.0, 0.0], atol=1e-15)
    assert far.strength == 0.04
    assert far.path_arc == pytest.approx(0.01)
    # half-way through the turn: half-way between the two directions, in the plane
    mid = pol.command(np.array([-1.25e-3, 0.0, 0.0]), "main").direction
    half = np.array([np.cos(ANGLE / 2), np.sin(ANGLE / 2), 0.0])
    np.testing.assert_allclose(mid, half, atol=1e-12)
    at = pol.command(np.array([0.0, 0.0, 0.0]), "main").direction
    np.testing.assert_allclose(at, SIDE, atol=1e-12)
    inside = pol.command(0.01 * SIDE, "side").direction
    np.testing.assert_allclose(inside, SIDE, atol=1e-12)


def test_policy_reads_ahead_and_keeps_its_field_off_the_path():
    path = branch_path(BRANCHES, "main", "side")
    pol = PathPolicy(path, BRANCHES, 0.04, lead=5e-3, turn=2.5e-3)
    # 5 mm before the junction, the read-out point is at it: the field has turned
    np.testing.assert_allclose(
        pol.command(np.array([-5e-3, 0, 0]), "main").direction, SIDE, atol=1e-12
    )
    # a tip that went straight on (main, past the junction) or left the lumen keeps it
    kept = pol.command(np.array([0.01, 0.0, 0.0]), None)
    assert np.isnan(kept.path_arc)
    np.testing.assert_allclose(kept.direction, SIDE, atol=1e-12)


@pytest.mark.parametrize(
    "wanted",
    [(0.04, 0.0, 0.0), (0.0, -0.04, 0.0), (0.02, 0.02, 0.01), (0.0, 0.0, 0.03)],
    ids=["x", "-y", "oblique", "normal"],
)
def test_magnet_pose_gives_the_wanted_field_at_the_tip(wanted):
    moment = 204.6  # the N52 cylinder of the validation scenes, A m^2
    tip = np.array([0.01, -0.004, 0.0])
    pos, direction = magnet_pose_for_field(tip, wanted, moment, (0.0, 0.0, -1.0))
    assert np.linalg.norm(direction) == pytest.approx(1.0)
    np.testing.assert_allclose(pos[:2], tip[:2], atol=1e-15)  # right under the tip
    assert pos[2] < tip[2]
    b = dipole_field(tip - pos, moment * direction)
    np.testing.assert_allclose(b, wanted, rtol=1e-12, atol=1e-15)


def test_magnet_for_40_mT_in_plane_sits_beyond_its_own_diameter():
    """The paper's magnet and field: the dipole model's range (distance > diameter) holds."""
    pos, _ = magnet_pose_for_field(np.zeros(3), (0.04, 0.0, 0.0), 204.6, (0.0, 0.0, -1.0))
    assert -pos[2] == pytest.approx((mu_0 / (4 * np.pi) * 204.6 / 0.04) ** (1 / 3), rel=1e-12)
    assert -pos[2] > 76.2e-3
