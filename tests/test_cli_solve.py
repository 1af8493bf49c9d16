"""``magchain solve`` end to end, in-process, on the shipped scenes and on bad input."""

from __future__ import annotations

import functools
import itertools
import json
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from magchain import api
from magchain.cli import main
from magchain.scene_io import load_scene
from magchain.scenes import solve as scene_solve
from magchain.solve.forward import SolverOptions

CONTRACT_STEP_KEYS = {
    "success",
    "status",
    "stable",
    "positions",
    "dipoles",
    "tip",
    "energy",
    "iterations",
    "solve_time_s",
}
ENERGY_KEYS = {"total", "chain", "external", "skin", "gravity"}
CONVERGED_STATUSES = {
    "Solve_Succeeded",
    "Solved_To_Acceptable_Level",
    "Newton_Converged",
    "Descent_Converged",
}
"""Statuses of a converged step: IPOPT's two and the Newton and descent methods' own."""

SMALL_SCENE = """\
name = "small"
[robot]
spheres = 3
sphere_diameter = 3.175e-3
sphere_remanence = 1.32
[field]
strength = 0.02
direction = [0.0, 1.0, 0.0]
"""


def _exact_external(robot, env, positions, dipoles) -> float:
    """−Σ m uᵢ·(B_uniform + B_cylinder(pᵢ)) in J, the magnet's field from magpylib's Cylinder."""
    import magpylib
    from scipy.spatial.transform import Rotation

    mag = env.magnet
    rot = Rotation.align_vectors([mag.direction], [[0.0, 0.0, 1.0]])[0]
    cyl = magpylib.magnet.Cylinder(
        polarization=(0.0, 0.0, mag.remanence),
        dimension=(mag.diameter, mag.length),
        position=mag.position,
        orientation=rot,
    )
    b = cyl.getB(np.asarray(positions)) + env.field_vector
    return float(-robot.sphere_moment * np.sum(np.asarray(dipoles) * b))


@pytest.fixture(scope="module", params=["validation_down", "validation_up"])
def shipped(request, problems_dir, tmp_path_factory):
    """Run ``magchain solve`` once per shipped scene; (scene, exit status, JSON, figure path)."""
    path = problems_dir / f"{request.param}.toml"
    out_dir = tmp_path_factory.mktemp(request.param)
    out, plot = out_dir / "result.json", out_dir / "shape.png"
    code = main(["solve", str(path), "--out", str(out), "--plot", str(plot)])
    return load_scene(path), code, json.loads(out.read_text()), plot


def test_shipped_scene_converges_with_contract_json(shipped):
    scene, code, data, _ = shipped
    assert code == 0
    assert {"scene", "design", "steps"} <= set(data)
    assert data["scene"] == scene.name and data["design"] == "ball_chain"
    assert len(data["steps"]) == len(scene.steps)
    for env, step in zip(scene.steps, data["steps"], strict=True):
        assert CONTRACT_STEP_KEYS <= set(step)
        assert set(step["energy"]) == ENERGY_KEYS
        assert step["success"] is True and step["stable"] is True
        assert step["status"] in CONVERGED_STATUSES
        assert step.get("label", "") == env.label


def test_shipped_scene_shapes_are_physical(shipped, reference_energy):
    scene, _, data, _ = shipped
    robot, base = scene.robot, scene.base
    d, n = robot.sphere_diameter, robot.spheres
    for env, step in zip(scene.steps, data["steps"], strict=True):
        p, u = np.asarray(step["positions"]), np.asarray(step["dipoles"])
        assert p.shape == (n, 3) and u.shape == (n, 3)
        np.testing.assert_allclose(p[0], base.position, atol=1e-15)
        np.testing.assert_allclose(u[0], base.direction, atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), d, rtol=1e-7)
        np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=1e-7)
        for i in range(n):
            for j in range(i + 2, n):
                assert np.linalg.norm(p[j] - p[i]) >= d * (1.0 - 1e-7)
        last = (p[-1] - p[-2]) / np.linalg.norm(p[-1] - p[-2])
        np.testing.assert_allclose(step["tip"], p[-1] + 0.5 * d * last, atol=1e-12)
        energy = step["energy"]
        # the reported terms are the energy of the reported shape (independent formulas)
        ref = reference_energy(robot, base, env, p, u)
        if "exact" in data["model"]["name"]:  # solved with the exact cylinder field
            ref["total"] += _exact_external(robot, env, p, u) - ref["external"]
            ref["external"] = _exact_external(robot, env, p, u)
        for key in ENERGY_KEYS:
            assert energy[key] == pytest.approx(ref[key], rel=1e-7, abs=1e-12)
        # a planar experiment: the chain stays in the x-z plane of the magnet and gravity
        np.testing.assert_allclose(p[:, 1], 0.0, atol=1e-12)


def test_validation_shapes_follow_the_magnet(shipped):
    scene, _, data, _ = shipped
    tip_z = np.array([s["tip"][2] for s in data["steps"]])
    if scene.name == "validation-down":
        # magnet dipole +x, psi = 0 -> 90 deg: every shape bends down, more at every step
        assert np.all(tip_z < 0.0)
        assert np.all(np.diff(tip_z) < 0.0)
        assert not any(s["snap"] for s in data["steps"])
    else:
        # magnet dipole -x, psi = 90 -> 60 deg: the chain rises against gravity
        assert np.all(tip_z[:3] > 0.0)
        assert np.all(np.diff(tip_z[:3]) > 0.0)
    # a shape that crosses to the other side of the base is a jump: it must be flagged
    for before, after in itertools.pairwise(data["steps"]):
        if np.sign(before["tip"][2]) != np.sign(after["tip"][2]):
            assert after["snap"] is True


def test_solve_draws_a_figure(shipped):
    _, _, _, plot = shipped
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(plot)
    assert image.shape[0] > 200 and image.shape[1] > 200
    # not a blank canvas: the chain, skin and arrows put many colours on it
    pixels = image[::3, ::3].reshape(-1, image.shape[-1])
    assert np.unique(pixels, axis=0).shape[0] > 20


def test_solve_figure_draws_the_result(tmp_path):
    """The figure's spheres are the result's: one circle per sphere and step, centred on the
    solved centres (mm) in each view, of the sphere's radius."""
    from matplotlib.patches import Circle

    from magchain.plots.scene import solve_figure

    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE + "[[steps]]\n[[steps]]\nfield = { strength = 0.05 }\n")
    loaded = load_scene(scene)
    result = scene_solve.solve_scene(loaded)
    fig = solve_figure(loaded, result.steps)
    d = loaded.robot.sphere_diameter
    for ax, (i, j) in zip(fig.axes[:2], ((0, 2), (0, 1)), strict=True):
        circles = [p for p in ax.patches if isinstance(p, Circle)]
        want = np.vstack([1e3 * eq.positions[:, [i, j]] for eq in result.steps])
        np.testing.assert_allclose([c.center for c in circles], want, atol=1e-12)
        np.testing.assert_allclose([c.radius for c in circles], 0.5e3 * d)
    assert np.ptp(np.vstack([eq.positions for eq in result.steps])[:, 1]) > 0.1 * d  # bent


def test_solve_writes_json_to_standard_output(tmp_path, capsys):
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    assert main(["solve", str(scene)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["scene"] == "small" and len(data["steps"]) == 1
    tip = np.asarray(data["steps"][0]["tip"])
    assert tip[1] > 0.0  # bent towards the field


# -- bad input ---------------------------------------------------------------------------------


def _good_out(tmp_path: Path) -> Path:
    out = tmp_path / "out.json"
    out.write_text('{"earlier": "result"}\n')
    return out


@pytest.mark.parametrize(
    ("text", "key"),
    [
        (SMALL_SCENE.replace("spheres = 3", "spheres = 0"), "robot.spheres"),
        (SMALL_SCENE.replace("strength = 0.02", "strength = nan"), "field.strength"),
        (SMALL_SCENE + "colour = 'red'\n", "field.colour"),
        (SMALL_SCENE.replace("[0.0, 1.0, 0.0]", "[0.0, 0.0, 0.0]"), "field.direction"),
    ],
    ids=["zero-spheres", "nan", "unknown-key", "zero-direction"],
)
def test_bad_scene_exits_2_with_one_line_and_keeps_old_output(tmp_path, capsys, text, key):
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    out = _good_out(tmp_path)
    plot = tmp_path / "shape.png"
    code = main(["solve", str(scene), "--out", str(out), "--plot", str(plot)])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert str(scene) in lines[0] and key in lines[0]
    assert "Traceback" not in err
    assert out.read_text() == '{"earlier": "result"}\n'
    assert not plot.exists()


def test_missing_scene_file_exits_2(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    assert main(["solve", str(missing)]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and len(err.strip().splitlines()) == 1


def test_unknown_model_rung_exits_2_naming_the_file(tmp_path, capsys):
    scene = tmp_path / "rung.toml"
    scene.write_text(SMALL_SCENE + '[model]\nfidelity = "k0"\n')
    out = _good_out(tmp_path)
    assert main(["solve", str(scene), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(scene) in err and "model.fidelity" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert out.read_text() == '{"earlier": "result"}\n'


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["solve"])
    assert info.value.code == 2
    assert "usage" in capsys.readouterr().err


def test_non_converging_solve_exits_1_with_failure_json(tmp_path, monkeypatch, capsys):
    scene = tmp_path / "hard.toml"
    scene.write_text(SMALL_SCENE.replace("[0.0, 1.0, 0.0]", "[-1.0, 0.3, 0.0]"))
    # an iteration limit no solve can meet
    limited = functools.partial(
        scene_solve.solve_scene, options=SolverOptions(max_iter=1, descent_max_iter=1)
    )
    monkeypatch.setattr(api, "solve_scene", limited)
    out = tmp_path / "out.json"
    assert main(["solve", str(scene), "--out", str(out)]) == 1
    data = json.loads(out.read_text())
    step = data["steps"][0]
    assert step["success"] is False
    assert step["status"] == "Maximum_Iterations_Exceeded"
    assert step["stable"] is False
    assert "Traceback" not in capsys.readouterr().err


def test_magnet_inside_the_chain_fails_cleanly(tmp_path, capsys):
    """A point-dipole magnet at a sphere's centre: the energy is singular where every solve
    starts. The solve must fail as data (exit 1, JSON written), not crash."""
    scene = tmp_path / "inside.toml"
    scene.write_text(
        SMALL_SCENE
        + "[magnet]\ndiameter = 0.01\nlength = 0.01\nmoment = 1.0\n"
        + "position = [3.175e-3, 0.0, 0.0]\ndirection = [1.0, 0.0, 0.0]\n"
    )
    out = tmp_path / "out.json"
    code = main(["solve", str(scene), "--out", str(out)])
    err = capsys.readouterr().err
    assert "internal error" not in err and "Traceback" not in err
    assert code == 1
    step = json.loads(out.read_text())["steps"][0]
    assert step["success"] is False
    # what could not be computed is null, what could is a number
    assert step["energy"]["total"] is None
    assert isinstance(step["energy"]["chain"], float)


@pytest.mark.parametrize("command", ["solve", "workspace"])
def test_unwritable_output_is_bad_input_before_solving(tmp_path, capsys, monkeypatch, command):
    """An --out or --plot that cannot be written stops the command with exit 2 naming the
    option, before any solve (the solver is never called)."""
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    called = []
    monkeypatch.setattr(api, "solve_scene", lambda *a, **k: called.append(a))
    for option, target in (("--out", blocker / "x.json"), ("--plot", tmp_path)):
        code = main([command, str(scene), option, str(target)])
        err = capsys.readouterr().err
        assert code == 2, err
        assert option in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not called


def test_bench_output_folder_checked_first(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["bench", "--quick", "--out", str(blocker)]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["bench", "--quick", "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err


def test_solve_on_a_workspace_file_says_which_command(capsys):
    path = Path(__file__).resolve().parents[1] / "problems" / "design_comparison.toml"
    assert main(["solve", str(path)]) == 2
    err = capsys.readouterr().err
    assert "magchain workspace" in err and str(path) in err and len(err.strip().splitlines()) == 1
