"""The public API (``import magchain as mc``): a cheap import, scenes built in code equal to the
same scenes read from TOML (values and errors), results whose JSON is the command line's, byte
for byte, and figures that draw every sphere."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from test_scene_io import BAD, GOOD

import magchain as mc
from magchain.cli import main
from magchain.scene_io import parse_scene

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
TIMING = re.compile(r'("[a-z_]*time_s"): -?[0-9.eE+-]+')


def _untimed(text: str) -> str:
    """JSON text with every timing value (``solve_time_s``, ``time_s``, ...) replaced by 0."""
    return TIMING.sub(r"\1: 0", text)


def _cli_json(tmp_path: Path, *args: str) -> tuple[int, str]:
    out = tmp_path / "cli.json"
    code = main([*args, "--out", str(out)])
    return code, out.read_text()


# -- the package ------------------------------------------------------------------------------
def test_import_is_cheap_and_every_public_name_resolves():
    probe = (
        "import sys, magchain; print(sorted(m for m in ('numpy', 'casadi') if m in sys.modules))"
    )
    env = {"PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"  # nothing numerical until a name is used
    assert sorted(mc.__all__) == sorted(mc._EXPORTS)
    for name in mc.__all__:
        obj = getattr(mc, name)
        assert obj.__doc__, name
        assert name in dir(mc)
    with pytest.raises(AttributeError):
        _ = mc.scene_solve
    # the public functions keep their names beside the subpackages named like them
    from magchain.plan.planner import Planner
    from magchain.solve.forward import SolverOptions
    from magchain.workspace import WorkspaceStudy

    assert Planner and SolverOptions and WorkspaceStudy
    for name in ("solve",):
        assert callable(getattr(mc, name)) and getattr(mc, name).__module__ == "magchain.api"
    assert mc.plan.__module__ == "magchain.api_plan"
    assert mc.workspace.__module__ == "magchain.api_workspace"
    # and magchain.api still hands them out
    from magchain import api

    assert api.plan is mc.plan and api.WorkspaceResult is mc.WorkspaceResult
    with pytest.raises(AttributeError):
        _ = api.navigate


# -- scenes in code: the same objects and the same errors as scene files ----------------------
def _validation_down_in_code() -> mc.Scene:
    chain = mc.BallChain(
        spheres=10,
        sphere_diameter=3.175e-3,
        sphere_remanence=1.32,
        sphere_mass=0.13e-3,
        skin_youngs_modulus=42.7e3,
        skin_thickness=0.5e-3,
    )
    magnet = mc.Magnet(
        diameter=76.2e-3,
        length=38.1e-3,
        remanence=1.48,
        position=(0.35, 0.0, -0.05),
        direction=(1.0, 0.0, 0.0),
    )
    gravity = mc.Gravity(acceleration=(0.0, 0.0, -9.81))
    centres = {
        0: (0.35, 0.0, -0.05),
        30: (0.275, 0.0, -0.070096189),
        60: (0.220096189, 0.0, -0.125),
        75: (0.205111126, 0.0, -0.161177143),
        90: (0.2, 0.0, -0.2),
    }
    steps = [
        mc.Environment(magnet=magnet.moved(c), gravity=gravity, label=f"psi = {psi} deg")
        for psi, c in centres.items()
    ]
    return mc.Scene(
        chain,
        base=mc.Base(position=(0.0, 0.0, 0.0), direction=(1.0, 0.0, 0.0)),
        steps=steps,
        name="validation-down",
        description="Paper Sec. IV.A, magnet dipole +x, psi = 0, 30, 60, 75, 90 deg "
        "(downward shapes)",
        model=mc.ModelSettings(fidelity="auto", tolerance=1e-5),
    )


def test_scene_built_in_code_equals_the_shipped_file():
    assert _validation_down_in_code() == mc.load_scene(PROBLEMS / "validation_down.toml")


def test_designs_take_the_robot_keys_of_a_scene_file():
    rod = mc.TipMagnetRod(
        length=20e-3,
        outer_diameter=1e-3,
        youngs_modulus=42.7e3,
        magnet_diameter=0.9e-3,
        magnet_length=1e-3,
        magnet_remanence=1.48,
    )
    assert rod == mc.load_scene(PROBLEMS / "tip_magnet_rod.toml").robot
    assert rod == mc.TipMagnetRod.from_remanence(20e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, 1.48)
    particles = mc.ParticleRod(length=20e-3, outer_diameter=1e-3, youngs_modulus=128.2e3,
                               remanence=0.59)  # fmt: skip
    assert particles == mc.load_scene(PROBLEMS / "particle_rod.toml").robot
    with pytest.raises(mc.InputError) as info:
        mc.BallChain(spheres=10, sphere_diameter=-1)
    assert info.value.key == "sphere_diameter"
    assert str(info.value) == (
        "sphere_diameter: must be a size between 1e-06 and 10 m; instead received -1"
    )


_CLASSES = {
    "base": mc.Base,
    "field": mc.UniformField,
    "magnet": mc.Magnet,
    "gravity": mc.Gravity,
    "plan": mc.PlanSettings,
    "model": mc.ModelSettings,
}
_DESIGNS = {"ball_chain": mc.BallChain, "tip_magnet_rod": mc.TipMagnetRod,
            "particle_rod": mc.ParticleRod}  # fmt: skip


def _in_code(data: dict, table: str) -> None:
    """Build the object of ``data[table]`` in code, with the table's keys as keywords."""
    t = dict(data[table])
    if table == "robot":
        _DESIGNS[t.pop("design", "ball_chain")](**t)
    else:
        _CLASSES[table](**t)


_IN_CODE = [c for c in BAD if c[2].split(".")[0].split("[")[0] in {*_CLASSES, "robot"}]


@pytest.mark.parametrize(("case", "edit", "key"), _IN_CODE, ids=[c[0] for c in _IN_CODE])
def test_construction_in_code_fails_as_the_scene_file_does(case, edit, key):
    """Each bad table of the scene-file tests, given to its class as keywords: the same
    InputError (key without the table's prefix, same message). Where the file misses a
    required key or has an unknown one, Python's own TypeError names that keyword."""
    data = copy.deepcopy(GOOD)
    edit(data)
    with pytest.raises(mc.InputError) as from_file:
        parse_scene(data)
    table, _, inner = key.partition(".")
    if not isinstance(data.get(table), dict) or data[table].get("design") == "snake":
        pytest.skip("not a table of keywords")  # a file-only error: the table is no table
    try:
        _in_code(data, table)
    except mc.InputError as err:
        assert (err.key, err.message) == (inner, from_file.value.message)
    except TypeError as err:
        assert case.startswith(("missing", "unknown")) and f"'{inner}'" in str(err)
    else:
        pytest.fail(f"{case}: built in code without an error")


# -- results: the command line's JSON, and figures ----------------------------------------------
@pytest.fixture(scope="module")
def validation_down() -> mc.SolveResult:
    return mc.solve(mc.load_scene(PROBLEMS / "validation_down.toml"))


def test_solve_json_is_the_command_lines(validation_down, tmp_path):
    code, text = _cli_json(tmp_path, "solve", str(PROBLEMS / "validation_down.toml"))
    assert code == 0 and validation_down.success
    assert _untimed(validation_down.to_json()) == _untimed(text)
    assert json.loads(validation_down.to_json()) == validation_down.to_dict()
    tips = validation_down.tips
    assert tips.shape == (5, 3)
    np.testing.assert_array_equal(tips[-1], validation_down.steps[-1].tip)
    assert tips[-1] == pytest.approx(json.loads(text)["steps"][-1]["tip"], abs=1e-9)


def _circles(fig: Figure) -> int:
    return sum(isinstance(p, Circle) for ax in fig.axes for p in ax.patches)


def test_solve_plot_draws_every_sphere_of_every_step(validation_down):
    fig = validation_down.plot()
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    assert _circles(fig) == 2 * 5 * 10  # two views, five steps, ten spheres
    fig2, ax = plt.subplots()
    assert validation_down.plot(ax, view="top") is fig2
    assert _circles(fig2) == 5 * 10
    with pytest.raises(mc.InputError, match="view"):
        validation_down.plot(ax, view="front")


def test_solve_rung_override_and_bad_rung(validation_down):
    chain = mc.BallChain(spheres=3, sphere_diameter=3e-3, sphere_moment=0.01)
    field = mc.UniformField(strength=0.02, direction=(0.0, 1.0, 0.0))
    scene = mc.Scene(chain, steps=[mc.Environment(field=field)])
    full, planar = mc.solve(scene), mc.solve(scene, fidelity="planar")
    assert full.model["name"] == "full" and planar.model["name"] == "planar"
    np.testing.assert_allclose(planar.steps[0].positions, full.steps[0].positions, atol=1e-9)
    with pytest.raises(mc.InputError) as info:
        mc.solve(scene, fidelity="k0")
    assert info.value.key == "model.fidelity"


# -- planning: one result type for both planners -------------------------------------------------
@pytest.fixture(scope="module")
def planned() -> mc.PlanResult:
    return mc.plan(mc.load_scene(PROBLEMS / "plan_validation.toml"))


def test_plan_json_is_the_command_lines(planned, tmp_path):
    code, text = _cli_json(tmp_path, "plan", str(PROBLEMS / "plan_validation.toml"))
    assert code == 0 and planned.reached and planned.status == "reached"
    assert _untimed(planned.to_json()) == _untimed(text)
    assert planned.model["name"] == "exact"  # the shipped scene asks for the exact field
    (only,) = planned.plans
    assert isinstance(only, mc.TargetPlan) and only.corrections >= 1
    np.testing.assert_array_equal(planned.tips[0], only.tip)
    target = np.asarray(mc.load_scene(PROBLEMS / "plan_validation.toml").plan.target)
    assert np.linalg.norm(planned.tips[0] - target) <= 1e-4
    assert planned.magnet_positions.shape == planned.magnet_directions.shape == (1, 3)


def test_trajectory_json_is_the_command_lines_on_the_dipole_model(tmp_path):
    """A two-target trajectory on the dipole model (``fidelity = "full"``): the same result
    type as the exact-field plans, and the JSON of ``magchain plan --targets``."""
    text = (PROBLEMS / "plan_validation.toml").read_text()
    path = tmp_path / "dipole.toml"
    path.write_text(text.replace('fidelity = "auto"', 'fidelity = "full"'))
    targets = [[0.0257, 0.0031, -0.0145], [0.0262, 0.0015, -0.0140]]
    csv = tmp_path / "targets.csv"
    csv.write_text("x,y,z\n" + "\n".join(",".join(map(str, t)) for t in targets) + "\n")
    code, cli = _cli_json(tmp_path, "plan", str(path), "--targets", str(csv))
    result = mc.plan(mc.load_scene(path), targets=targets)
    assert (code == 0) == result.reached
    assert _untimed(result.to_json()) == _untimed(cli)
    assert result.trajectory and result.model["name"] == "full"
    assert all(isinstance(p, mc.TargetPlan) and p.corrections is None for p in result.plans)
    for p, t in zip(result.plans, targets, strict=True):
        assert p.reached and np.linalg.norm(p.tip - t) <= 1e-4
    with pytest.raises(mc.InputError, match="not both"):
        mc.plan(result.scene, targets[0], targets=targets)
    with pytest.raises(mc.InputError) as info:
        mc.plan(result.scene, targets=[1.0, 2.0])
    assert info.value.key == "targets"


def test_plan_plot_draws_the_chain_before_and_after(planned):
    fig = planned.plot()
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    # overview, chain side, chain top: the chain at the start and at the planned pose
    assert _circles(fig) == 3 * 2 * 10
    fig2, ax = plt.subplots()
    assert planned.plot(ax) is fig2 and _circles(fig2) == 2 * 10


# -- workspace ---------------------------------------------------------------------------------
SMALL_CHAIN = """\
name = "small-chain"
[robot]
spheres = 3
sphere_diameter = 0.9e-3
sphere_remanence = 1.48
skin_youngs_modulus = 42.7e3
skin_thickness = 0.05e-3
[field]
strength = 0.04
direction = [1.0, 0.0, 0.0]
"""


def test_workspace_json_is_the_command_lines_and_designs_in_code_agree(tmp_path):
    """The workspace of a 3-sphere chain scene: the API's JSON is ``magchain workspace``'s;
    the same chain given in code with the field strength has the same workspace."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL_CHAIN)
    code, cli = _cli_json(tmp_path, "workspace", str(path), "--workers", "0", "--quiet")
    seen = []
    result = mc.workspace(mc.load_scene(path), progress=lambda done, total: seen.append(done))
    assert code == 0 and result.success
    assert _untimed(result.to_json()) == _untimed(cli)
    assert seen == [1, 2]  # one sweep per length: 2 and 3 spheres
    chain = mc.BallChain(spheres=3, sphere_diameter=0.9e-3, sphere_remanence=1.48,
                         skin_youngs_modulus=42.7e3, skin_thickness=0.05e-3)  # fmt: skip
    in_code = mc.workspace(chain, field_strength=0.04)
    assert in_code.areas == result.areas
    (ws,) = in_code.designs
    assert 0.0 < ws.area < 0.5 * np.pi * chain.length**2  # below the revolute-joint bound
    assert "ball_chain" in in_code.summary()
    with pytest.raises(mc.InputError) as info:
        mc.workspace(chain)
    assert info.value.key == "field_strength"
    with pytest.raises(mc.InputError) as info:
        mc.workspace([chain, chain], field_strength=0.04)
    assert info.value.key == "designs[1].design"


def test_workspace_plot_draws_the_sampled_chains(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL_CHAIN)
    result = mc.workspace(mc.load_scene(path), angle_step_deg=15.0)
    assert result.study.settings.angle_step_deg == 15.0
    fig = result.plot()
    # the comparison: 3 spheres at 45, 90, 135 and 180 deg, the 2-sphere chain at 180 deg;
    # the close-up: the full chain at 180 deg
    assert isinstance(fig, Figure) and _circles(fig) == (4 * 3 + 2) + 3
    fig2, ax = plt.subplots()
    assert result.plot(ax) is fig2 and _circles(fig2) == 4 * 3 + 2


def test_fit_is_public():
    assert mc.fit.__module__ == "magchain.fitting.estimate"
    assert {"to_json", "plot"} <= set(dir(mc.FitResult))


def test_lumen_scene_in_code_keeps_the_spheres_inside():
    """A field across a straight 5 mm channel pushes the chain onto the wall: every sphere
    centre stays a radius inside it, and the wall pushes back on the spheres that touch it."""
    d, width = 3.175e-3, 5e-3
    lumen = mc.Lumen(branches=[mc.Branch("main", [[-0.005, 0.0, 0.0], [0.03, 0.0, 0.0]])],
                     cross_section="rectangle", width=width, height=width)  # fmt: skip
    chain = mc.BallChain(spheres=4, sphere_diameter=d, sphere_remanence=1.32)
    field = mc.UniformField(strength=0.02, direction=(0.0, 1.0, 0.0))
    result = mc.solve(mc.Scene(chain, steps=[mc.Environment(field=field)], lumen=lumen))
    (eq,) = result.steps
    assert eq.success and eq.stable
    assert np.all(np.abs(eq.positions[:, 1]) <= 0.5 * (width - d) + 1e-9)
    assert eq.extra["contacts"]  # the field pushes the chain against the wall
    with pytest.raises(mc.InputError) as info:
        mc.Lumen(branches=lumen.branches, cross_section="square")
    assert info.value.key == "cross_section"


def test_navigate_from_a_mapping_is_the_command_line_run(tmp_path):
    """``mc.navigate`` on a scene's tables (a shortened 90 deg channel insertion) gives the
    JSON ``magchain navigate --out`` writes for the same scene file; bad values name the key."""
    import tomllib

    from test_navigate import _write

    data = tomllib.loads((PROBLEMS / "channel_90.toml").read_text())
    data["insertion"] = {"start": 0.015, "stop": 0.016, "step": 0.5e-3}
    result = mc.navigate(data)
    assert result.status == "missed" and len(result.steps) == 3
    code, text = _cli_json(tmp_path, "navigate", str(_write(tmp_path, data)), "--no-progress")
    assert code == 1
    assert _untimed(result.to_json()) == _untimed(text)
    assert result.plot().axes
    bad = copy.deepcopy(data)
    bad["insertion"]["step"] = -1e-3
    with pytest.raises(mc.InputError) as err:
        mc.navigate(bad)
    assert err.value.key == "insertion.step"
