"""The design registry: every design is registered once, satisfies the protocol, and no module
outside magchain/designs/ branches on a design's name."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from magchain.designs.registry import DESIGNS, RobotDesign, design_of, register
from magchain.errors import InputError
from magchain.models.factory import build_model
from magchain.scene_io import load_scene

PACKAGE = Path(__file__).resolve().parents[1] / "magchain"


def test_every_design_satisfies_the_protocol_and_names_its_robot_type():
    assert set(DESIGNS) == {"ball_chain", "tip_magnet_rod", "particle_rod"}
    for name, design in DESIGNS.items():
        assert isinstance(design, RobotDesign)
        assert design.name == name
        assert design.robot_type.design == name


@pytest.mark.parametrize(
    "scene", ["validation_down.toml", "tip_magnet_rod.toml", "particle_rod.toml"]
)
def test_shipped_robots_come_from_their_design(problems_dir, scene):
    robot = load_scene(problems_dir / scene).robot
    design = design_of(robot)
    assert isinstance(robot, design.robot_type)
    model = build_model(robot)
    n = int(model.positions.shape[0])
    radii = design.node_radii(robot, n)
    assert radii.shape == (n,) and np.all(radii > 0.0)


def test_registering_twice_or_a_non_design_is_refused():
    with pytest.raises(ValueError, match="registered already"):
        register(DESIGNS["ball_chain"])
    with pytest.raises(TypeError, match="RobotDesign"):
        register(object())  # type: ignore[arg-type]


def test_an_unregistered_design_is_input_error():
    class Other:
        design = "snake"

    with pytest.raises(InputError) as err:
        build_model(Other())
    assert err.value.key == "robot.design"


def _design_name_tests(tree: ast.AST) -> list[int]:
    """Lines comparing something's ``.design`` with ==, != or in."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            ops_ok = all(isinstance(op, ast.Eq | ast.NotEq | ast.In | ast.NotIn) for op in node.ops)
            if ops_ok and any(isinstance(s, ast.Attribute) and s.attr == "design" for s in sides):
                out.append(node.lineno)
    return out


def test_no_module_outside_the_designs_branches_on_a_design_name():
    found = {}
    for path in PACKAGE.rglob("*.py"):
        if "designs" in path.relative_to(PACKAGE).parts:
            continue
        lines = _design_name_tests(ast.parse(path.read_text()))
        if lines:
            found[str(path.relative_to(PACKAGE))] = lines
    assert found == {}


def test_the_name_test_finds_a_design_branch():
    assert _design_name_tests(ast.parse('if robot.design == "ball_chain":\n    pass\n')) == [1]
