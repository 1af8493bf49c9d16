"""The paper's workspace: geometry on known shapes, boundaries A/B/C, executors, files and CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from magchain.cli import main
from magchain.errors import InputError, SceneError
from magchain.executor import SerialExecutor, make_executor
from magchain.references import tip_magnet_arc
from magchain.robots import BallChain, ParticleRod, TipMagnetRod
from magchain.workspace import (
    WorkspaceSettings,
    WorkspaceStudy,
    boundary_polygon,
    load_workspace,
    polygon_area,
    polygon_first_moment,
    polygon_is_simple,
    revolute_bound,
    revolution_volume,
    revolution_volume_sliced,
    robot_at_length,
    run_workspace,
    sweep,
    turning_radii,
)

B = 0.04


def regular_polygon(n: int, r: float = 1.0, centre=(0.0, 0.0)) -> np.ndarray:
    t = 2 * np.pi * np.arange(n) / n
    return np.column_stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)])


def half_disc(r: float, n: int = 2000) -> np.ndarray:
    t = np.linspace(0.0, np.pi, n)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


# -- geometry -----------------------------------------------------------------------------------
def test_area_of_known_polygons():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    assert polygon_area(square) == pytest.approx(4.0)
    assert polygon_area(square[::-1]) == pytest.approx(4.0)  # either orientation
    assert polygon_area(np.vstack([square, square[:1]])) == pytest.approx(4.0)  # closed or not
    assert polygon_area(np.array([[0, 0], [3, 0], [0, 4]])) == pytest.approx(6.0)
    assert polygon_area(square + np.array([5.0, -7.0])) == pytest.approx(4.0)  # translated
    for n in (3, 6, 50):
        assert polygon_area(regular_polygon(n, 2.0)) == pytest.approx(
            0.5 * n * 4.0 * math.sin(2 * math.pi / n)
        )
    # an L shape (non-convex)
    ell = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]], dtype=float)
    assert polygon_area(ell) == pytest.approx(5.0)
    # the revolute bound: a half disc of radius 20 mm is 628.3 mm²
    assert 1e6 * revolute_bound(20e-3) == pytest.approx(628.3, abs=0.05)
    assert polygon_area(half_disc(20.0)) == pytest.approx(628.3, abs=0.05)
    with pytest.raises(InputError):
        polygon_area(np.array([[0.0, 0.0], [1.0, 1.0]]))


def test_volume_of_revolution_of_known_shapes():
    """Pappus against solids with closed forms, and against slicing."""
    w, h = 3.0, 2.0
    rect = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
    assert revolution_volume(rect) == pytest.approx(math.pi * h * h * w)  # cylinder
    cone = np.array([[0, 0], [w, 0], [0, h]], dtype=float)
    assert revolution_volume(cone) == pytest.approx(math.pi * h * h * w / 3)
    assert revolution_volume(half_disc(1.0)) == pytest.approx(4 / 3 * math.pi, rel=1e-5)
    ring = regular_polygon(400, 1.0, centre=(0.0, 3.0))  # a torus: 2π² R r²
    assert revolution_volume(ring) == pytest.approx(2 * math.pi**2 * 3.0, rel=1e-4)
    assert polygon_first_moment(rect[::-1]) == pytest.approx(w * h * h / 2)
    for shape in (rect, cone, ring):
        assert revolution_volume_sliced(shape, 4000) == pytest.approx(
            revolution_volume(shape), rel=1e-5
        )
    # across the axis: y in [-1, 2] sweeps the cylinder of radius 2 (not Pappus of the whole)
    across = np.array([[0, -1], [w, -1], [w, 2], [0, 2]], dtype=float)
    assert revolution_volume(across) == pytest.approx(math.pi * 4.0 * w, rel=1e-6)
    assert 2 * math.pi * polygon_first_moment(across) != pytest.approx(math.pi * 4.0 * w)


def test_simple_polygon_check():
    assert polygon_is_simple(regular_polygon(7))
    assert not polygon_is_simple(np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float))
    # an edge ending on the axis within rounding does not count as a crossing
    touching = np.array([[0, 0], [2, 0], [1, 1], [-0.5, 1], [1.0, -1e-16]], dtype=float)
    assert polygon_is_simple(touching)


def test_boundary_polygon_parts():
    b = np.array([[2.0, 0.0], [1.5, 1.5], [0.0, 2.0], [-1.0, 1.0]])
    c = np.array([[0.5, 0.2], [-0.5, 0.8], [-1.0, 1.0]])  # C at 1/3, 2/3 and full length
    poly, a, bb, cc = boundary_polygon(b, c)
    assert a == pytest.approx(np.array([[0.0, 0.0], [2.0, 0.0]]))
    assert bb == pytest.approx(b)
    assert cc == pytest.approx(np.array([[-1.0, 1.0], [-0.5, 0.8], [0.5, 0.2], [0.0, 0.0]]))
    assert poly[0] == pytest.approx(poly[-1])
    assert poly == pytest.approx(np.vstack([a[:1], b, cc[1:]]))


def test_turning_radius_of_an_arc():
    """Nodes on a circle of radius R, equal chords ℓ: each interior joint is an arc of radius
    (ℓ/2)cot(θ/2) = R cos(θ/2) → R; a straight robot has none."""
    radius, n, dphi = 5.0, 12, 0.1
    phi = dphi * np.arange(n + 1) - dphi / 2  # the first chord leaves the base along +x
    pts = np.column_stack([radius * np.sin(phi + dphi / 2), radius * (1 - np.cos(phi + dphi / 2))])
    pts -= pts[0]
    ell = 2 * radius * math.sin(dphi / 2)
    r = turning_radii(pts, np.array([1.0, 0.0]), np.full(n - 1, ell))
    assert r[1:] == pytest.approx(np.full(n - 2, radius * math.cos(dphi / 2)), rel=1e-9)
    straight = np.column_stack([np.arange(5.0), np.zeros(5)])
    assert np.all(np.isinf(turning_radii(straight, np.array([1.0, 0.0]), np.ones(4))))


# -- lengths ------------------------------------------------------------------------------------
def test_robot_at_length():
    chain = BallChain.from_remanence(2, 0.9e-3, 1.48)
    assert [robot_at_length(chain, L).spheres for L in (1e-3, 2e-3, 20e-3)] == [2, 3, 23]
    assert robot_at_length(chain, 20e-3).length == pytest.approx(20.25e-3)
    tip = TipMagnetRod.from_remanence(5e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, 1.48)
    assert robot_at_length(tip, 1e-3) is None  # only the magnet: rigid
    assert robot_at_length(tip, 3e-3).rod_length == pytest.approx(2e-3)
    rod = ParticleRod(5e-3, 1e-3, 128.2e3, 0.37)
    assert robot_at_length(rod, 7e-3).length == 7e-3


def test_settings_validation():
    s = WorkspaceSettings(B, (1e-3, 2e-3), angle_step_deg=7.0, c_angle_step_deg=45.0)
    assert s.angles_deg(2e-3)[-1] == 180.0 and np.ptp(np.diff(s.angles_deg(2e-3))) < 1e-12
    assert s.angles_deg(1e-3) == pytest.approx([0, 45, 90, 135, 180])
    for kwargs, key in (
        ({"field_strength": 0.0}, "field_strength"),
        ({"lengths": ()}, "lengths"),
        ({"lengths": (2e-3, 1e-3)}, "lengths"),
        ({"lengths": (1e-3, -2e-3)}, "lengths[1]"),
        ({"angle_step_deg": 120.0}, "angle_step_deg"),
        ({"c_angle_step_deg": 0.0}, "c_angle_step_deg"),
    ):
        args = {"field_strength": B, "lengths": (1e-3, 2e-3)} | kwargs
        with pytest.raises(InputError) as info:
            WorkspaceSettings(**args)
        assert info.value.key == key


# -- sweeps and boundaries ----------------------------------------------------------------------
def small_study(angle_step=15.0, c_step=30.0) -> WorkspaceStudy:
    """Three short designs, coarse meshes: the pipeline, not the numbers of the comparison."""
    chain = BallChain.from_remanence(2, 0.9e-3, 1.48, skin_youngs_modulus=42.7e3,
                                     skin_thickness=0.05e-3)  # fmt: skip
    tip = TipMagnetRod.from_remanence(4e-3, 1e-3, 42.7e3, 0.9e-3, 1e-3, 1.48)
    rod = ParticleRod.from_remanence(4e-3, 1e-3, 128.2e3, 0.59)
    settings = WorkspaceSettings(B, (1e-3, 2e-3, 3e-3), angle_step, c_step)
    designs = (
        ("ball_chain", chain, "Ball chain", "full"),
        ("tip_magnet_rod", tip, "Tip magnet", "s8"),
        ("particle_rod", rod, "Particles", "g8"),
    )
    return WorkspaceStudy("small", "", settings, designs)


@pytest.fixture(scope="module")
def small_result():
    return run_workspace(small_study())


def test_a_is_straight_and_b_starts_at_its_end(small_result):
    """A: the straight robot along +x from the base; B at 0° is the straight robot's tip."""
    for ws in small_result.designs:
        assert ws.a[0] == pytest.approx([0.0, 0.0])
        assert ws.a[1] == pytest.approx([ws.reach, 0.0], abs=1e-9)
        assert ws.b[0] == pytest.approx(ws.a[1], abs=1e-12)
        full = ws.sweeps[-1]
        assert full.shapes[0][:, 1] == pytest.approx(np.zeros(len(full.shapes[0])), abs=1e-12)
        assert ws.c[-1] == pytest.approx([0.0, 0.0])  # C ends at the base (length 0)
        assert ws.c[0] == pytest.approx(ws.b[-1])  # and starts where B ends
        assert ws.converged and ws.stable and ws.simple
        assert all(sw.out_of_plane < 1e-9 for sw in ws.sweeps)
        assert 0.0 < ws.area < revolute_bound(ws.reach)
        assert np.all(ws.polygon[:, 1] >= -1e-12)  # the field turns through +y
        assert ws.volume == pytest.approx(revolution_volume_sliced(ws.polygon, 4000), rel=1e-4)


def test_rigid_tip_magnet_at_one_magnet_length(small_result):
    tip = next(ws for ws in small_result.designs if ws.key == "tip_magnet_rod")
    rigid = tip.sweeps[0]
    assert rigid.model == "rigid" and rigid.solves == 0
    assert rigid.tips == pytest.approx(np.tile([1e-3, 0.0], (rigid.tips.shape[0], 1)))


def test_tip_magnet_workspace_matches_the_closed_form():
    """The whole pipeline for one design against the closed-form arc: the same angles and
    lengths give the same boundary, area and volume to the mesh's accuracy."""
    study = small_study()
    tip = study.designs[1][1]
    settings = study.settings
    res = sweep("tip_magnet_rod", robot_at_length(tip, 3e-3), 3e-3, settings, "s16")
    ref_b = np.array([tip_magnet_arc(robot_at_length(tip, 3e-3), B, math.radians(a)).tip
                      for a in res.angles_deg])  # fmt: skip
    assert res.tips == pytest.approx(ref_b, abs=2e-3 * 3e-3)  # 16 segments: 0.2% of L
    c_ref = [np.array([1e-3, 0.0])] + [
        tip_magnet_arc(robot_at_length(tip, L), B, math.pi).tip for L in (2e-3, 3e-3)
    ]
    poly, *_ = boundary_polygon(ref_b, np.array(c_ref))
    ws = run_workspace(
        WorkspaceStudy("tip", "", settings, (("tip_magnet_rod", tip, "Tip", "s16"),))
    ).designs[0]
    assert ws.area == pytest.approx(polygon_area(poly), rel=2e-3)
    assert ws.volume == pytest.approx(revolution_volume(poly), rel=3e-3)


def test_workspace_converges_in_angle_step_and_c_is_branch_independent():
    """A finer B step only refines the polygon (area grows toward the curve's); a coarser C step
    reaches the same 180° shapes: C does not depend on the path's resolution."""
    fine = run_workspace(small_study(angle_step=5.0, c_step=10.0))
    coarse = run_workspace(small_study(angle_step=20.0, c_step=45.0))
    for wf, wc in zip(fine.designs, coarse.designs, strict=True):
        assert wf.c == pytest.approx(wc.c, abs=1e-7)
        assert wf.area >= wc.area - 1e-15
        assert wf.area == pytest.approx(wc.area, rel=0.05)


# -- executors ----------------------------------------------------------------------------------
def _numbers(result):
    return {
        ws.key: (ws.area, ws.volume, ws.min_turning_radius, ws.polygon) for ws in result.designs
    }


def _same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        for x, y in zip(a[key], b[key], strict=True):
            assert np.asarray(x) == pytest.approx(np.asarray(y), rel=1e-9, abs=1e-12)


def test_results_do_not_depend_on_the_executor(small_result):
    """One worker process, two, and a dask cluster on loopback: the same numbers."""
    study = small_study()
    reference = _numbers(small_result)
    for workers in (1, 2):
        with make_executor(workers) as ex:
            _same(_numbers(run_workspace(study, ex)), reference)
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=False,
            protocol="tcp",
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        make_executor(scheduler=cluster.scheduler_address) as ex,
    ):
        _same(_numbers(run_workspace(study, ex)), reference)


def test_executor_errors():
    with pytest.raises(InputError) as info, make_executor(-1):
        pass
    assert info.value.key == "--workers"
    with make_executor(0) as ex:
        assert isinstance(ex, SerialExecutor)
        assert ex.submit(pow, 2, 10).result() == 1024
        with pytest.raises(ZeroDivisionError):
            ex.submit(divmod, 1, 0).result()


def test_an_interrupted_pool_leaves_no_wake_up_pipe_to_the_exit_hook():
    """Ending a process pool early (Ctrl-C in a sweep) unregisters its manager thread from
    concurrent.futures' exit hook: the hook would otherwise write to the wake-up pipe the
    manager closes, and a race between the two printed an OSError traceback at exit."""
    import concurrent.futures.process as cfp

    from magchain.executor import _terminate

    with make_executor(1) as pool:
        assert pool.submit(pow, 2, 10).result() == 1024
        manager = pool._executor_manager_thread
        assert manager in cfp._threads_wakeups
        _terminate(pool)
        assert manager not in cfp._threads_wakeups
        assert not manager.is_alive()


# -- files and the command ----------------------------------------------------------------------
SMALL_FILE = """
name = "small"
[workspace]
field_strength = 0.04
angle_step_deg = 30.0
c_angle_step_deg = 45.0
length_step = 1e-3
max_length = 2e-3

[[designs]]
design = "tip_magnet_rod"
label = "Tip magnet"
fidelity = "s6"
outer_diameter = 1e-3
youngs_modulus = 42.7e3
magnet_diameter = 0.9e-3
magnet_length = 1e-3
magnet_remanence = 1.48

[[designs]]
design = "particle_rod"
fidelity = "g6"
outer_diameter = 1e-3
youngs_modulus = 128.2e3
remanence = 0.59
"""


def test_design_comparison_file(problems_dir):
    study = load_workspace(problems_dir / "design_comparison.toml")
    s = study.settings
    assert s.field_strength == 0.04 and s.lengths == pytest.approx(np.arange(1, 21) * 1e-3)
    assert [d[0] for d in study.designs] == ["ball_chain", "tip_magnet_rod", "particle_rod"]
    chain, tip, rod = (d[1] for d in study.designs)
    assert chain.sphere_moment == pytest.approx(0.45e-3, rel=5e-3)
    assert chain.sphere_diameter + 2 * chain.skin_thickness == pytest.approx(1e-3)
    assert tip.magnet_moment == pytest.approx(0.75e-3, rel=2e-3)
    assert rod.moment_per_length == pytest.approx(0.37, rel=5e-3)
    assert tip.outer_diameter == rod.outer_diameter == 1e-3
    # an ordinary scene: its strongest field, its length in 20 steps
    scene = load_workspace(problems_dir / "particle_rod.toml")
    assert scene.settings.field_strength == 0.04 and len(scene.settings.lengths) == 20
    assert scene.settings.full_length == pytest.approx(20e-3)
    assert scene.designs[0][1] == rod


def test_cli_workspace_end_to_end(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL_FILE)
    out, fig = tmp_path / "ws.json", tmp_path / "ws.png"
    args = ["workspace", str(path), "--out", str(out), "--plot", str(fig), "--workers", "0"]
    assert main([*args, "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert set(data["designs"]) == {"tip_magnet_rod", "particle_rod"}
    for d in data["designs"].values():
        assert {"area_mm2", "volume_mm3", "boundary_mm"} <= d.keys()
        poly = np.array(d["boundary_mm"])
        assert poly[0] == pytest.approx([0, 0]) and poly[-1] == pytest.approx([0, 0])
        assert d["area_mm2"] == pytest.approx(polygon_area(poly), rel=1e-6)
        assert d["volume_mm3"] == pytest.approx(revolution_volume(poly), rel=1e-6)
        assert 0 < d["area_mm2"] < data["revolute_bound_mm2"]
        assert d["converged"] and d["stable"]
    assert data["revolute_bound_mm2"] == pytest.approx(1e6 * revolute_bound(2e-3))
    assert fig.stat().st_size > 10_000
    # an ordinary scene with one rod and a uniform field is a workspace too
    scene = tmp_path / "scene.toml"
    scene.write_text(
        '[robot]\ndesign = "particle_rod"\nlength = 2e-3\nouter_diameter = 1e-3\n'
        'youngs_modulus = 128.2e3\nremanence = 0.59\n[model]\nfidelity = "g6"\n'
        "[field]\nstrength = 0.04\ndirection = [1, 0, 0]\n"
    )
    assert main(["workspace", str(scene), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rod = json.loads(out.read_text())["designs"]["particle_rod"]
    # inextensible: no boundary point beyond the length, and at 0° the straight rod reaches it
    poly = np.array(rod["boundary_mm"])
    assert np.max(np.linalg.norm(poly, axis=1)) == pytest.approx(2.0, rel=1e-6)
    assert rod["reach_mm"] == pytest.approx(2.0, rel=1e-9)
    assert rod["area_mm2"] == pytest.approx(polygon_area(poly), rel=1e-6)


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda s: s.replace("field_strength = 0.04\n", ""), "workspace.field_strength"),
        (lambda s: s.replace("max_length = 2e-3", "max_length = 2.5e-3"), "workspace.max_length"),
        (lambda s: s.replace("angle_step_deg = 30.0", "angle_step_deg = 100.0"),
         "workspace.angle_step_deg"),
        (lambda s: s.replace("[workspace]", "[workspace]\nsteps = 3"), "workspace.steps"),
        (lambda s: s.replace("youngs_modulus = 42.7e3", "youngs_modulus = -1.0"),
         "designs[0].youngs_modulus"),
        (lambda s: s.replace("outer_diameter = 1e-3\nyoungs_modulus = 42.7e3",
                             "outer_diameter = 1e-3\nlength = 1e-2\nyoungs_modulus = 42.7e3"),
         "designs[0].length"),
        (lambda s: s + s[s.index("[[designs]]") : s.rindex("[[designs]]")],
         "designs[2].design"),
        (lambda s: s.replace('design = "particle_rod"', 'design = "catheter"'),
         "designs[1].design"),
        (lambda s: s.replace('fidelity = "g6"', 'fidelity = "k3"'), "designs[1].fidelity"),
        (lambda s: s + "\n[robots]\n", "robots"),
    ],
    ids=["no-field", "not-a-multiple", "angle-step", "unknown-key", "bad-modulus",
         "length-given", "duplicate", "unknown-design", "bad-rung", "unknown-table"],
)  # fmt: skip
def test_bad_workspace_file_exits_2_naming_file_and_key(tmp_path, capsys, edit, key):
    path = tmp_path / "bad.toml"
    path.write_text(edit(SMALL_FILE))
    code = main(["workspace", str(path), "--workers", "0", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err and key in err
    with pytest.raises(SceneError):
        load_workspace(path)


def test_bad_workspace_scene(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    robot = (
        '[robot]\ndesign = "particle_rod"\nlength = 2e-3\nouter_diameter = 1e-3\n'
        "youngs_modulus = 128.2e3\nremanence = 0.59\n"
    )
    field = "[field]\nstrength = 0.04\ndirection = [1, 0, 0]\n"
    for text, key in (
        (robot, "field.strength"),
        (robot + field + "[gravity]\n", "gravity"),
        (robot + field.replace("0.04", "0.0"), "field.strength"),
    ):
        path.write_text(text)
        assert main(["workspace", str(path), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"{path}: {key}:" in err
    path.write_text(robot + field)
    assert main(["workspace", str(path), "--angle-step", "0", "--quiet"]) == 2
    assert "--angle-step" in capsys.readouterr().err


def test_ball_chain_area_converges_at_second_order_in_angle_step():
    """The ball chain has no closed form; its workspace converges in the field-angle step of B
    instead. B is a smooth curve (no snaps), so the chords of the polygon lose an area ∝ step²:
    halving the step divides the change by 4. C does not depend on B's step at all."""
    chain = small_study().designs[0][1]
    areas, cs = [], []
    for step in (20.0, 10.0, 5.0):
        settings = WorkspaceSettings(B, (1.35e-3, 4.05e-3), step, 45.0)  # 2 and 5 spheres
        design = ("ball_chain", chain, "Ball chain", "full")
        study = WorkspaceStudy("chain", "", settings, (design,))
        ws = run_workspace(study).designs[0]
        assert ws.converged and ws.stable and ws.snaps == 0 and ws.simple
        assert ws.reach == pytest.approx(4.05e-3)
        areas.append(ws.area)
        cs.append(ws.c)
    ratio = (areas[1] - areas[0]) / (areas[2] - areas[1])
    assert ratio == pytest.approx(4.0, rel=0.05)
    assert areas[0] < areas[1] < areas[2] < revolute_bound(4.05e-3)
    assert cs[0] == pytest.approx(cs[2], abs=1e-9)
