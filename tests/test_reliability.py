"""Bad input, outputs and interrupts: every defect once found by hand, as a regression test.

Each case runs the command in-process (``magchain.cli.main``) and checks the exit status, the
one line on standard error naming the key the user wrote, and that an existing output is left
as it was. The solvers are replaced by a function that fails the test where a case must be
refused before any work.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from magchain import api as solve_command  # the solve command solves through the API
from magchain.cli import main
from magchain.errors import InputError
from magchain.outputs import Outputs, check_output, write_text
from magchain.robots import BallChain, ParticleRod, TipMagnetRod
from magchain.scene import Base, Gravity, Magnet, PlanSettings, UniformField
from magchain.targets import read_targets
from magchain.validate import RANGES, in_range

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
DOWN = (PROBLEMS / "validation_down.toml").read_text()
PLAN = PROBLEMS / "plan_validation.toml"
OLD = '{"earlier": "result"}\n'


@pytest.fixture
def no_solve(monkeypatch):
    """Fail the test if a command gets as far as solving."""

    def refuse(*args, **kwargs):
        raise AssertionError("the command solved although its input is bad")

    monkeypatch.setattr(solve_command, "solve_scene", refuse)
    monkeypatch.setattr(solve_command, "plan", refuse)


def _run(capsys, *argv: str) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return code, err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err
    return lines[0]


# -- 1. finite but absurd values --------------------------------------------------------------
SCENE_EDITS = [
    (
        "huge-diameter",
        "sphere_diameter = 3.175e-3",
        "sphere_diameter = 1e300",
        "robot.sphere_diameter",
    ),
    (
        "tiny-diameter",
        "sphere_diameter = 3.175e-3",
        "sphere_diameter = 1e-300",
        "robot.sphere_diameter",
    ),
    (
        "huge-remanence",
        "sphere_remanence = 1.32",
        "sphere_remanence = 1e3",
        "robot.sphere_remanence",
    ),
    ("heavy", "sphere_mass = 0.13e-3", "sphere_mass = 1e9", "robot.sphere_mass"),
    (
        "stiff",
        "skin_youngs_modulus = 42.7e3",
        "skin_youngs_modulus = 1e20",
        "robot.skin_youngs_modulus",
    ),
    ("thick", "skin_thickness = 0.5e-3", "skin_thickness = 1e6", "robot.skin_thickness"),
    ("many-spheres", "spheres = 10", "spheres = 10000", "robot.spheres"),
    ("magnet-length", "length = 38.1e-3", "length = 1e300", "magnet.length"),
    ("magnet-remanence", "remanence = 1.48", "remanence = 1e-300", "magnet.remanence"),
    ("base", "position = [0.0, 0.0, 0.0]", "position = [1e300, 0.0, 0.0]", "base.position[0]"),
    (
        "gravity",
        "acceleration = [0.0, 0.0, -9.81]",
        "acceleration = [0.0, 0.0, -1e300]",
        "gravity.acceleration[2]",
    ),
    (
        "step-magnet",
        "position = [0.275, 0.0, -0.070096189]",
        "position = [1e300, 0.0, 0.0]",
        "steps[1].magnet.position[0]",
    ),
    ("tolerance", "tolerance = 1e-5", "tolerance = 1e-300", "model.tolerance"),
]


@pytest.mark.parametrize(
    ("case", "old", "new", "key"), SCENE_EDITS, ids=[c[0] for c in SCENE_EDITS]
)
def test_absurd_scene_value_is_bad_input_naming_the_key(
    tmp_path, capsys, no_solve, case, old, new, key
):
    assert old in DOWN
    scene = tmp_path / "s.toml"
    scene.write_text(DOWN.replace(old, new, 1))
    out = tmp_path / "out.json"
    out.write_text(OLD)
    code, err = _run(capsys, "solve", scene, "--out", out)
    line = _one_line(err)
    assert code == 2
    assert line.startswith(f"magchain: error: {scene}: {key}: ")
    assert out.read_text() == OLD
    if case == "many-spheres":
        assert "--large" in line


def test_large_problem_runs_with_large(tmp_path, capsys, monkeypatch):
    """``--large`` lets a refused size through to the solve (here stubbed)."""
    scene = tmp_path / "s.toml"
    scene.write_text(DOWN.replace("spheres = 10", "spheres = 60"))
    called = []
    monkeypatch.setattr(
        solve_command,
        "solve_scene",
        lambda s, *a, **k: called.append(s) or (_ for _ in ()).throw(InputError("x", "stop")),
    )
    code, err = _run(capsys, "solve", scene)
    assert code == 2 and "--large" in err and not called
    code, err = _run(capsys, "solve", scene, "--large")
    assert called and called[0].robot.spheres == 60


@pytest.mark.parametrize(
    ("build", "key"),
    [
        (lambda: BallChain(3, 1e300, 0.01), "sphere_diameter"),
        (lambda: BallChain.from_remanence(3, 1e-300, 1.3), "sphere_diameter"),
        (lambda: BallChain(3, 3e-3, 1e300), "sphere_moment"),
        (lambda: BallChain(10**30, 3e-3, 0.01), "spheres"),
        (lambda: BallChain(3, 3e-3, 0.01, sphere_mass=10**400), "sphere_mass"),
        (lambda: TipMagnetRod(0.02, 1e-3, 1e30, 0.9e-3, 1e-3, 1e-3), "youngs_modulus"),
        (lambda: ParticleRod(1e300, 1e-3, 1e5, 0.4), "length"),
        (lambda: Magnet(0.01, 0.01, 1.0, (0.0, 1e300, 0.0), (1, 0, 0)), "position[1]"),
        (lambda: Magnet.from_remanence(1e-300, 0.01, 1.4, (0, 0, 0), (1, 0, 0)), "diameter"),
        (lambda: UniformField(1e3, (0, 0, 1)), "strength"),
        (lambda: Gravity((0, 0, -1e300)), "acceleration[2]"),
        (lambda: Base((0, 0, -1e300)), "position[2]"),
        (lambda: PlanSettings(target=(1e300, 0, 0)), "target[0]"),
        (lambda: PlanSettings(tolerance=1e-300), "tolerance"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_in_code_construction_checks_the_same_ranges(build, key):
    with pytest.raises(InputError) as info:
        build()
    assert info.value.key == key
    assert "must be" in info.value.message


def test_every_range_is_enforced_at_its_bounds():
    for kind, q in RANGES.items():
        assert in_range("k", q.low, kind) == q.low
        assert in_range("k", q.high, kind) == q.high
        for bad in (q.high * 1.001 + 1e-300, q.low - abs(q.low) * 0.001 - 1e-300):
            if q.zero and bad == 0.0:
                continue
            with pytest.raises(InputError, match=f"must be .*{q.what}") as info:
                in_range("k", bad, kind)
            assert info.value.key == "k"


def test_plan_target_out_of_range(capsys, no_solve):
    code, err = _run(capsys, "plan", PLAN, "--target", "1e300", "0", "0")
    assert code == 2 and "--target: x must be a coordinate" in _one_line(err)


def test_workspace_absurd_angle_step(tmp_path, capsys, no_solve):
    code, err = _run(
        capsys, "workspace", PROBLEMS / "design_comparison.toml", "--angle-step", "1e-300"
    )
    assert code == 2 and "--angle-step" in _one_line(err)


# -- 2. outputs checked before any work ---------------------------------------------------------
@pytest.mark.parametrize("plot", ["fig", "fig.xyz", "nofolder/fig.png", "."])
@pytest.mark.parametrize("command", ["solve", "plan", "workspace"])
def test_bad_plot_refused_before_any_work(tmp_path, capsys, no_solve, monkeypatch, command, plot):
    monkeypatch.chdir(tmp_path)
    scene = {
        "solve": PROBLEMS / "validation_down.toml",
        "plan": PLAN,
        "workspace": PROBLEMS / "design_comparison.toml",
    }[command]
    out = tmp_path / "o.json"
    out.write_text(OLD)
    code, err = _run(capsys, command, scene, "--out", out, "--plot", plot)
    assert code == 2 and "--plot" in _one_line(err)
    assert out.read_text() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.json"]


def test_out_naming_an_input_is_refused(tmp_path, capsys, no_solve):
    scene = tmp_path / "s.toml"
    scene.write_text(DOWN)
    code, err = _run(capsys, "solve", scene, "--out", scene)
    assert code == 2 and "--out" in _one_line(err)
    assert scene.read_text() == DOWN
    csv = tmp_path / "t.csv"
    csv.write_text("0.02,0,-0.01\n")
    code, err = _run(
        capsys, "plan", PLAN, "--targets", csv, "--plot", csv.with_suffix(".png"), "--out", csv
    )
    assert code == 2 and "--out" in _one_line(err)
    assert csv.read_text() == "0.02,0,-0.01\n"


def test_out_and_plot_must_differ(tmp_path, capsys, no_solve):
    code, err = _run(
        capsys,
        "solve",
        PROBLEMS / "validation_down.toml",
        "--out",
        tmp_path / "a.png",
        "--plot",
        tmp_path / "a.png",
    )
    assert code == 2 and "--plot" in _one_line(err)


def test_failed_figure_leaves_every_old_output(tmp_path, capsys, monkeypatch):
    """The JSON is held back until the figure is written: a figure that fails keeps both."""
    import magchain.plots.scene

    def broken(*args, **kwargs):
        raise RuntimeError("drawing failed")

    monkeypatch.setattr(magchain.plots.scene, "solve_figure", broken)
    scene = tmp_path / "s.toml"
    scene.write_text(
        "[robot]\nspheres = 2\nsphere_diameter = 3e-3\nsphere_moment = 0.0176\n"
        "[field]\nstrength = 0.01\ndirection = [0.0, 1.0, 0.0]\n"
    )
    out, png = tmp_path / "o.json", tmp_path / "o.png"
    out.write_text(OLD)
    png.write_bytes(b"old png")
    code, err = _run(capsys, "solve", scene, "--out", out, "--plot", png)
    assert code == 3 and "drawing failed" in err
    assert out.read_text() == OLD and png.read_bytes() == b"old png"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.json", "o.png", "s.toml"]


def test_outputs_batch_discards_on_error(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.txt"
    a.write_text(OLD)
    with pytest.raises(KeyboardInterrupt), Outputs() as out:
        out.json(a, {"new": 1})
        out.text(b, "new")
        raise KeyboardInterrupt
    assert a.read_text() == OLD and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_check_output_kinds(tmp_path):
    check_output(tmp_path / "x.svg", "--plot", "figure")
    check_output(tmp_path / "x.gif", "--animate", "animation")
    with pytest.raises(InputError, match="unknown animation format"):
        check_output(tmp_path / "x.avi", "--animate", "animation")
    with pytest.raises(InputError, match="is a directory"):
        check_output(tmp_path, "--out")


# -- 3. a scene that is not UTF-8 -----------------------------------------------------------------
def test_scene_not_utf8_is_bad_input(tmp_path, capsys, no_solve):
    scene = tmp_path / "l1.toml"
    scene.write_bytes(
        b"# M\xfcller\n[robot]\nspheres = 3\nsphere_diameter = 3e-3\nsphere_moment = 0.0176\n"
    )
    code, err = _run(capsys, "solve", scene)
    line = _one_line(err)
    assert code == 2 and str(scene) in line and "UTF-8" in line and "0xfc" in line


# -- 5. strict CSV -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "where", "says"),
    [
        ("0.028,O.0,-0.0107\n0.0275,0.0031,-0.0114\n", "line 1", "y must be a number"),
        ("a,b,c\n0.0275,0.0031,-0.0114\n", "line 1", "x must be a number"),
        ("# c\n\nx,y,z\n0.01,0,0\n0.02,0\n", "line 5", "3 columns"),
        ("x,y,z\n0.01,0,0\nx,y,z\n", "line 3", "x must be a number"),
        ("0.01,0,0\n0.01,0,1e300\n", "line 2", "z must be a coordinate"),
        ("0.01,0,inf\n", "line 1", "z must be finite"),
        ("x,y,z\n", None, "holds no targets"),
    ],
    ids=["typo-first-row", "unknown-header", "short-row", "second-header", "huge", "inf", "empty"],
)
def test_targets_csv_is_strict(tmp_path, text, where, says):
    f = tmp_path / "t.csv"
    f.write_text(text)
    with pytest.raises(InputError) as info:
        read_targets(f)
    assert says in info.value.message
    assert info.value.key == (f"{f}: {where}" if where else str(f))


def test_targets_csv_header_names(tmp_path):
    f = tmp_path / "t.csv"
    for header in ("x,y,z", "X, Y, Z", "x_m,y_m,z_m", "x (m),y (m),z [m]"):
        f.write_text(f"# targets\n{header}\n0.01,0.02,-0.03\n")
        np.testing.assert_array_equal(read_targets(f), [[0.01, 0.02, -0.03]])
    f.write_bytes(b"0.01,0,0\n\xff\n")
    with pytest.raises(InputError, match="not UTF-8"):
        read_targets(f)


def test_plan_with_typo_in_first_row_exits_2(tmp_path, capsys, no_solve):
    f = tmp_path / "t.csv"
    f.write_text("0.028,O.0,-0.0107\n0.0275,0.0031,-0.0114\n")
    code, err = _run(capsys, "plan", PLAN, "--targets", f)
    assert code == 2 and f"{f}: line 1: y must be a number" in _one_line(err)


# -- 6. permissions -------------------------------------------------------------------------------
@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_new_output_gets_the_umask_mode(tmp_path, mask):
    old = os.umask(mask)
    try:
        write_text(tmp_path / "new.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.txt").stat().st_mode) == 0o666 & ~mask


def test_replaced_output_keeps_its_mode(tmp_path):
    path = tmp_path / "kept.json"
    path.write_text(OLD)
    path.chmod(0o640)
    write_text(path, json.dumps({"new": 1}))
    assert stat.S_IMODE(path.stat().st_mode) == 0o640
    assert json.loads(path.read_text()) == {"new": 1}


# -- solver bounds and chatter -------------------------------------------------------------------
SMALL = (
    "[robot]\nspheres = 3\nsphere_diameter = 3.175e-3\nsphere_remanence = 1.32\n"
    "[field]\nstrength = 0.02\ndirection = [-1.0, 0.3, 0.0]\n"
)


def test_wall_time_bound_is_a_status_not_a_hang(tmp_path, capsys, monkeypatch):
    """A solve that reaches its wall-time bound ends as data: the status in the JSON, exit 1."""
    import functools

    from magchain.scenes import solve as scenes_solve
    from magchain.solve.forward import SolverOptions

    scene = tmp_path / "s.toml"
    scene.write_text(SMALL)
    bounded = functools.partial(
        scenes_solve.solve_scene, options=SolverOptions(max_wall_time=1e-6, descent_max_iter=0)
    )
    monkeypatch.setattr(solve_command, "solve_scene", bounded)
    out = tmp_path / "out.json"
    code, err = _run(capsys, "solve", scene, "--out", out)
    step = json.loads(out.read_text())["steps"][0]
    assert code == 1, err
    assert step["success"] is False and step["status"] == "Maximum_WallTime_Exceeded"


def test_ipopt_options_bounded_and_silent_unless_verbose(monkeypatch):
    from magchain.solve.ipopt import MAX_WALL_TIME_S, ipopt_options

    monkeypatch.delenv("MAGCHAIN_VERBOSE", raising=False)
    quiet = ipopt_options(1e-8, 100)
    assert quiet["ipopt.max_iter"] == 100 and quiet["ipopt.max_wall_time"] == MAX_WALL_TIME_S
    assert quiet["ipopt.print_level"] == 0 and quiet["show_eval_warnings"] is False
    monkeypatch.setenv("MAGCHAIN_VERBOSE", "1")
    loud = ipopt_options(1e-8, 100, mu_strategy="adaptive")
    assert loud["ipopt.print_level"] > 0 and loud["show_eval_warnings"] is True
    assert loud["ipopt.mu_strategy"] == "adaptive"


def test_magnet_inside_the_chain_is_silent(tmp_path, capfd):
    """The solver's own warnings (NaN at the singular start) reach the terminal only with
    --verbose; the failure is the JSON's status and exit 1."""
    scene = tmp_path / "inside.toml"
    scene.write_text(
        SMALL + "[magnet]\ndiameter = 0.01\nlength = 0.01\nmoment = 1.0\n"
        "position = [3.175e-3, 0.0, 0.0]\ndirection = [1.0, 0.0, 0.0]\n"
    )
    out = tmp_path / "out.json"
    assert main(["solve", str(scene), "--out", str(out)]) == 1
    err = capfd.readouterr().err
    assert err == "", err
    assert json.loads(out.read_text())["steps"][0]["success"] is False
