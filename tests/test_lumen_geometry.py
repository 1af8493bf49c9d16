"""Lumen geometry: validation of bad networks, where points are, and the convex pieces."""

from __future__ import annotations

import numpy as np
import pytest

from magchain.errors import InputError
from magchain.lumen import Branch, Lumen

W = 5e-3


def y_junction(angle_deg: float = 135.0) -> Lumen:
    """A straight main channel with a side branch leaving its midpoint at ``angle_deg``."""
    a = np.radians(angle_deg)
    side = [[0.0, 0.0, 0.0], [0.03 * np.cos(a), 0.03 * np.sin(a), 0.0]]
    return Lumen(
        (Branch("main", [[-0.05, 0, 0], [0, 0, 0], [0.03, 0, 0]]), Branch("side", side)),
        width=W,
        height=W,
    )


def test_clearance_in_a_straight_rectangle_is_the_distance_to_the_nearest_wall():
    lum = y_junction()
    pts = np.array([[0.01, 0.0, 0.0], [0.01, 0.002, 0.0], [0.01, 0.001, -0.0024], [0.01, 0.003, 0]])
    np.testing.assert_allclose(lum.clearance(pts), [2.5e-3, 0.5e-3, 0.1e-3, -0.5e-3], atol=1e-15)
    # the closed end of main at x = 0.03: 1 mm from it
    assert lum.clearance([0.029, 0.0, 0.0]) == pytest.approx(1e-3, abs=1e-15)


def test_locate_names_branch_segment_and_arc_length():
    lum = y_junction(135.0)
    a = np.radians(135.0)
    loc = lum.locate([0.02 * np.cos(a), 0.02 * np.sin(a), 0.0])
    assert (loc.branch, loc.segment) == ("side", 0)
    assert loc.s == pytest.approx(0.02, abs=1e-12)
    loc = lum.locate([0.01, 0.001, 0.0])
    assert (loc.branch, loc.segment) == ("main", 1)
    assert loc.s == pytest.approx(0.06, abs=1e-12)
    np.testing.assert_allclose(loc.offset, [0.0, 0.001, 0.0], atol=1e-15)
    loc = lum.locate([-0.06, 0.0, 0.0])  # behind the entrance: the guide
    assert loc.s == pytest.approx(-0.01, abs=1e-12)


def test_pieces_cover_the_outer_corner_of_a_bend():
    # a 90 degree bend: the outer corner point (x, y) = (h, -h) is inside (the joint piece)
    lum = Lumen((Branch("b", [[0, 0, 0], [0.02, 0, 0], [0.02, 0.02, 0]]),), width=W, height=W)
    h = 0.5 * W - 1e-4
    assert lum.clearance([0.02 + h, -h, 0.0]) == pytest.approx(1e-4, abs=1e-15)
    # and not past it
    assert lum.clearance([0.02 + h + 2e-4, -h, 0.0]) < 0.0


def test_circle_radius_per_point_varies_linearly():
    lum = Lumen(
        (Branch("v", [[0, 0, 0], [0.01, 0, 0]], radii=[2e-3, 1e-3]),), cross_section="circle"
    )
    slope = 0.1  # radius falls 1 mm over 10 mm
    c = lum.clearance([0.005, 0.0, 0.0])
    assert c == pytest.approx(1.5e-3 / np.sqrt(1 + slope**2), rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        (
            {"branches": (Branch("a", [[0, 0, 0], [0.01, 0, 0]]),), "width": -1e-3, "height": W},
            "width",
        ),
        ({"branches": (Branch("a", [[0, 0, 0], [0.01, 0, 0]]),), "width": W}, "height"),
        (
            {
                "branches": (
                    Branch("a", [[0, 0, 0], [0.01, 0, 0]]),
                    Branch("b", [[0, 1, 0], [1, 1, 0]]),
                ),
                "width": W,
                "height": W,
            },
            "branches[1].points[0]",
        ),
        (
            {"branches": (Branch("a", [[0, 0, 0], [0.01, 0, 0.01]]),), "width": W, "height": W},
            "branches[0].points[1]",
        ),
        (
            {"branches": (Branch("a", [[0, 0, 0], [0.01, 0, 0]]),), "cross_section": "circle"},
            "branches[0].radii",
        ),
        (
            {"branches": (Branch("a", [[0, 0, 0], [0.01, 0, 0]]),), "cross_section": "oval"},
            "cross_section",
        ),
        (
            {
                "branches": (Branch("a", [[0, 0, 0], [0.01, 0, 0]]),),
                "width": W,
                "height": W,
                "entrance": "x",
            },
            "entrance",
        ),
        (
            {
                "branches": (Branch("a", [[0, 0, 0], [0.01, 0, 0], [0.0103, 0.001, 0]]),),
                "width": W,
                "height": W,
            },
            "branches[0].points[2]",
        ),
    ],
)
def test_bad_lumens_name_the_key(kwargs, key):
    with pytest.raises(InputError) as err:
        Lumen(**kwargs)
    assert err.value.key == key


@pytest.mark.parametrize(
    ("points", "radii", "key"),
    [
        ([[0, 0, 0], [0, 0, 0]], None, "points[1]"),
        ([[0, 0, 0]], None, "points"),
        ([[0, 0, 0], [1, 0, float("nan")]], None, "points[1][2]"),
        ([[0, 0, 0], [1, 0, 0]], [1e-3, -1e-3], "radii[1]"),
        ([[0, 0, 0], [1, 0, 0]], [1e-3], "radii"),
    ],
)
def test_bad_branches_name_the_key(points, radii, key):
    with pytest.raises(InputError) as err:
        Branch("a", points, radii)
    assert err.value.key == key


def test_narrower_than_the_robot_and_outside_are_bad_input():
    lum = y_junction()
    with pytest.raises(InputError) as err:
        lum.check_robot(2.6e-3)
    assert err.value.key == "lumen.width"
    lum.check_robot(1.5e-3)
    with pytest.raises(InputError) as err:
        lum.check_inside([0.01, 0.0015, 0.0], 1.5e-3)
    assert err.value.key == "base.position"
    lum.check_inside([0.01, 0.0009, 0.0], 1.5e-3)


def test_piece_gradients_are_the_derivatives_of_the_rows():
    from magchain.lumen.geometry import piece_gradients, piece_rows

    lum = Lumen(
        (
            Branch(
                "v",
                [[0, 0, 0], [0.01, 0.001, 0], [0.02, 0.004, 0.002]],
                radii=[2e-3, 1.5e-3, 1.8e-3],
            ),
        ),
        cross_section="circle",
    )
    rect = y_junction(120.0)
    rng = np.random.default_rng(1)
    for lumen in (lum, rect):
        table = lumen.piece_table(0.4e-3, 1e-3)
        for c in table:
            q = rng.normal(size=3)
            grad = piece_gradients(c, q)
            h = 1e-6
            for k in range(3):
                e = np.eye(3)[k] * h
                fd = (np.array(piece_rows(c, q + e)) - np.array(piece_rows(c, q - e))) / (2 * h)
                np.testing.assert_allclose(grad[:, k], fd, rtol=1e-6, atol=1e-6)
