"""``start = "straight"`` in a ``[[steps]]`` table: the step begins a new sequence."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from magchain.errors import InputError
from magchain.scene_io import parse_scene
from magchain.scenes.solve import solve_scene

SCENE: dict[str, Any] = {
    "robot": {"spheres": 4, "sphere_diameter": 3.175e-3, "sphere_remanence": 1.32},
    "field": {"strength": 0.01, "direction": [0.0, 0.0, 1.0]},
    "steps": [
        {"field": {"direction": [0.0, 0.0, 1.0]}},
        {"field": {"direction": [0.0, -1.0, 1.0]}},
        {"field": {"direction": [0.0, 1.0, 1.0]}},
    ],
}


def test_straight_start_is_the_cold_solve_of_that_step():
    restarted = copy.deepcopy(SCENE)
    restarted["steps"][2]["start"] = "straight"
    alone = copy.deepcopy(SCENE)
    alone["steps"] = [{"field": {"direction": [0.0, 1.0, 1.0]}}]
    chained, fresh, cold = (solve_scene(parse_scene(d)).steps for d in (SCENE, restarted, alone))
    for a, b in zip(fresh[:2], chained[:2], strict=True):  # earlier steps untouched
        np.testing.assert_array_equal(a.positions, b.positions)
    # the same solve as the scene with that step alone, from the straight chain: same
    # iterations, same shape; continued from the previous shape it took another route
    assert (fresh[2].iterations, fresh[2].substeps) == (cold[0].iterations, cold[0].substeps)
    assert (chained[2].iterations, chained[2].substeps) != (cold[0].iterations, cold[0].substeps)
    np.testing.assert_array_equal(fresh[2].positions, cold[0].positions)
    np.testing.assert_allclose(chained[2].positions, cold[0].positions, atol=1e-12)  # no hysteresis
    assert parse_scene(restarted).restarts == (True, False, True)
    assert parse_scene(SCENE).restarts == (True, False, False)


@pytest.mark.parametrize("value", ["bent", 1])
def test_bad_start_names_the_step(value):
    bad = copy.deepcopy(SCENE)
    bad["steps"][1]["start"] = value
    with pytest.raises(InputError, match=r"steps\[1\]\.start"):
        parse_scene(bad)
