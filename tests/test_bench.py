"""``magchain bench`` on a tiny suite: the CSV's columns and values, the Pareto front, the charts,
the hard-scene verdicts, bad input."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

import magchain.bench.failures as failures
import magchain.bench.suite as suite
from magchain.bench.charts import (
    ERROR_FLOOR,
    pareto_front,
    time_vs_error_figure,
    time_vs_length_figure,
)
from magchain.bench.failures import HardCase, failures_markdown, run_failures
from magchain.bench.runner import COLUMNS, BenchRow, rows_csv, run_case, shape_error
from magchain.bench.suite import chain_case
from magchain.cli import main
from magchain.models.base import pack_params
from magchain.scene import Base, Environment, UniformField
from magchain.solve.forward import SolverOptions

ISSUE_COLUMNS = ("scene", "model", "method", "time_s", "error_m", "success", "stable_ok")


def _tiny_cases(quick: bool = True):
    return [chain_case(4, ("full", "k1")), chain_case(6, ("full",))]


def _row(**kw) -> BenchRow:
    base = dict(
        scene="s",
        model="m",
        method="x",
        time_s=1.0,
        error_m=1e-6,
        success=True,
        stable_ok=True,
        warm_s=0.1,
        build_s=0.1,
        size=4,
        iterations=3,
        stable=True,
        estimated_error=math.nan,
    )
    base.update(kw)
    return BenchRow(**base)


def test_run_case_rows_measure_error_against_the_reference():
    rows = run_case(chain_case(4, ("full", "k1")), ["ipopt", "newton"], repeats=1)
    assert [(r.model, r.method) for r in rows] == [
        ("full", "ipopt"),
        ("full", "newton"),
        ("k1", "ipopt"),
        ("k1", "newton"),
    ]
    by = {(r.model, r.method): r for r in rows}
    for r in rows:
        assert r.success and r.stable_ok and r.time_s > 0.0 and r.warm_s > 0.0
    # the reference rung reproduces the reference; k1 drops pairs and is off by much more
    assert by[("full", "ipopt")].error_m < 1e-8
    assert by[("k1", "ipopt")].error_m > 1e3 * by[("full", "ipopt")].error_m
    # two methods on one model find the same shape
    assert abs(by[("k1", "ipopt")].error_m - by[("k1", "newton")].error_m) < 1e-8
    # the model ladder's estimate of k1's error is close to the measured one
    k1 = by[("k1", "ipopt")]
    assert 0.7 * k1.error_m < k1.estimated_error < 1.5 * k1.error_m


def test_rows_csv_has_the_issue_columns_first():
    text = rows_csv([_row(), _row(error_m=math.nan, estimated_error=math.inf)])
    lines = list(csv.reader(text.splitlines()))
    assert tuple(lines[0][:7]) == ISSUE_COLUMNS
    assert tuple(lines[0]) == COLUMNS
    assert lines[2][COLUMNS.index("error_m")] == ""
    assert lines[2][COLUMNS.index("estimated_error")] == "inf"


def test_pareto_front_keeps_only_undominated_rows():
    rows = [
        _row(model="a", time_s=1.0, error_m=1e-3),
        _row(model="b", time_s=2.0, error_m=1e-6),
        _row(model="c", time_s=3.0, error_m=1e-4),  # slower and less accurate than b
        _row(model="d", time_s=0.5, error_m=1e-2),
        _row(model="e", time_s=0.1, error_m=1e-9, success=False),  # failed: not on the front
    ]
    assert [r.model for r in pareto_front(rows)] == ["d", "a", "b"]


def _arc_polyline(segments: int) -> np.ndarray:
    """Nodes of an inextensible unit-length rod bent into a quarter circle, ``segments`` equal
    segments (each along the tangent at its midpoint, as a discretized rod is)."""
    h = 1.0 / segments
    mid = (np.arange(segments) + 0.5) * h * (np.pi / 2)
    steps = h * np.column_stack([np.cos(mid), np.sin(mid), 0 * mid])
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])


def test_shape_error_compares_rods_at_equal_arclength():
    ref = _eq(_arc_polyline(256))
    errs = [shape_error(_eq(_arc_polyline(n)), ref) for n in (4, 8, 16)]
    shifted = _eq(_arc_polyline(256) + np.array([0.0, 3e-4, 4e-4]))
    assert shape_error(shifted, ref) == pytest.approx(5e-4, rel=1e-12)
    # second order in the segment length, as the discretization itself
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.2)
    assert errs[1] / errs[2] == pytest.approx(4.0, rel=0.2)


def _eq(positions):
    from magchain.results import Equilibrium

    n = positions.shape[0]
    return Equilibrium(
        positions,
        np.zeros((n, 3)),
        positions[-1],
        {},
        True,
        "",
        0,
        0.0,
        True,
        1.0,
        np.zeros(1),
        np.zeros(1),
    )


def test_charts_draw_from_rows():
    rows = run_case(chain_case(4, ("full", "k1")), ["ipopt"], repeats=1)
    rows += run_case(chain_case(5, ("full", "k1")), ["ipopt"], repeats=1)
    fig = time_vs_error_figure(rows)
    visible = [ax for ax in fig.axes if ax.get_visible() and ax.get_title()]
    assert [ax.get_title() for ax in visible] == list(dict.fromkeys(r.scene for r in rows))
    for ax in visible:  # one point per (model, method) row at (error, time)
        mine = [r for r in rows if r.scene == ax.get_title() and r.success]
        drawn = np.vstack([c.get_offsets() for c in ax.collections])
        want = [[max(r.error_m, ERROR_FLOOR), r.time_s] for r in mine if math.isfinite(r.error_m)]
        np.testing.assert_allclose(sorted(map(tuple, drawn)), sorted(map(tuple, want)), rtol=1e-12)
    fig2 = time_vs_length_figure(rows)
    lines = {ln.get_label(): ln for ln in fig2.axes[0].get_lines()}
    assert set(lines) == {"ipopt (full)", "ipopt (k1)"}
    for model in ("full", "k1"):
        pts = sorted((r.size, r.time_s) for r in rows if r.model == model)
        np.testing.assert_array_equal(lines[f"ipopt ({model})"].get_xdata(), [p[0] for p in pts])
        np.testing.assert_array_equal(lines[f"ipopt ({model})"].get_ydata(), [p[1] for p in pts])


def test_hard_scene_saddle_is_escaped_and_judged():
    robot = suite.design_chain(4)
    p = pack_params(Base(), Environment(field=UniformField(0.04, (-1.0, 0.0, 0.0))))
    case = HardCase("saddle", "anti-parallel", robot, (p,), branch_tol=1e-6)
    out = run_failures([case], ["ipopt", "newton"])
    assert [o.verdict for o in out] == ["right branch", "right branch"]
    assert all(o.snap and o.stable for o in out)  # the saddle escape is reported
    md = failures_markdown(out)
    assert "| ipopt | right (snap)" in md


def test_bench_command_writes_csv_charts_and_failure_table(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(suite, "bench_suite", _tiny_cases)
    robot = suite.design_chain(4)
    p = pack_params(Base(), Environment(field=UniformField(0.04, (0.0, 0.0, 1.0))))
    tiny = [HardCase("weak", "tiny", robot, (p,))]
    monkeypatch.setattr(failures, "failure_cases", lambda quick=False: tiny)
    out = tmp_path / "b"
    assert (
        main(["bench", "--quick", "--out", str(out), "--methods", "ipopt", "--repeats", "1"]) == 0
    )
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0])[:7] == ISSUE_COLUMNS
    assert {(r["scene"], r["model"]) for r in rows} == {
        ("chain-4", "full"),
        ("chain-4", "k1"),
        ("chain-6", "full"),
    }
    assert all(r["success"] == "True" for r in rows)
    for name in ("time_vs_error.png", "time_vs_length.png", "failures.csv", "failures.md"):
        assert (out / name).stat().st_size > 0
    assert "right" in (out / "failures.md").read_text()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--methods", "fastest"], "method"),
        (["--repeats", "0"], "--repeats"),
    ],
)
def test_bench_bad_input_is_exit_2(tmp_path, capsys, argv, needle):
    assert main(["bench", "--out", str(tmp_path / "b"), *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_bench_out_must_be_a_directory(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["bench", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


def test_measured_scaling_leaves_unconverged_solves_out_of_the_solve_fits(monkeypatch):
    """``cost_scaling.py --measure``'s table: exact power laws give their exponents back; a
    length whose cold solve stopped at a time bound is left out of the cold and warm fits
    (its times are the bound's, not the cost's) and named, and kept in the build's."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "cost_scaling.py"
    spec = importlib.util.spec_from_file_location("cost_scaling", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "cost_scaling", module)  # its dataclasses look it up
    spec.loader.exec_module(module)
    rows = [
        {
            "n": n,
            "model_s": 1e-4 * n,
            "functions_s": 1e-3 * n**2,
            "build_s": 2e-3 * n**2,
            "cold_s": 60.0 if n == 200 else 1e-4 * n**3,
            "warm_s": 60.0 if n == 200 else 1e-5 * n**2,
            "cold_iterations": 9,
            "cold_status": "Maximum_WallTime_Exceeded" if n == 200 else "Solve_Succeeded",
            "warm_solves": 1,
            "ok": n != 200,
            "kkt_instructions": 100 * n**2,
        }
        for n in (5, 10, 20, 50, 100, 200)
    ]
    text = module.measured_markdown(rows, "header")
    fits = {
        r.split("|")[1].strip(): [float(v) for v in r.split("|")[2:4]]
        for r in text.splitlines()
        if r.startswith("| ") and r.split("|")[1].strip().endswith(("_s", "instructions"))
    }
    assert fits["cold_s"] == [3.0, 3.0] and fits["warm_s"] == [2.0, 2.0]
    assert fits["build_s"] == [2.0, 2.0] and fits["kkt_instructions"] == [2.0, 2.0]
    assert "n = 200 (Maximum_WallTime_Exceeded)" in text


def test_cost_scaling_script_recovers_power_laws(tmp_path):
    """``scripts/cost_scaling.py`` fits t ∝ nᵇ over the chain-N rows of a results.csv: exact
    power laws give their exponents back; a method on one length only gets no fit."""
    import subprocess
    import sys
    from pathlib import Path

    rows = []
    for n in (5, 10, 20, 40):
        rows.append(
            _row(
                scene=f"chain-{n}",
                model="full",
                method="a",
                size=n,
                time_s=1e-4 * n**2,
                warm_s=1e-5 * n**1.5,
                build_s=1e-3 * n**3,
            )
        )
        rows.append(
            _row(
                scene=f"chain-{n}",
                model="full",
                method="b",
                size=n,
                time_s=2e-3 * n,
                warm_s=1e-4 * n,
                build_s=1e-2 * n,
            )
        )
    rows.append(_row(scene="chain-5", model="full", method="c", size=5))
    rows.append(_row(scene="chain-80", model="full", method="b", size=80, success=False))
    rows.append(_row(scene="validation-psi30", model="full", method="a", size=10, time_s=9.0))
    csv_path, out = tmp_path / "results.csv", tmp_path / "scaling.md"
    csv_path.write_text(rows_csv(rows))
    script = Path(__file__).resolve().parents[1] / "scripts" / "cost_scaling.py"
    done = subprocess.run(
        [
            sys.executable,
            str(script),
            "--csv",
            str(csv_path),
            "--out",
            str(out),
            "--models",
            "full",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    table = out.read_text()
    assert done.stdout == table
    line = {
        r.split("|")[2].strip(): r.split("|")
        for r in table.splitlines()
        if r.startswith("| `full`")
    }
    assert set(line) == {"a", "b"}
    # cold solve, per iteration (3 iterations at every length), warm step, build
    assert [float(line["a"][k]) for k in (4, 5, 6, 7)] == [2.0, 2.0, 1.5, 3.0]
    assert [float(line["b"][k]) for k in (4, 5, 6, 7)] == [1.0, 1.0, 1.0, 1.0]
    assert line["b"][3].strip() == "5, 10, 20, 40"  # the failed 80-sphere row is left out
    assert "no fit: c (`full`, n = 5)" in table


def test_bench_command_exit_1_when_a_reference_solve_fails(tmp_path, monkeypatch, capsys):
    robot = suite.design_chain(4)
    p = pack_params(Base(), Environment(field=UniformField(0.04, (0.0, 0.0, 1.0))))
    monkeypatch.setattr(
        failures, "failure_cases", lambda quick=False: [HardCase("w", "t", robot, (p,))]
    )
    # an IPOPT reference limited to one iteration cannot converge from the straight chain
    monkeypatch.setattr(failures, "REFERENCE_OPTIONS", SolverOptions(tol=1e-12, max_iter=1))
    out = tmp_path / "b"
    argv = ["bench", "--only", "failures", "--out", str(out), "--methods", "ipopt"]
    assert main(argv) == 1
    assert "reference solve failed: hard: w" in capsys.readouterr().err
    assert (out / "failures.csv").stat().st_size > 0
    monkeypatch.setattr(failures, "REFERENCE_OPTIONS", SolverOptions(tol=1e-12))
    assert main(argv) == 0
