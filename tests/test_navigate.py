"""Quasi-static insertion and `magchain navigate`: the insertion force, jams, steering, the CLI."""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from magchain.cli import main
from magchain.models.base import PARAM_SLICES, pack_params
from magchain.navigation import insertion as ins
from magchain.navigation.scene_io import load_navigation, parse_navigation
from magchain.navigation.settings import InsertionSettings

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"

SHORT_CHAIN = {
    "design": "ball_chain",
    "spheres": 4,
    "sphere_diameter": 3.175e-3,
    "sphere_remanence": 1.32,
    "skin_youngs_modulus": 42.7e3,
    "skin_thickness": 0.5e-3,
}
TUBE = {"outer_diameter": 2.7e-3, "inner_diameter": 1.9e-3, "youngs_modulus": 0.3e9}
CHANNEL = {"cross_section": "rectangle", "width": 5e-3, "height": 5e-3, "entrance": "main"}


def _scene(**over):
    data = {
        "name": "test",
        "robot": dict(SHORT_CHAIN),
        "lumen": {
            **CHANNEL,
            "branches": [
                {"name": "main", "points": [[-0.02, 0, 0], [0, 0, 0], [0.02, 0, 0]]},
                {"name": "side", "points": [[0, 0, 0], [0, 0.02, 0]]},
            ],
        },
        "insertion": {"start": 0.008, "stop": 0.014, "step": 0.5e-3},
        "tube": dict(TUBE),
        "field": {"strength": 0.04, "direction": [1.0, 0.0, 0.0]},
        "steer": {"target": "side"},
    }
    for k, v in over.items():
        if v is None:
            data.pop(k, None)
        else:
            data[k] = v
    return data


def _write(tmp_path: Path, data: dict, name: str = "scene.toml") -> Path:
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list | tuple):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + "}"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = []
    tables = []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {val(v)}")
    for k, v in tables:
        if isinstance(v, list):
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{a} = {val(b)}" for a, b in item.items()]
            continue
        lines.append(f"[{k}]")
        subs = []
        for a, b in v.items():
            if isinstance(b, list) and b and isinstance(b[0], dict):
                subs.append((a, b))
            else:
                lines.append(f"{a} = {val(b)}")
        for a, b in subs:
            for item in b:
                lines.append(f"[[{k}.{a}]]")
                lines += [f"{c} = {val(d)}" for c, d in item.items()]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    tomllib.loads(path.read_text())  # the writer itself must produce TOML
    return path


def test_insertion_force_is_the_derivative_of_the_minimum_energy():
    """F = dE*/ds from the multipliers (envelope theorem) against a central difference of E*
    over two solves at s ± δ, at steps where the chain presses on the walls of a bend."""
    data = _scene(
        field={"strength": 0.04, "direction": [0.0, 1.0, 0.0]},
        insertion={"start": 0.018, "stop": 0.0235, "step": 0.5e-3},
        steer={"target": "side", "policy": "fixed"},
    )
    nav = parse_navigation(data)
    run = ins.insert(nav)
    assert run.steps[-1].equilibrium.success
    built = ins._build(nav, "newton", None)
    robot_len = nav.scene.robot.length
    checked = 0
    for step in run.steps[2:]:
        eq = step.equilibrium
        assignment = _assignment_of(built, run, step)
        d = 1e-6
        energies = []
        for s in (step.inserted - d, step.inserted + d):
            p = pack_params(ins._clamp(nav, s, robot_len, built.tube_length), step.env)
            sol = built.solver.solve(built.walls.full(p, assignment), eq.x, eq.lam_g)
            assert sol.success
            energies.append(sol.energy["total"])
        fd = (energies[1] - energies[0]) / (2 * d)
        assert step.insertion_force == pytest.approx(fd, rel=1e-4, abs=1e-7)
        checked += abs(fd) > 1e-4
    assert checked >= 1, "no step with a wall force to check"


def _assignment_of(built, run, step):
    """The wall pieces of a step's solution: the piece holding each node most deeply."""
    from magchain.lumen.contact import initial_assignment

    return initial_assignment(built.walls, np.asarray(step.equilibrium.positions))


def test_insertion_force_positive_and_rising_at_a_dead_end():
    """A chain pushed into the closed end of a straight channel: the walls resist, the force
    climbs while the tip stands still, and the insertion stops as stuck."""
    data = _scene(
        lumen={**CHANNEL, "branches": [{"name": "main", "points": [[0, 0, 0], [0.016, 0, 0]]}]},
        field=None,
        insertion={"start": 0.010, "stop": 0.026, "step": 0.5e-3},
        steer={"target": "main", "policy": "fixed"},
    )
    run = ins.insert(parse_navigation(data))
    forces = np.array([s.insertion_force for s in run.steps])
    tips = np.array([s.equilibrium.tip[0] for s in run.steps])
    touched = np.maximum.accumulate(tips >= 0.016 - 1e-6)  # from the tip's first touch on
    assert np.all(np.abs(forces[~touched]) < 1e-6), "no force before the tip meets the end"
    pushed = forces[touched][1:]  # beyond the step at which it just touches
    assert pushed.size >= 4
    assert np.all(pushed > 0.0)
    assert pushed[-1] == pushed.max() and pushed[-1] > 10.0 * pushed[0]
    assert np.mean(np.diff(pushed) > 0.0) >= 0.8  # rising, but for the odd buckling step
    assert run.status == "stuck"
    assert run.steps[-1].stuck
    assert np.all(tips <= 0.016 + 1e-9)


def test_walls_are_never_penetrated_and_the_tube_follows():
    run = ins.insert(parse_navigation(_scene()))
    for step in run.steps:
        assert step.clearance > -1e-9
    last = run.steps[-1].equilibrium
    tube = np.asarray(last.positions)[run.tube_rows]
    np.testing.assert_allclose(tube[-1], last.positions[0], atol=1e-12)
    # the clamp is on the entrance axis, inserted - robot - tube behind the entrance
    nav = run.scene
    expect = (run.steps[-1].inserted - nav.scene.robot.length - run.tube_length) * np.array(
        [1.0, 0.0, 0.0]
    ) + np.array([-0.02, 0.0, 0.0])
    np.testing.assert_allclose(tube[0], expect, atol=1e-12)


def test_uniform_field_policy_steers_into_the_side_branch():
    """The policy's field is along the entrance first, then along the side branch; the 90 deg
    side branch is entered."""
    data = _scene(
        insertion={"start": 0.008, "stop": 0.026, "step": 0.5e-3},
        steer={"target": "side", "lead": 3e-3},
    )
    run = ins.insert(parse_navigation(data))
    first = run.steps[0].env.field.direction
    np.testing.assert_allclose(first, [1.0, 0.0, 0.0], atol=1e-12)
    last = run.steps[-1].env.field.direction
    np.testing.assert_allclose(last, [0.0, 1.0, 0.0], atol=1e-12)
    assert run.status == "entered"
    assert run.steps[-1].tip_branch == "side"


def test_explicit_steps_switch_the_field_at_their_insertion(tmp_path):
    data = _scene(
        field=None,
        steps=[
            {"inserted": 0.0, "field": {"strength": 0.04, "direction": [1.0, 0.0, 0.0]}},
            {"inserted": 0.010, "field": {"direction": [0.0, 1.0, 0.0]}},
        ],
        insertion={"start": 0.008, "stop": 0.011, "step": 0.5e-3},
    )
    nav = parse_navigation(data)
    assert nav.steer.policy == "fixed"
    run = ins.insert(nav)
    dirs = {round(s.inserted, 6): s.env.field.direction for s in run.steps}
    np.testing.assert_allclose(dirs[0.0095], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(dirs[0.01], [0.0, 1.0, 0.0], atol=1e-12)
    assert all(s.env.field.strength == 0.04 for s in run.steps)


def test_navigate_cli_on_a_shipped_channel(tmp_path, capsys):
    """`magchain navigate` on the 90 deg channel (a shortened insertion): JSON, figure, GIF."""
    data = tomllib.loads((PROBLEMS / "channel_90.toml").read_text())
    data["insertion"] = {"start": 0.015, "stop": 0.017, "step": 0.5e-3}
    scene = _write(tmp_path, data)
    out, png, gif = tmp_path / "nav.json", tmp_path / "nav.png", tmp_path / "nav.gif"
    code = main(
        ["navigate", str(scene), "--out", str(out), "--plot", str(png), "--animate", str(gif)]
    )
    doc = json.loads(out.read_text())
    assert code == 1 and doc["status"] == "missed"  # the tip has not reached the junction yet
    assert doc["target"] == "side"
    assert len(doc["steps"]) == 5
    keys = {
        "inserted",
        "success",
        "stable",
        "snap",
        "positions",
        "dipoles",
        "tip",
        "tip_branch",
        "contacts",
        "insertion_force",
        "field",
        "magnet",
        "tube",
    }
    for step in doc["steps"]:
        assert keys <= set(step)
        assert len(step["positions"]) == 10
        assert step["tip_branch"] == "main"
        assert step["field"] is None and step["magnet"] is not None
        assert step["tip_field"]["strength"] == pytest.approx(0.04, rel=0.05)
        assert step["tube"][0][1:] == [0.0, 0.0]
    assert png.stat().st_size > 0 and gif.read_bytes()[:3] == b"GIF"
    assert "test" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"steer": {"target": "nowhere"}}, "steer.target"),
        ({"base": {"position": [0.0, 0.0, 0.0]}}, "base"),
        ({"tube": {**TUBE, "stiffness": 1.0}}, "tube.stiffness"),
        ({"tube": {**TUBE, "inner_diameter": 3e-3}}, "tube.inner_diameter"),
        ({"tube": {**TUBE, "outer_diameter": 6e-3, "inner_diameter": 1e-3}}, "tube.outer_diameter"),
        ({"insertion": {"start": 0.02, "stop": 0.01, "step": 1e-3}}, "insertion.stop"),
        ({"insertion": {"stop": 0.01}}, "insertion.step"),
        ({"steer": {"target": "side", "policy": "random"}}, "steer.policy"),
        ({"steer": {"target": "side", "lead": -1.0}}, "steer.lead"),
        ({"steer": None}, "steer"),
        ({"field": None}, "steer.policy"),
        ({"steps": [{"field": {"direction": [0.0, 1.0, 0.0]}}]}, "steps[0].inserted"),
        # values outside any meaningful range (they would overflow or hang the solvers)
        ({"tube": {**TUBE, "youngs_modulus": 1e300}}, "tube.youngs_modulus"),
        ({"insertion": {"start": 0.008, "stop": 1e300, "step": 1e-3}}, "insertion.stop"),
        ({"insertion": {"start": 0.008, "stop": 0.014, "step": 1e300}}, "insertion.step"),
        ({"insertion": {"start": 0.0, "stop": 90.0, "step": 1e-6}}, "insertion.step"),
        ({"insertion": {"start": 0.008, "stop": 5.0, "step": 1e-3}}, "insertion.stop"),
        ({"steer": {"target": "side", "strength": 1e300}}, "steer.strength"),
        (
            {
                "lumen": {
                    **CHANNEL,
                    "width": 1e300,
                    "branches": [{"name": "main", "points": [[-0.02, 0, 0], [0.02, 0, 0]]}],
                }
            },
            "lumen.width",
        ),
        (
            {
                "lumen": {
                    **CHANNEL,
                    "branches": [{"name": "main", "points": [[-0.02, 0, 0], [1e300, 0, 0]]}],
                }
            },
            "lumen.branches[0].points[1][0]",
        ),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_bad_navigation_input_exits_2_naming_the_key(tmp_path, capsys, change, key):
    scene = _write(tmp_path, _scene(**change))
    code = main(["navigate", str(scene), "--out", str(tmp_path / "o.json"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert f": {key}:" in err and str(scene) in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "o.json").exists()


def test_animate_needs_a_gif(tmp_path, capsys):
    scene = _write(tmp_path, _scene())
    assert main(["navigate", str(scene), "--animate", str(tmp_path / "a.mp4")]) == 2
    assert "--animate" in capsys.readouterr().err


def test_insertion_lengths_cover_start_to_stop():
    s = InsertionSettings(0.01, 0.02, 0.003).lengths
    assert s[0] == 0.01 and s[-1] == pytest.approx(0.02)
    assert np.all(np.diff(s) <= 0.003 + 1e-15) and len(s) == 5


def test_clamp_parameter_is_the_insertion():
    nav = parse_navigation(_scene())
    built = ins._build(nav, "newton", None)
    p = pack_params(
        ins._clamp(nav, 0.01, nav.scene.robot.length, built.tube_length), nav.scene.steps[0]
    )
    clamp = p[PARAM_SLICES["base_pos"]]
    assert clamp[0] == pytest.approx(-0.02 + 0.01 - nav.scene.robot.length - built.tube_length)
    assert replace(nav.insertion, stop=0.02).stop == 0.02


def test_newton_insertion_through_contact_changes_equals_ipopt():
    """The shipped 90 deg channel over the first contacts with the plate and the bend: the
    Newton method (active-set updates, dependent wall rows, legs subdivided before IPOPT is
    called) gives IPOPT's shapes and insertion forces, and IPOPT solves only a few legs."""
    nav = load_navigation(PROBLEMS / "channel_90.toml")
    nav = replace(nav, insertion=replace(nav.insertion, stop=0.021, stop_when_entered=False))
    by_newton, by_ipopt = ins.insert(nav), ins.insert(nav, method="ipopt")
    assert len(by_newton.steps) == len(by_ipopt.steps) == 13
    for a, b in zip(by_newton.steps, by_ipopt.steps, strict=True):
        assert a.equilibrium.success and a.equilibrium.stable
        np.testing.assert_allclose(a.equilibrium.positions, b.equilibrium.positions, atol=1e-9)
        assert a.insertion_force == pytest.approx(b.insertion_force, rel=1e-6, abs=1e-9)
    statuses = [step.equilibrium.status for step in by_newton.steps]
    assert statuses.count("Newton_Converged") >= 10  # 9 without the subdivision, 0 without
    # the independent rows
    assert any(step.equilibrium.substeps > 1 for step in by_newton.steps)


@pytest.mark.parametrize("angle", [90, 120, 135, 150, 165])
def test_shipped_channels_keep_every_node_inside(angle):
    """Every step of every shipped channel: no node closer to a wall than its radius (1e-9 m),
    every step converged and stable, the tube's end on the robot's base."""
    run = ins.insert(load_navigation(PROBLEMS / f"channel_{angle}.toml"))
    for step in run.steps:
        assert step.clearance > -1e-9
        assert step.equilibrium.success and step.equilibrium.stable
        pos = np.asarray(step.equilibrium.positions)
        np.testing.assert_allclose(pos[run.tube_rows][-1], pos[0], atol=1e-9)


def test_solve_on_a_navigation_scene_points_to_navigate(capsys):
    assert main(["solve", str(PROBLEMS / "channel_90.toml")]) == 2
    assert "insertion: this is a navigation scene" in capsys.readouterr().err
