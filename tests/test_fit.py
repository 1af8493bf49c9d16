"""Fitting to measured shapes: the error metric, the measured-data file, the exact parameter
derivatives, recovery of known values, calibrated uncertainties, confounded parameters, and the
``magchain fit`` command's failure paths."""

from __future__ import annotations

import copy
import json
from typing import Any

import casadi as ca
import numpy as np
import pytest

from magchain.cli import main
from magchain.errors import InputError, SceneError
from magchain.fitting.estimate import FitProblem, fit, image_plane
from magchain.fitting.measured import parse_measured, read_measured, write_measured
from magchain.fitting.metric import closest_points, sphere_errors, summary
from magchain.fitting.parameters import factored_model
from magchain.fitting.synthetic import camera_centreline, true_centreline
from magchain.models.factory import build_model
from magchain.robots import BallChain
from magchain.scene_io import load_scene, parse_fit, parse_scene

# a short chain, a magnet on a gimbal below it at three poses, gravity: small and quick
SCENE: dict[str, Any] = {
    "name": "fit-test",
    "robot": {
        "spheres": 5,
        "sphere_diameter": 3.175e-3,
        "sphere_remanence": 1.32,
        "sphere_mass": 0.13e-3,
        "skin_youngs_modulus": 42.7e3,
        "skin_thickness": 0.5e-3,
    },
    "magnet": {
        "diameter": 76.2e-3,
        "length": 38.1e-3,
        "remanence": 1.48,
        "position": [0.2, 0.0, -0.12],
        "direction": [1.0, 0.0, 0.0],
    },
    "gravity": {"acceleration": [0.0, 0.0, -9.81]},
    "model": {"fidelity": "full"},
    "steps": [
        {"magnet": {"position": [0.2, 0.0, -0.12]}},
        {"magnet": {"position": [0.16, 0.0, -0.12]}},
        {"magnet": {"position": [0.14, 0.0, -0.14]}},
    ],
}
TRUTH = {"robot.skin_thickness": 0.62e-3, "magnet.remanence": 1.42}
BOUNDS = {
    "robot.skin_thickness": {"lower": 0.2e-3, "upper": 1.0e-3},
    "magnet.remanence": {"lower": 1.2, "upper": 1.6},
}


def _scene(params: dict[str, Any] | None = None, **robot: float):
    data = copy.deepcopy(SCENE)
    data["robot"].update(robot)
    if params is not None:
        data["fit"] = {"parameters": params}
    return parse_scene(data)


def _true_shapes(truth: dict[str, float]):
    """The equilibria of SCENE with its robot and magnet at ``truth``."""
    data = copy.deepcopy(SCENE)
    data["robot"]["skin_thickness"] = truth["robot.skin_thickness"]
    data["magnet"]["remanence"] = truth["magnet.remanence"]
    scene = parse_scene(data)
    problem = FitProblem(scene, [np.zeros((2, 3))] * 3, {})
    return problem.sweep(np.zeros(0)).steps


@pytest.fixture(scope="module")
def true_shapes():
    return _true_shapes(TRUTH)


# -- the metric -----------------------------------------------------------------------------
def test_sphere_errors_match_a_hand_computation():
    line = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0)]
    spheres = [
        (0.0, 0.0, 0.0),  # the base: left out
        (0.5, 0.3, 0.0),  # above the first segment: 0.3
        (2.0, 0.5, 0.0),  # beside the second: 1.0
        (1.2, -0.5, 0.0),  # nearest the corner (1, 0, 0): sqrt(0.04 + 0.25)
        (0.5, 0.0, 0.4),  # above the first, out of plane: 0.4
        (1.0, 1.5, 0.0),  # beyond the end (1, 1, 0): 0.5
    ]
    err = sphere_errors(spheres, line)
    want = np.array([0.3, 1.0, np.sqrt(0.29), 0.4, 0.5])
    np.testing.assert_allclose(err, want, rtol=1e-14)
    s = summary([err[:2], err[2:]])
    assert s.mean == pytest.approx(want.mean(), rel=1e-14)
    assert s.std == pytest.approx(np.sqrt(np.mean((want - want.mean()) ** 2)), rel=1e-12)
    assert s.max == pytest.approx(1.0)


def test_projector_is_the_derivative_of_the_offset_to_the_centreline():
    rng = np.random.default_rng(3)
    line = np.cumsum(rng.normal(size=(6, 3)), axis=0)
    q = line[2] + 0.4 * (line[3] - line[2]) + 0.05 * rng.normal(size=3)  # inside a segment
    near = closest_points(q, line)
    assert np.linalg.norm(near.tangent) == pytest.approx(1.0)
    h = 1e-6
    fd = np.column_stack(
        [
            ((q + h * e) - closest_points(q + h * e, line).points[0])
            - ((q - h * e) - closest_points(q - h * e, line).points[0])
            for e in np.eye(3)
        ]
    ) / (2 * h)
    np.testing.assert_allclose(near.projector()[0], fd, atol=1e-8)


# -- the measured-data file ---------------------------------------------------------------------
def test_measured_file_round_trips_with_header_and_comments():
    lines = [
        np.array([[0.0, 0.0, 0.0], [1e-3, 0.0, 2e-4]]),
        np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1e-3]]),
    ]
    text = "# tracked\n" + write_measured(lines) + "\n"
    got = parse_measured(text.splitlines(), 2, "m.csv")
    for a, b in zip(got, lines, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9)


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("0,0,0,0\n0,1,0,0\n2,0,0,0\n", "line 3"),  # no step 2 in a 2-step scene
        ("0,0,0,0\n0,1,0,0\n-1,0,0,0\n", "line 3"),
        ("step,x,y,z\n0,0,0,0\n0,1,0,inf\n1,0,0,0\n1,1,0,0\n", "line 3"),
        ("0,0,0,0\n0,1,0,0\n1,0,0\n", "line 3"),  # three fields
        ("0,0,0,0\n0,1,0,0\n1.5,0,0,0\n", "line 3"),
        ("0,0,0,0\n0,1,0,0\n1,0,x,0\n", "line 3"),
        ("0,0,0,0\n0,1,0,0\n1,0,0,0\n", "step 1"),  # one point: too few
        ("steps,x,y,z\n0,0,0,0\n", "line 1"),  # not the header's names
    ],
)
def test_bad_measured_data_names_the_line(text, where):
    with pytest.raises(SceneError, match=f"m.csv: {where}"):
        parse_measured(text.splitlines(), 2, "m.csv")


# -- the parameters -------------------------------------------------------------------------------
def test_factored_terms_equal_a_model_rebuilt_at_other_robot_constants():
    """Robot constants enter only as factors of whole energy terms (what the fit differentiates):
    the factored model at the factors p_i(θ) gives every term of a model built at θ."""
    scene = _scene()
    bounds = parse_fit(
        {
            "parameters": {
                "robot.sphere_remanence": {"lower": 1.0, "upper": 1.5},
                "robot.sphere_mass": {"lower": 0.0, "upper": 1e-3},
                "robot.skin_youngs_modulus": {"lower": 1e4, "upper": 1e5},
                "robot.skin_thickness": {"lower": 1e-4, "upper": 1e-3},
            }
        }
    ).parameters
    problem = FitProblem(scene, [np.zeros((2, 3))] * 3, bounds)
    theta = np.array([1.21, 0.2e-3, 6.0e4, 0.8e-3])
    p = problem.map.step_params(theta)[1][0]
    other = BallChain.from_remanence(
        5, 3.175e-3, 1.21, sphere_mass=0.2e-3, skin_youngs_modulus=6.0e4, skin_thickness=0.8e-3
    )
    built = build_model(other, "full")
    fm = problem.model
    x = np.random.default_rng(0).normal(size=fm.nx)

    def terms(m, pv):
        fn = ca.Function("t", [m.x, m.p], [ca.vertcat(*m.terms.values())])
        return np.asarray(fn(x, pv)).ravel() * m.energy_scale

    np.testing.assert_allclose(terms(fm, p), terms(built, p[:18]), rtol=1e-12)
    assert list(fm.terms) == list(built.terms)
    with pytest.raises(InputError, match=r"model\.fidelity"):
        factored_model(build_model(other, "planar"))


def test_parameter_jacobian_matches_central_differences():
    """The implicit-function Jacobian of the residuals against differences of re-solved sweeps,
    for a robot constant, a magnet value, the magnet offset and the base rotation."""
    params = {
        "robot.skin_thickness": {"lower": 0.2e-3, "upper": 1.0e-3},
        "magnet.remanence": {"lower": 1.2, "upper": 1.6},
        "magnet.offset": {"lower": [-0.01, -0.01, -0.01], "upper": [0.01, 0.01, 0.01]},
        "base.rotation": {"lower": [0.0, -0.1, -0.1], "upper": [0.0, 0.1, 0.1]},
    }
    scene = _scene(params)
    lines = [
        camera_centreline(eq.positions, eq.tip, np.random.default_rng(i), sigma=1e-4, normal=None)
        for i, eq in enumerate(_true_shapes(TRUTH))
    ]
    problem = FitProblem(scene, lines, scene.fit.parameters)
    theta = problem.map.start + np.array([0.1e-3, -0.04, 1e-3, 1e-3, -2e-3, 0.02, -0.03])
    sw = problem.sweep(theta)
    jac = problem.jacobian(sw)
    fd = np.zeros_like(jac)
    steps = np.array([1e-7, 1e-5, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6])
    for j, h in enumerate(steps):
        e = np.zeros(theta.size)
        e[j] = h
        fd[:, j] = (problem.sweep(theta + e).residual - problem.sweep(theta - e).residual) / (2 * h)
    scale = np.max(np.abs(jac), axis=0)
    np.testing.assert_allclose(jac / scale, fd / scale, atol=1e-4)  # FD of re-solved shapes
    assert np.all(scale > 0.0)


# -- estimation ---------------------------------------------------------------------------------
def test_noise_free_data_recover_the_true_values(true_shapes):
    lines = [true_centreline(eq.positions, eq.tip) for eq in true_shapes]
    result = fit(_scene(), lines, BOUNDS)
    assert result.status == "converged"
    for name, want in TRUTH.items():
        assert result.value(name)[0] == pytest.approx(want, rel=1e-6)
    assert result.after.max < 1e-9 < 1e-5 < result.before.mean
    assert result.iterations >= 2


def test_uncertainties_are_calibrated_over_noise_draws(true_shapes):
    """With camera-like noise, every draw's estimate is within three of its reported standard
    deviations of the truth, and the spread of the estimates is that standard deviation.

    The noise is 0.01 mm: with a webcam's 0.15 mm the five-sphere chain's standard deviations
    exceed the bound range, the bounds hold the estimates and the check could not fail. (Over 30
    draws the RMS of the normalized errors is 1.24; Student's t with the 10 degrees of freedom of
    this problem gives 1.12.)"""
    z = []
    for seed in range(6):
        rng = np.random.default_rng(100 + seed)
        lines = [camera_centreline(eq.positions, eq.tip, rng, sigma=1e-5) for eq in true_shapes]
        result = fit(_scene(), lines, BOUNDS)
        assert result.status == "converged"
        z.append([(result.value(k)[0] - v) / result.std(k)[0] for k, v in TRUTH.items()])
    z = np.abs(np.array(z))
    assert np.all(z < 3.0)
    assert 0.5 < np.sqrt(np.mean(z**2)) < 2.0  # neither far too wide nor too narrow
    assert result.std("robot.skin_thickness")[0] < 0.1 * (1.0e-3 - 0.2e-3)  # bounds far away


def test_skin_modulus_and_wall_are_confounded(true_shapes):
    """The skin enters only through E·I(t): modulus and wall cannot be told apart, and the fit
    says so instead of giving values."""
    lines = [true_centreline(eq.positions, eq.tip) for eq in true_shapes]
    params = {
        "robot.skin_youngs_modulus": {"lower": 2e4, "upper": 8e4},
        "robot.skin_thickness": {"lower": 0.2e-3, "upper": 1.0e-3},
        "magnet.remanence": {"lower": 1.2, "upper": 1.6},
    }
    result = fit(_scene(), lines, params)
    assert result.status == "confounded"
    pairs = [set(c.parameters) for c in result.confounded]
    assert {"robot.skin_youngs_modulus", "robot.skin_thickness"} in pairs
    assert np.isnan(result.value("robot.skin_thickness")[0])
    assert result.json()["parameters"]["robot.skin_thickness"]["value"] is None
    # the unconfounded one is still recovered
    assert result.value("magnet.remanence")[0] == pytest.approx(1.42, rel=1e-5)


# -- the command ----------------------------------------------------------------------------------
def _write_scene(tmp_path, params: dict[str, str], measured: str = "m.csv") -> str:
    table = "\n".join(f'"{k}" = {v}' for k, v in params.items())
    text = (
        "[robot]\nspheres = 5\nsphere_diameter = 3.175e-3\nsphere_remanence = 1.32\n"
        "sphere_mass = 0.13e-3\nskin_youngs_modulus = 42.7e3\nskin_thickness = 0.5e-3\n"
        "[magnet]\ndiameter = 76.2e-3\nlength = 38.1e-3\nremanence = 1.48\n"
        "position = [0.2, 0.0, -0.12]\ndirection = [1.0, 0.0, 0.0]\n"
        '[gravity]\n[model]\nfidelity = "full"\n'
        f'[fit]\nmeasured = "{measured}"\n[fit.parameters]\n{table}\n'
        "[[steps]]\nmagnet = { position = [0.2, 0.0, -0.12] }\n"
        "[[steps]]\nmagnet = { position = [0.16, 0.0, -0.12] }\n"
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    return str(path)


def test_fit_command_writes_json_and_plot(tmp_path, true_shapes):
    rng = np.random.default_rng(5)
    lines = [camera_centreline(eq.positions, eq.tip, rng) for eq in true_shapes[:2]]
    (tmp_path / "m.csv").write_text(write_measured(lines))
    scene = _write_scene(tmp_path, {"magnet.remanence": "{ lower = 1.2, upper = 1.6 }"})
    out, png = tmp_path / "f.json", tmp_path / "f.png"
    assert main(["fit", scene, "--out", str(out), "--plot", str(png), "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert data["status"] == "converged"
    est = data["parameters"]["magnet.remanence"]
    assert abs(est["value"] - 1.42) < 3 * est["std"]
    assert data["error"]["after"]["mean"] < data["error"]["before"]["mean"]
    assert len(data["steps"]) == 2 and len(data["steps"][0]["positions"]) == 5
    assert png.stat().st_size > 0


@pytest.mark.parametrize(
    ("params", "key"),
    [
        ({"magnet.colour": "{ lower = 0, upper = 1 }"}, "fit.parameters.magnet.colour"),
        ({"robot.design": "{ lower = 0, upper = 1 }"}, "fit.parameters.robot.design"),
        ({"robot.spheres": "{ lower = 0, upper = 1 }"}, "fit.parameters.robot.spheres"),
        ({"magnet.remanence": "{ lower = 1.5, upper = 1.6 }"}, "fit.parameters.magnet.remanence"),
        ({"magnet.remanence": '{ lower = "a", upper = 1.6 }'}, "magnet.remanence.lower"),
        ({"magnet.offset": "{ lower = 0, upper = 1 }"}, "fit.parameters.magnet.offset.lower"),
        ({"magnet.remanence": "{ lower = 1.2 }"}, "fit.parameters.magnet.remanence.upper"),
        ({"field.strength": "{ lower = 0, upper = 1 }"}, "fit.parameters.field.strength"),
        (
            {"base.rotation": "{ lower = [0, 0, -1], upper = [0, 0, 1] }"},
            "fit.parameters.base.rotation",
        ),
    ],
)
def test_bad_parameter_specs_exit_2_naming_the_key(tmp_path, capsys, params, key):
    (tmp_path / "m.csv").write_text("0,0,0,0\n0,1e-3,0,0\n1,0,0,0\n1,1e-3,0,0\n")
    scene = _write_scene(tmp_path, params)
    assert main(["fit", scene, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err and "s.toml" in err


@pytest.mark.parametrize(
    ("csv", "where"),
    [
        ("0,0,0,0\n0,1e-3,0,0\n2,0,0,0\n", "line 3"),
        ("0,0,0,0\n0,1e-3,0,0\n1,0,0,0\n", "step 1"),
        ("0,0,0,0\n0,1e-3,0,nan\n1,0,0,0\n1,1e-3,0,0\n", "line 2"),
    ],
)
def test_bad_measured_data_exit_2_naming_file_and_line(tmp_path, capsys, csv, where):
    (tmp_path / "bad.csv").write_text(csv)
    scene = _write_scene(tmp_path, {"magnet.remanence": "{ lower = 1.2, upper = 1.6 }"})
    assert main(["fit", scene, "--measured", str(tmp_path / "bad.csv"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "bad.csv" in err and where in err


# -- the shipped example --------------------------------------------------------------------------
def test_shipped_fit_scene_and_data_agree(problems_dir):
    scene = load_scene(problems_dir / "validation_fit.toml")
    lines = read_measured(scene.fit.measured, len(scene.steps))
    assert len(lines) == 8 and all(len(x) > 100 for x in lines)
    assert scene.restarts == (True, False, False, False, True, False, False, False)
    assert image_plane(lines) is not None  # a side camera's data: the x-z plane


@pytest.mark.slow
def test_shipped_fit_recovers_the_values_the_data_were_made_at(problems_dir, tmp_path):
    out = tmp_path / "fit.json"
    scene = str(problems_dir / "validation_fit.toml")
    assert main(["fit", scene, "--out", str(out), "--quiet"]) == 0
    data = json.loads(out.read_text())
    truth = {
        "robot.skin_thickness": [0.65e-3],
        "magnet.remanence": [1.43],
        "magnet.offset": [0.0, 0.0, -0.002],
    }
    for key, want in truth.items():
        got = data["parameters"][key]
        value, std = np.atleast_1d(got["value"]), np.atleast_1d(got["std"])
        held = std == 0.0
        assert np.all(np.abs(value - want)[~held] < 3 * std[~held])
    assert data["error"]["after"]["mean"] < 0.5 * data["error"]["before"]["mean"]
