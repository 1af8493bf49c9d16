"""Inverse planning: sensitivities, round trips, constraints, unreachable targets, trajectories,
the two methods against each other, and the ``magchain plan`` command with bad input."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from magchain.cli import main
from magchain.errors import InputError
from magchain.models.base import PARAM_SLICES
from magchain.models.factory import build_model
from magchain.plan.planner import Planner
from magchain.plan.problem import PlanConstraints, PlanOptions, Pose
from magchain.plots.plan import magnet_outline
from magchain.scene import PlanSettings
from magchain.scene_io import load_scene, parse_scene
from magchain.scenes.solvers import solver_for
from magchain.solve import codegen
from magchain.solve import sensitivity as sensitivity_module
from magchain.solve.sensitivity import KKTSensitivity

SCENE = Path(__file__).resolve().parents[1] / "problems" / "plan_validation.toml"
D = 3.175e-3  # sphere diameter of the validation chain (m)
REACH = 9.5 * D  # largest |tip − base| of a 10-sphere chain: 9 links and half a sphere (m)
PSI30 = Pose(np.array([0.275, 0.0, -0.070096189]), np.array([1.0, 0.0, 0.0]))


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE)


@pytest.fixture(scope="module")
def solver(scene):
    return solver_for(scene.robot)


def _planner(scene, solver, **options):
    env = scene.steps[0]
    settings = scene.plan
    if "settings" in options:
        settings = options.pop("settings")
    cons = PlanConstraints.from_settings(settings, env.magnet)
    return Planner(solver, scene.base, env, cons, PlanOptions(**options))


@pytest.fixture(scope="module")
def planner(scene, solver):
    return _planner(scene, solver)


@pytest.fixture(scope="module")
def start(planner):
    return planner.start_state()


def _random_targets(planner, start, n, seed):
    """Tips the chain reaches when the magnet moves from ``start`` to random poses in the box."""
    rng = np.random.default_rng(seed)
    c = planner.constraints
    out = []
    while len(out) < n:
        centre = rng.uniform(c.lower, c.upper)
        if not 0.15 < np.linalg.norm(centre) < 0.35:
            continue
        u = rng.normal(size=3)
        st, snap, _ = planner.walk(start, Pose(centre, u / np.linalg.norm(u)))
        if not snap and st.eq.stable:
            out.append(st.eq.tip)
    return out


def _check_answer(planner, result, start_pose):
    """Constraints respected and the reported shape really is the equilibrium at the pose."""
    c = planner.constraints
    eq = result.equilibrium
    dist = np.linalg.norm(eq.positions - result.pose.position, axis=1)
    assert dist.min() >= c.min_distance
    assert result.clearance >= 0.0
    for q in result.path:
        assert np.all(q.position >= c.lower - 1e-12) and np.all(q.position <= c.upper + 1e-12)
        assert abs(np.linalg.norm(q.direction) - 1.0) < 1e-12
    np.testing.assert_allclose(result.path[0].position, start_pose.position, atol=0.0)
    np.testing.assert_allclose(result.path[-1].position, result.pose.position, atol=0.0)
    # re-solving at the planned pose from the reported shape returns the same shape: a true,
    # stable equilibrium of the forward problem, not an internal iterate
    again = planner.solver.solve(planner.params(result.pose), eq.x, eq.lam_g)
    assert again.success and again.stable
    np.testing.assert_allclose(again.tip, result.tip, atol=1e-9)
    np.testing.assert_allclose(result.tip, eq.tip)
    assert result.tip_error == pytest.approx(np.linalg.norm(result.tip - result.target))


# -- sensitivities ------------------------------------------------------------------------------
def test_the_states_of_a_plan_evaluate_no_kkt_function_of_their_own(planner, start, monkeypatch):
    # every state on the way takes the values the path solver's stability test kept
    calls = []
    own = planner._sens._kkt
    monkeypatch.setattr(planner._sens, "_kkt", lambda *a: calls.append(1) or own(*a))
    st, _, _ = planner.walk(start, Pose(np.array([0.22, 0.03, -0.15]), np.array([1.0, 0.0, 0.0])))
    result = planner.plan(st.eq.tip, start)
    assert result.reached and np.linalg.norm(result.tip - st.eq.tip) < 1e-4
    assert calls == []


def test_a_state_takes_the_kkt_values_the_solver_kept_and_they_are_the_sensitivities_own(
    planner, start
):
    # the planner's state reuses the KKT values of the stability test that accepted the shape
    # (same function, same point); evaluated afresh, every derivative is the same, bit for bit
    eq, p = start.eq, start.p
    solver, sens = planner.solver, planner._sens
    assert solver.kkt_function is sens.kkt_function
    solver.kkt_at(eq.x, p, eq.lam_g)
    kept = solver.kept_kkt(eq.x, p, eq.lam_g)
    assert kept is not None
    assert solver.kept_kkt(eq.x + 1e-9, p, eq.lam_g) is None  # another point: nothing kept
    sym = solver.symmetry_generator(eq.x, p)
    reused = sens.evaluate(eq.x, p, eq.lam_g, sym, kept)
    fresh = sens.evaluate(eq.x, p, eq.lam_g, sym)
    for name in ("tip", "dtip_dp", "dpositions_dp", "dx_dp", "dlam_dp"):
        np.testing.assert_array_equal(getattr(reused, name), getattr(fresh, name))
    assert reused.verdict.min_eigenvalue == fresh.verdict.min_eigenvalue


def test_a_state_takes_the_verdict_of_the_solve_that_found_it_bit_for_bit(
    planner, start, monkeypatch
):
    # a plan's states test no reduced Hessian of their own: each takes the test the path
    # solver ran on the very same KKT values, rows and symmetry
    tested = []
    own = sensitivity_module.reduced_hessian_test
    monkeypatch.setattr(
        sensitivity_module,
        "reduced_hessian_test",
        lambda *a, **k: tested.append(1) or own(*a, **k),
    )
    st, _, _ = planner.walk(start, Pose(np.array([0.22, 0.03, -0.15]), np.array([1.0, 0.0, 0.0])))
    assert planner.plan(st.eq.tip, start).reached
    assert tested == []
    # and what it took is what the test gives: solve again, compare with a fresh test
    eq = planner.solver.solve(st.p, st.eq.x, st.eq.lam_g)
    sym = planner.solver.symmetry_generator(eq.x, st.p)
    kept = planner.solver.kept_verdict(eq.x, st.p, eq.lam_g, sym)
    assert kept is not None
    hess, jac, g = planner.solver.kept_kkt(eq.x, st.p, eq.lam_g)
    model = planner.model
    fresh = own(0.5 * (hess + hess.T), jac, g, model.lbg, eq.lam_g, model.n_eq, symmetry=sym)
    assert kept.min_eigenvalue == fresh.min_eigenvalue and kept.stable == fresh.stable
    np.testing.assert_array_equal(kept.direction, fresh.direction)
    np.testing.assert_array_equal(kept.active, fresh.active)
    # nothing is handed on for another point, another symmetry, or after a certificate
    assert planner.solver.kept_verdict(eq.x + 1e-9, st.p, eq.lam_g, sym) is None
    other = np.ones(model.nx) if sym is None else None
    assert planner.solver.kept_verdict(eq.x, st.p, eq.lam_g, other) is None
    *rest, verdict = planner.solver._kept_verdict
    certificate = replace(verdict, min_eigenvalue=float("nan"))  # what certify_stable gives
    planner.solver._kept_verdict = (*rest, certificate)
    assert planner.solver.kept_verdict(eq.x, st.p, eq.lam_g, sym) is None


@pytest.mark.parametrize("fallback", [True, False])
def test_a_path_step_newton_gives_up_on_goes_to_ipopt_only_with_step_fallback(
    scene, solver, start, monkeypatch, fallback
):
    planner = _planner(scene, solver, step_fallback=fallback)
    warm = planner._warm
    ipopt = []
    own = type(warm)._nlpsol_call
    monkeypatch.setattr(warm, "_own_solve", lambda *a, **k: (None, {"fallback": "forced"}))
    monkeypatch.setattr(warm, "_nlpsol_call", lambda *a, **k: ipopt.append(1) or own(warm, *a, **k))
    pose = Pose(start.pose.position + np.array([0.0, 0.002, 0.0]), start.pose.direction)
    new, why, dev = planner._step(start, pose)
    if fallback:  # IPOPT solves the step from the prediction: a small move, accepted
        assert ipopt and new is not None and why == ""
    else:  # refused as not continuous, no IPOPT
        assert not ipopt and new is None and "Own_Solve_Gave_Up" in why and dev == np.inf


def test_tip_derivatives_match_finite_differences(planner, start):
    """d(tip)/d(magnet centre, moment) by the implicit function theorem against central
    differences of warm-started forward solves, at the start and at a strongly bent shape."""
    bent, _, _ = planner.walk(start, Pose(np.array([0.2, 0.05, -0.2]), np.array([1.0, 0.0, 0.0])))
    assert np.linalg.norm(bent.eq.tip - start.eq.tip) > 5e-3
    for st in (start, bent):
        cols = list(range(PARAM_SLICES["mag_pos"].start, PARAM_SLICES["mag_mom"].stop))
        for j in cols:
            h = 1e-6 if j < PARAM_SLICES["mag_mom"].start else 1e-3
            tips = []
            for sign in (1.0, -1.0):
                p = st.p.copy()
                p[j] += sign * h
                eq = planner.solver.solve(p, st.eq.x, st.eq.lam_g, stability=False, escape=False)
                assert eq.success
                tips.append(eq.tip)
            fd = (tips[0] - tips[1]) / (2 * h)
            exact = st.sens.dtip_dp[:, j]
            assert np.linalg.norm(fd - exact) <= 1e-5 * np.linalg.norm(exact) + 1e-12


def test_second_derivatives_match_finite_differences(planner, start):
    """The second directional derivative of the tip and the second-order shape predictor."""
    dp = np.zeros_like(start.p)
    dp[PARAM_SLICES["mag_pos"]] = [-0.01, 0.004, -0.012]
    dp[PARAM_SLICES["mag_mom"]] = planner.magnet.moment * np.array([0.0, 0.05, -0.1])
    so = planner._sens.second_order(start.sens, dp)
    h = 0.25
    tips = [
        planner.solver.solve(start.p + s * h * dp, start.eq.x, start.eq.lam_g).tip
        for s in (1.0, 0.0, -1.0)
    ]
    fd2 = (tips[0] - 2 * tips[1] + tips[2]) / h**2
    np.testing.assert_allclose(so.dtip2, fd2, rtol=2e-3, atol=1e-9)
    # predictor errors: O(step²) to first order, O(step³) to second order
    errors = []
    for s in (1.0, 0.5):
        eq = planner.solver.solve(start.p + s * dp, start.eq.x, start.eq.lam_g)
        first = start.sens.positions + start.sens.dpositions_dp @ (s * dp)
        second = first + 0.5 * s**2 * so.dpositions2
        errors.append((np.abs(eq.positions - first).max(), np.abs(eq.positions - second).max()))
    (e1, e2), (h1, h2) = errors
    assert e2 < 0.25 * e1
    assert 0.2 < h1 / e1 < 0.3  # 1/4
    assert 0.08 < h2 / e2 < 0.17  # 1/8


# -- round trips --------------------------------------------------------------------------------
def test_round_trips_reach_random_targets(scene, solver, planner, start):
    """20 random magnet poses → forward tip → plan from another start pose (ψ = 30°) → the
    realized tip is within 0.1 mm, stable, and every constraint holds."""
    targets = _random_targets(planner, start, 20, seed=7)
    other = planner.start_state(PSI30)
    assert np.linalg.norm(other.eq.tip - start.eq.tip) > 1e-4
    for target in targets:
        res = planner.plan(target, other)
        assert res.status == "reached", res.message
        assert res.tip_error <= 1e-4
        assert res.stable
        _check_answer(planner, res, PSI30)


def test_methods_agree_on_nearby_targets(scene, solver, planner, start):
    """The KKT NLP (no repair) and the outer iteration reach the same nearby targets; the NLP
    minimizes F exactly, so its pose is at least as near the start as the outer one's."""
    kkt = _planner(scene, solver, method="kkt", repair=False)
    rng = np.random.default_rng(3)
    for _ in range(3):
        centre = start.pose.position + rng.normal(size=3) * 0.02
        centre[2] = min(centre[2], -0.01)
        u = start.pose.direction + rng.normal(size=3) * 0.2
        st, _, _ = planner.walk(start, Pose(centre, u / np.linalg.norm(u)))
        a = planner.plan(st.eq.tip, start)
        b = kkt.plan(st.eq.tip, start)
        assert a.reached and b.reached, b.message
        assert not b.repaired and b.method == "kkt"
        fa = planner.objective(a.state, a.target, start.pose)
        fb = planner.objective(b.state, b.target, start.pose)
        assert fb <= fa * (1.0 + 1e-3) + 1e-9
        _check_answer(kkt, b, start.pose)


def test_unreachable_target_reports_best_pose(planner, start):
    """A target farther from the base than the chain is long: unreachable; the best tip points
    at it from full length, so its error is the distance minus the reach (within 1 mm)."""
    target = np.array([0.1, 0.0, 0.0])
    res = planner.plan(target, start)
    assert res.status == "unreachable"
    bound = np.linalg.norm(target) - REACH
    assert bound <= res.tip_error <= bound + 1e-3
    assert res.tip_error < np.linalg.norm(start.eq.tip - target)
    assert res.stable
    _check_answer(planner, res, start.pose)


def test_distance_constraint_binds(scene, solver, planner, start):
    """A strongly bent target needs the magnet close (within 0.1 m of the chain); with
    min_distance = 0.3 m the planner stops on that constraint and reports the target
    unreachable, every sphere still at least 0.3 m from the magnet centre."""
    target = np.array([0.02, 0.0, -0.022])
    free = planner.plan(target, start)
    assert free.reached
    near = np.linalg.norm(free.equilibrium.positions - free.pose.position, axis=1).min()
    assert near < 0.1
    tight = _planner(scene, solver, settings=replace(scene.plan, min_distance=0.3))
    res = tight.plan(target, tight.start_state())
    dist = np.linalg.norm(res.equilibrium.positions - res.pose.position, axis=1)
    assert 0.3 <= dist.min() < 0.3 + 1e-3  # active
    assert res.clearance >= 0.0
    assert res.status == "unreachable" and res.tip_error > 1e-4


def test_start_pose_outside_the_constraints_is_bad_input(scene, solver):
    settings = replace(scene.plan, min_distance=0.5)
    with pytest.raises(InputError, match="min_distance"):
        _planner(scene, solver, settings=settings).plan([0.02, 0.0, -0.02])


# -- trajectories -------------------------------------------------------------------------------
def test_trajectory_every_point_reached(planner, start):
    """The magnet moves along part of the validation gimbal's arc, out of the chain's plane:
    the tips it produces form a path; planning it point by point reaches every point, each
    plan starting where the previous one ended."""
    targets = []
    st = start
    for psi in np.radians([10.0, 20.0, 30.0, 40.0, 50.0]):
        centre = np.array([0.35 - 0.15 * np.sin(psi), 0.04, 0.15 * np.cos(psi) - 0.2])
        st, snap, _ = planner.walk(st, Pose(centre, np.array([1.0, 0.0, 0.0])))
        assert not snap
        targets.append(st.eq.tip)
    results = planner.plan_trajectory(targets, start)
    assert [r.status for r in results] == ["reached"] * len(targets)
    prev = start.pose
    for r in results:
        np.testing.assert_allclose(r.path[0].position, prev.position)
        np.testing.assert_allclose(r.path[0].direction, prev.direction)
        prev = r.pose
        assert r.tip_error <= 1e-4 and r.stable


# -- bad input ----------------------------------------------------------------------------------
BASE_SCENE = {
    "robot": {"spheres": 3, "sphere_diameter": 3.175e-3, "sphere_moment": 0.0176},
    "magnet": {
        "diameter": 0.0762,
        "length": 0.0381,
        "moment": 200.0,
        "position": [0.3, 0.0, -0.05],
        "direction": [1.0, 0.0, 0.0],
    },
}


@pytest.mark.parametrize(
    ("plan", "key"),
    [
        ({"min_distance": -0.1}, "plan.min_distance"),
        ({"tolerance": 0.0}, "plan.tolerance"),
        ({"target": [0.0, 0.01]}, "plan.target"),
        ({"target": [0.0, float("nan"), 0.0]}, "plan.target[1]"),
        ({"position_lower": [0, 0, 0], "position_upper": [1, -1, 1]}, "plan.position_lower"),
        ({"method": "newton"}, "plan.method"),
        ({"regularization": -1.0}, "plan.regularization"),
        ({"bogus": 1}, "plan.bogus"),
    ],
    ids=["min_distance", "tolerance", "target-count", "target-nan", "box", "method", "reg", "key"],
)
def test_bad_plan_table(plan, key):
    with pytest.raises(InputError) as info:
        parse_scene({**BASE_SCENE, "plan": plan})
    assert info.value.key == key


def test_plan_options_validate():
    with pytest.raises(InputError, match="method"):
        PlanOptions(method="bogus")
    with pytest.raises(InputError, match="regularization"):
        PlanOptions(regularization=-1.0)
    assert PlanSettings(method="kkt", regularization=0.0).method == "kkt"


def _cli(capsys, *argv):
    rc = main(list(argv))
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--target", "0.02", "0.0"], "--target: needs 3 numbers"),
        (["--target", "0.02", "nan", "0.0"], "--target: y must be finite"),
        (["--target", "0.02", "x", "0.0"], "--target: y must be a number"),
        (["--target", "1e300", "0", "0"], "--target: x must be a coordinate between"),
        (["--target", "0.02", "0", "0", "--targets", "t.csv"], "not both"),
    ],
    ids=["count", "nan", "text", "huge", "both"],
)
def test_cli_bad_target(capsys, args, words):
    rc, out, err = _cli(capsys, "plan", str(SCENE), *args)
    assert rc == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and words in err


def test_cli_bad_targets_file(capsys, tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("x,y,z\n0.02,0.0,-0.01\n0.02,0.0\n")
    rc, _, err = _cli(capsys, "plan", str(SCENE), "--targets", str(f))
    assert rc == 2 and f"{f}: line 3" in err and "3 columns" in err
    rc, _, err = _cli(capsys, "plan", str(SCENE), "--targets", str(tmp_path / "none.csv"))
    assert rc == 2 and "no such file" in err


def test_cli_scene_without_magnet_or_target(capsys, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[robot]\nspheres = 3\nsphere_diameter = 3.175e-3\nsphere_moment = 0.0176\n")
    rc, _, err = _cli(capsys, "plan", str(f), "--target", "0.01", "0", "0")
    assert rc == 2 and f"{f}: magnet:" in err
    g = tmp_path / "g.toml"
    g.write_text(SCENE.read_text().replace("target = [0.0257, 0.0031, -0.0145]\n", ""))
    rc, _, err = _cli(capsys, "plan", str(g))
    assert rc == 2 and f"{g}: plan.target: missing" in err
    h = tmp_path / "h.toml"
    h.write_text(SCENE.read_text().replace("tolerance = 1e-4", "tolerance = -1e-4"))
    rc, _, err = _cli(capsys, "plan", str(h))
    assert rc == 2 and f"{h}: plan.tolerance" in err


# -- the command end to end ---------------------------------------------------------------------
def test_cli_plans_the_shipped_scene(capsys, tmp_path):
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    rc, _, err = _cli(capsys, "plan", str(SCENE), "--out", str(out), "--plot", str(png))
    assert rc == 0, err
    data = json.loads(out.read_text())
    for key in ("status", "target", "tip", "tip_error", "magnet", "path", "stable", "shape"):
        assert key in data
    assert data["status"] == "reached" and data["stable"]
    assert np.linalg.norm(np.subtract(data["tip"], data["target"])) <= 1e-4
    assert data["path"][0] == {"position": [0.35, 0.0, -0.05], "direction": [1.0, 0.0, 0.0]}
    assert data["path"][-1] == data["magnet"]
    assert len(data["shape"]["positions"]) == 10
    assert png.stat().st_size > 10_000


def test_cli_unreachable_and_trajectory(capsys, tmp_path):
    out = tmp_path / "far.json"
    rc, _, _ = _cli(capsys, "plan", str(SCENE), "--target", "0.1", "0", "0", "--out", str(out))
    data = json.loads(out.read_text())
    assert rc == 1 and data["status"] == "unreachable" and data["tip_error"] > 0.06
    csv = tmp_path / "t.csv"
    rows = [r for r in (SCENE.parent / "plan_circle.csv").read_text().splitlines() if r[:1] != "#"]
    csv.write_text("\n".join(rows[:4]) + "\n")  # the header and the circle's first 3 points
    out = tmp_path / "traj.json"
    rc, _, err = _cli(capsys, "plan", str(SCENE), "--targets", str(csv), "--out", str(out))
    data = json.loads(out.read_text())
    assert rc == 0, err
    assert data["count"] == 3 and data["reached"] == 3 and data["status"] == "reached"
    entries = data["trajectory"]
    for a, b in itertools.pairwise(entries):
        assert b["path"][0] == a["magnet"]


def test_magnet_outline_is_to_scale(scene):
    magnet = scene.steps[0].magnet
    corners, axis = magnet_outline(magnet, [0.2, 0.0, -0.1], [1.0, 0.0, 0.0], "side")
    sides = np.linalg.norm(np.diff(np.vstack([corners, corners[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(sorted(sides), sorted([38.1, 38.1, 76.2, 76.2]))
    np.testing.assert_allclose(axis, [1.0, 0.0])
    # looking along the axis: a D × D square
    corners, _ = magnet_outline(magnet, [0.2, 0.0, -0.1], [0.0, 1.0, 0.0], "side")
    sides = np.linalg.norm(np.diff(np.vstack([corners, corners[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(sides, 76.2)


# -- planning for the exact field -----------------------------------------------------------------
@pytest.fixture(scope="module")
def exact_planner(scene, solver):
    from magchain.plan.exact import ExactFieldPlanner
    from magchain.scenes.ladder import rung_solver

    mag = scene.steps[0].magnet
    exact = rung_solver(scene.robot, "exact", magnet=(mag.diameter, mag.length))
    return ExactFieldPlanner(_planner(scene, solver), exact)


def _exact_walk(scene, planner, path):
    """An independent exact-field realization of ``path``: a fresh IPOPT solver at a tight
    tolerance, continuation pose by pose from the start."""
    from magchain.scenes.ladder import rung_solver
    from magchain.solve.continuation import continue_to
    from magchain.solve.forward import SolverOptions

    mag = scene.steps[0].magnet
    ref = rung_solver(
        scene.robot,
        "exact",
        "ipopt",
        (mag.diameter, mag.length),
        SolverOptions(tol=1e-11),
        resample_tol=1e-10,
    )
    params = [planner.params(q) for q in path]
    eq = ref.solve(params[0])
    for a, b in itertools.pairwise(params):
        eq = continue_to(ref, a, eq, b)
    return eq


def test_exact_field_plan_lands_on_the_target(scene, planner, start, exact_planner):
    """On the validation magnet the dipole model is off by ~1 % at the chain: the dipole
    model's plan, realized on the exact field, misses the shipped target by more than the
    tolerance; the corrected plan lands within it, checked by an independent exact-field
    continuation along the returned path."""
    target = np.asarray(scene.plan.target)
    tol = scene.plan.tolerance
    dipole_plan = planner.plan(target, start)
    assert dipole_plan.reached
    miss = np.linalg.norm(_exact_walk(scene, planner, dipole_plan.path).tip - target)
    assert miss > tol
    res = exact_planner.plan(target, exact_planner.start_state())
    assert res.status == "reached" and res.corrections >= 1, res.message
    ref = _exact_walk(scene, planner, res.path)
    assert ref.success and ref.stable
    np.testing.assert_allclose(res.tip, ref.tip, atol=1e-6)
    assert np.linalg.norm(ref.tip - target) <= tol
    assert np.linalg.norm(res.planned_tip - res.tip) > 0.5 * miss  # the models do differ
    assert res.state.exact is res.equilibrium


def test_exact_field_round_trips(scene, planner, start, exact_planner):
    """Random reachable targets: every exact-field plan reached, constraints kept."""
    st0 = exact_planner.start_state()
    for target in _random_targets(planner, start, 4, seed=11):
        res = exact_planner.plan(target, st0)
        assert res.status == "reached", res.message
        assert res.tip_error <= scene.plan.tolerance and res.stable
        dist = np.linalg.norm(res.equilibrium.positions - res.pose.position, axis=1)
        assert dist.min() >= planner.constraints.min_distance - 1e-4


def test_exact_field_trajectory_aims_off_by_the_defect_it_carries(scene, solver, exact_planner):
    """Along the shipped circle each exact-field plan aims its dipole plan at the target less
    the defect (exact less dipole tip) its start pose ended with: every point reached within
    the tolerance either way, with fewer aim corrections than aiming at the target itself,
    and a plan that needed none lands its dipole tip on that shifted aim."""
    from magchain.plan.exact import ExactFieldPlanner
    from magchain.targets import read_targets

    targets = read_targets(SCENE.parent / "plan_circle.csv")
    tol = scene.plan.tolerance
    plain = ExactFieldPlanner(_planner(scene, solver, carry_defect=False), exact_planner.exact)
    start = exact_planner.start_state()
    carried = exact_planner.plan_trajectory(targets, start)
    aimed = plain.plan_trajectory(targets, start)
    for res in carried + aimed:
        assert res.status == "reached" and res.tip_error <= tol, res.message
    assert sum(r.corrections for r in carried) < sum(r.corrections for r in aimed)
    starts = [start] + [r.state for r in carried[:-1]]
    uncorrected = 0
    for res, st, target in zip(carried, starts, targets, strict=True):
        if res.corrections == 0:
            aim = target - (st.exact.tip - st.planning.eq.tip)
            assert np.linalg.norm(res.planned_tip - aim) <= tol
            uncorrected += 1
    assert uncorrected >= len(targets) // 2


def test_cli_plan_model_fidelity(capsys, tmp_path):
    """``[model] fidelity``: auto plans for the exact field and says so; a rung planning does
    not support is bad input naming the key."""
    text = SCENE.read_text().split("\n[model]")[0]  # the shipped [model] table comes last
    auto = tmp_path / "auto.toml"
    auto.write_text(text + '\n[model]\nfidelity = "auto"\n')
    out = tmp_path / "auto.json"
    rc, _, err = _cli(capsys, "plan", str(auto), "--out", str(out))
    data = json.loads(out.read_text())
    assert rc == 0, err
    assert data["model"]["name"] == "exact" and data["model"]["requested"] == "auto"
    assert 0.005 < data["model"]["dipole_error"] < 0.05
    bad = tmp_path / "bad.toml"
    bad.write_text(text + '\n[model]\nfidelity = "k4"\n')
    rc, _, err = _cli(capsys, "plan", str(bad), "--out", str(tmp_path / "bad.json"))
    assert rc == 2 and "model.fidelity" in err and str(bad) in err
    assert not (tmp_path / "bad.json").exists()


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_compiled_sensitivities_equal_the_graphs(scene, start, tmp_path, monkeypatch):
    # compiled under the default method's policy; the same derivatives as the interpreted ones
    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path))
    model = build_model(scene.robot)
    graphs = KKTSensitivity(model)  # the test suite's policy: off
    assert graphs.codegen.startswith("interpreted: switched off")
    monkeypatch.setenv("MAGCHAIN_COMPILE", "on")
    compiled = KKTSensitivity(model)
    assert compiled.codegen == "compiled"
    eq = start.eq
    a, b = (s.evaluate(eq.x, start.p, eq.lam_g) for s in (graphs, compiled))
    for name in ("tip", "positions", "dtip_dp", "dpositions_dp", "dx_dp", "dlam_dp"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-11, atol=1e-14)
    dp = np.zeros(start.p.size)
    dp[PARAM_SLICES["mag_pos"]] = [1e-3, -2e-3, 5e-4]
    sa, sb = graphs.second_order(a, dp), compiled.second_order(b, dp)
    np.testing.assert_allclose(sb.dtip2, sa.dtip2, rtol=1e-9, atol=1e-14)
