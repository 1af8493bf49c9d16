"""The default method's compiled path: cache hits and misses, damaged entries, the fallback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from magchain.errors import InputError
from magchain.models.base import pack_params
from magchain.models.factory import build_model
from magchain.robots import BallChain
from magchain.scene import Base, Environment, Gravity, UniformField
from magchain.solve import codegen
from magchain.solve.methods import make_method

ROOT = Path(__file__).resolve().parents[1]
needs_cc = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def model():
    robot = BallChain.from_remanence(
        3, 3.175e-3, 1.32, sphere_mass=0.13e-3, skin_youngs_modulus=42.7e3, skin_thickness=5e-4
    )
    return build_model(robot)


def _params(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    env = Environment(
        field=UniformField(0.02, (np.cos(a), 0.0, np.sin(a))), gravity=Gravity((0.0, 0.0, -9.81))
    )
    return pack_params(Base(), env)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("MAGCHAIN_COMPILE", "auto")
    return tmp_path


def _replace(path: Path, data: bytes) -> None:
    """Put ``data`` at ``path`` as a new file (a library mapped by this process stays intact)."""
    tmp = path.with_suffix(".part")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _path_of_two_steps(solver):
    cold = solver.solve(_params(60.0))
    warm = solver.solve(_params(65.0), cold.x, cold.lam_g)
    return cold, warm


@pytest.fixture(scope="module")
def interpreted(model):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MAGCHAIN_COMPILE", "off")
        solver = make_method("newton", model)
    assert solver.codegen.startswith("interpreted: switched off")
    return _path_of_two_steps(solver)


@needs_cc
def test_compiled_on_a_miss_cached_on_a_hit_and_equal_to_interpreted(model, cache, interpreted):
    first = make_method("newton", model)
    assert first.codegen == "compiled" and not first.library_cached
    libs = list(cache.glob("magchain_newton-*.so"))
    assert len(libs) == 1
    second = make_method("newton", model)
    assert second.codegen == "compiled" and second.library_cached
    assert list(cache.glob("magchain_newton-*.so")) == libs  # the same key, no rebuild
    assert second._kkt is first._kkt  # loaded once per process: one library, one function
    for solver in (first, second):
        for got, want in zip(_path_of_two_steps(solver), interpreted, strict=True):
            assert got.success and got.stable == want.stable and got.status == want.status
            np.testing.assert_allclose(got.positions, want.positions, rtol=0, atol=1e-9)
            assert got.extra["codegen"] == "compiled"


@needs_cc
def test_a_damaged_library_is_rebuilt(model, cache, interpreted):
    make_method("newton", model)
    (lib,) = cache.glob("magchain_newton-*.so")
    _replace(lib, b"\x7fELF but truncated")
    solver = make_method("newton", model)
    assert solver.codegen == "compiled" and not solver.library_cached
    assert lib.stat().st_size > 1000
    got = solver.solve(_params(60.0))
    np.testing.assert_allclose(got.positions, interpreted[0].positions, rtol=0, atol=1e-9)


@needs_cc
def test_a_library_of_another_model_under_the_key_is_detected_and_rebuilt(model, cache):
    other = build_model(BallChain.from_remanence(3, 3.175e-3, 1.0))
    make_method("newton", other)
    (foreign,) = cache.glob("magchain_newton-*.so")
    make_method("newton", model)
    mine = next(p for p in cache.glob("magchain_newton-*.so") if p != foreign)
    _replace(mine, foreign.read_bytes())  # a stale entry: loads, but computes another model
    solver = make_method("newton", model)
    assert solver.codegen == "compiled" and not solver.library_cached
    ref = make_method("newton", model)
    assert ref.library_cached  # the rebuilt entry is the right one now
    x = model.initial(_params(60.0))
    lam = np.ones(model.lbg.shape[0])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MAGCHAIN_COMPILE", "off")
        graph = make_method("newton", model)
    p = _params(60.0)
    for got, want in zip(solver.kkt(x, p, lam), graph.kkt(x, p, lam), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_without_a_compiler_the_interpreted_path_runs(model, cache, interpreted, monkeypatch):
    monkeypatch.setenv("CC", str(cache / "no-such-compiler"))
    assert codegen.compiler() is None
    solver = make_method("newton", model)
    assert solver.codegen.startswith("interpreted: no C compiler")
    assert list(cache.glob("*.so")) == []
    for got, want in zip(_path_of_two_steps(solver), interpreted, strict=True):
        np.testing.assert_array_equal(got.positions, want.positions)  # the very same path
        assert got.extra["codegen"] == solver.codegen


@needs_cc
@pytest.mark.parametrize("policy", ["auto", "on"])
def test_a_cache_that_cannot_be_written_runs_interpreted(
    model, tmp_path, monkeypatch, interpreted, policy
):
    """A cache directory that cannot be created (here a file stands where its parent should
    be; a read-only home alike) is no error: the graphs run and the JSON says why."""
    (tmp_path / "file").write_text("not a directory")
    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path / "file" / "cache"))
    monkeypatch.setenv("MAGCHAIN_COMPILE", policy)
    solver = make_method("newton", model)
    assert solver.codegen.startswith("interpreted: cannot write the compile cache")
    for got, want in zip(_path_of_two_steps(solver), interpreted, strict=True):
        np.testing.assert_array_equal(got.positions, want.positions)
    with pytest.raises(codegen.CodegenUnavailable, match="cannot write the compile cache"):
        codegen.compile_source("t", codegen.CHORD_SOURCE)


@needs_cc
def test_larger_graphs_compile_in_the_background_for_the_next_run(model, cache, monkeypatch):
    monkeypatch.setattr(codegen, "SYNC_MAX_INSTRUCTIONS", 10)
    (cache / "pending").mkdir()
    (cache / "pending" / "old-format.c").write_text("left by an earlier version")
    first = make_method("newton", model)
    assert (
        first.codegen == "interpreted: compiling in the background, compiled from the next run on"
    )
    marker = cache / "pending" / ".worker"
    for _ in range(600):  # the detached compiler: at most a minute on a busy machine
        if not marker.exists():
            break
        time.sleep(0.1)
    assert not marker.exists()
    assert [job for job in (cache / "pending").iterdir() if job.name[0] != "."] == []
    # the solver kernels were queued with the library: the next run compiles nothing
    assert codegen._solver_job() is None and len(list(cache.glob("magchain_solver-*.so"))) == 1
    later = make_method("newton", model)
    assert later.codegen == "compiled" and later.library_cached


def test_graphs_above_the_auto_limit_run_interpreted(model, cache, monkeypatch):
    monkeypatch.setattr(codegen, "AUTO_MAX_INSTRUCTIONS", 10)
    solver = make_method("newton", model)
    assert solver.codegen.startswith("interpreted: graph of") and "too large" in solver.codegen


def test_an_unknown_policy_is_bad_input(model, monkeypatch):
    monkeypatch.setenv("MAGCHAIN_COMPILE", "sometimes")
    with pytest.raises(InputError, match="MAGCHAIN_COMPILE"):
        make_method("newton", model)


def test_cli_compile_option_and_the_json_field(tmp_path):
    out = tmp_path / "out.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MAGCHAIN_CACHE_DIR": str(tmp_path)}
    scene = ROOT / "problems" / "tip_magnet_rod.toml"
    cmd = [sys.executable, "-m", "magchain.cli", "solve", str(scene), "--out", str(out)]
    done = subprocess.run([*cmd, "--compile", "off"], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    steps = json.loads(out.read_text())["steps"]
    assert all(s["codegen"].startswith("interpreted: switched off") for s in steps)
    env["MAGCHAIN_COMPILE"] = "never"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert done.returncode == 2 and "MAGCHAIN_COMPILE" in done.stderr


_SIX = BallChain(
    spheres=6,
    sphere_diameter=0.9e-3,
    sphere_moment=5e-4,
    sphere_mass=3e-6,
    skin_youngs_modulus=4e4,
    skin_thickness=1e-4,
)


def _kernels_compiled(tmp_path, monkeypatch):
    """Every graph "too large" to compile whole, so that its kernels are compiled, into a
    cache of the test's own."""
    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("MAGCHAIN_COMPILE", "auto")
    monkeypatch.setattr(codegen, "AUTO_MAX_INSTRUCTIONS", 10)


@needs_cc
def test_kernels_compiled_where_the_whole_graph_is_not(tmp_path, monkeypatch):
    # a graph larger than the policy compiles calls its kernel Hessians compiled; the same KKT
    # values as the graphs'; and the JSON's codegen says so
    from magchain.models.ball_chain import build_ball_chain
    from magchain.solve import forward

    _kernels_compiled(tmp_path, monkeypatch)
    model = build_ball_chain(_SIX)
    funcs = forward.model_functions(model)
    assert funcs.kernels == "compiled"
    assert list(tmp_path.glob("magchain_kernels-*.so"))
    monkeypatch.setattr(forward, "_KERNEL_COMPILER", [])  # none registered: kernels as graphs
    plain = forward._build_functions(model, True)
    assert plain.kernels == "graphs"
    rng = np.random.default_rng(5)
    p = np.r_[np.zeros(3), 1.0, 0.0, 0.0, rng.normal(size=12) * 1e-2]
    x = model.initial(p) + 0.2 * rng.normal(size=model.nx)
    lam = rng.normal(size=model.g.numel())
    for a, b in zip(funcs["kkt"](x, p, 1.0, lam), plain["kkt"](x, p, 1.0, lam), strict=True):
        np.testing.assert_allclose(a.full(), b.full(), rtol=1e-13, atol=1e-13)
    solver = make_method("newton", model)
    assert solver.codegen.startswith("interpreted") and "kernels compiled" in solver.codegen


@needs_cc
def test_one_object_per_function_at_its_level_and_a_failing_part_reported(tmp_path, monkeypatch):
    import casadi as ca

    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 3)
    small = ca.Function("t_small", [x], [ca.sin(x)])
    large = ca.Function("t_large", [x], [ca.sum1(ca.cos(x) * ca.exp(x)) * x + ca.norm_2(x)])
    limit = codegen.graph_size(small)
    assert codegen.graph_size(large) > limit
    monkeypatch.setattr(codegen, "OPTIMIZE_MAX_INSTRUCTIONS", limit)
    parts = codegen._generate([small, large], "t")
    assert [q.opt for q in parts] == ["-Og", "-O0"]
    assert codegen._levels([small, large]) == ("t_small-Og", "t_large-O0")
    loaded, cached = codegen.load_library([small, large], "t")
    assert not cached
    v = np.array([0.3, -1.2, 2.0])
    for got, want in zip(loaded, (small, large), strict=True):
        np.testing.assert_allclose(got(v).full(), want(v).full(), rtol=1e-14, atol=0)
    broken = [parts[0], codegen._Part(parts[1].stem, "this is not C", "-O0", 1)]
    target = tmp_path / "broken.so"
    with pytest.raises(codegen.CodegenUnavailable, match="compiler failed"):
        codegen._build(broken, target)
    assert not target.exists()


@needs_cc
def test_a_long_generated_helper_compiles_in_a_file_of_its_own_with_the_same_bits(
    tmp_path, monkeypatch
):
    """A Function whose graph calls a long SX Function (as the KKT function calls its Hessian
    sum): the helper's generated code moves to a file of its own, the pieces link into one
    library, and its results are the unsplit library's bit for bit."""
    import casadi as ca

    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 4)
    terms = [
        ca.sin(x[i % 4]) * ca.cos(x[(i + 1) % 4]) + ca.exp(x[i % 3]) / (i + 1) for i in range(40)
    ]
    inner = ca.Function("t_inner", [x], [ca.vertcat(*terms)])
    xm = ca.MX.sym("x", 4)
    outer = ca.Function("t_outer", [xm], [2.0 * inner(xm) + ca.sum1(xm)])
    whole = codegen._generate([outer], "t_whole")
    assert len(whole) == 1  # shorter than SPLIT_MIN_LINES
    monkeypatch.setattr(codegen, "SPLIT_MIN_LINES", 20)
    split = codegen._generate([outer], "t_split")
    assert split[0].stem == "t_split_0"
    assert len(split) == 2 and split[1].stem.startswith("t_split_0_casadi_f")
    assert all(q.size == len(q.source) for q in split)
    libs = [
        codegen._compile(parts, name)[0] for parts, name in ((whole, "t_whole"), (split, "t_split"))
    ]
    got = [ca.external("t_outer", str(lib)) for lib in libs]
    for v in np.random.default_rng(3).normal(size=(20, 4)):
        a, b = (np.array(f(v)) for f in got)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(a, np.array(outer(v)), rtol=1e-13)
    assert codegen.split_generated("int f(void) { return 0; }", "t") == [
        ("t", "int f(void) { return 0; }")
    ]


def test_a_shipped_source_is_keyed_and_compiled_with_its_local_headers(tmp_path):
    """compile_source writes a header included from the source's own folder into the text it
    compiles and keys the cache by: a change to the header is a new library. The shipped
    kernels include the CasADi-call header and no other local one."""
    from magchain.compiling import source_text

    (tmp_path / "k.h").write_text("static int k(void) { return 1; }\n")
    body = "int f(void) { return k(); }\n"
    (tmp_path / "k.c").write_text('#include <math.h>\n#include "k.h"\n' + body)
    text = source_text(tmp_path / "k.c")
    assert "static int k(void)" in text and '#include "k.h"' not in text
    assert "#include <math.h>" in text  # system headers stay includes
    (tmp_path / "k.h").write_text("static int k(void) { return 2; }\n")
    assert source_text(tmp_path / "k.c") != text
    for shipped in codegen.SOLVER_SOURCES:
        got = source_text(shipped)
        assert "mc_function_load" in got and '#include "' not in got


def test_the_graph_revision_is_part_of_the_key(model, monkeypatch):
    """A cache filled before a change of the graphs that keeps their values (the same probe
    values) is not taken for the new code: the revision changes the key."""
    from magchain.solve.forward import model_functions

    funcs = [model_functions(model)[n] for n in codegen.NEWTON_FUNCTIONS]
    key = codegen.probe_key(funcs, ("-O2",))
    assert codegen.probe_key(funcs, ("-O2",)) == key
    monkeypatch.setattr(codegen, "GRAPH_REVISION", codegen.GRAPH_REVISION + "+")
    assert codegen.probe_key(funcs, ("-O2",)) != key


def _long_chain_policy(tmp_path, monkeypatch):
    """The kernel route of a long chain at six spheres: kernels compiled (the whole graph
    "too large") and the residual from their gradients from any length."""
    from magchain.solve import forward

    _kernels_compiled(tmp_path, monkeypatch)
    monkeypatch.setattr(forward, "KERNEL_GRADIENT_MIN_NX", 0)


@needs_cc
@pytest.mark.parametrize("rung", ["full", "exact", "k2-nogravity"])
def test_long_chains_take_the_residual_from_the_compiled_kernel_gradients(
    tmp_path, monkeypatch, rung
):
    # the residual ∇f + Jᵀλ from each family's kernel gradient compiled and mapped over its
    # instances (the sums in another order than reverse-mode differentiation's): the expanded
    # gradient's values to rounding, with rows appended to g and with term factors; the
    # Hessian from compiled maps of the kernel Hessians the graphs' bit for bit
    from dataclasses import replace

    import casadi as ca

    from magchain.fitting.parameters import factored_model
    from magchain.models.ball_chain import build_ball_chain
    from magchain.models.base import N_PARAMS
    from magchain.solve import forward

    _long_chain_policy(tmp_path, monkeypatch)
    base = build_ball_chain(_SIX, rung=rung)
    extra = ca.vertcat(ca.sin(base.x[0]) * base.x[5], base.x[3] ** 3)
    walled = replace(base, g=ca.vertcat(base.g, extra), lbg=np.r_[base.lbg, 0, 0])
    models = [walled] + ([factored_model(base)] if base.p.numel() == N_PARAMS else [])
    rng = np.random.default_rng(8)
    for m in models:
        funcs = forward._build_functions(m, True)
        assert funcs.kernels == "compiled"
        names = {f.name() for f in funcs["residual"].find_functions()}
        assert "lagrangian_gradient" in names
        assert any(n.endswith("_gradient_weighted") for n in names)  # the compiled maps
        with monkeypatch.context() as plain_env:
            plain_env.setattr(forward, "_KERNEL_COMPILER", [])
            plain = forward._build_functions(m, True)
        assert plain.kernels == "graphs" and plain["residual"].is_a("SXFunction")
        p = rng.normal(size=m.p.numel()) * 1e-2
        p[3:6] = [0.6, 0.0, 0.8]
        if m.p.numel() > base.p.numel() and rung != "exact":
            p[-4:] = [1.3, 0.8, 1.7, 1.1]
        for _ in range(5):
            x = m.initial(p) + 0.2 * rng.normal(size=m.nx)
            lam = rng.normal(size=m.g.numel())
            got, want = (f["residual"](x, p, lam) for f in (funcs, plain))
            grad, grad_want = got[0].full(), want[0].full()
            scale = np.max(np.abs(grad_want))
            assert np.max(np.abs(grad - grad_want)) <= 1e-13 * scale
            np.testing.assert_array_equal(got[1].full(), want[1].full())
            for a, b in zip(
                funcs["kkt"](x, p, 0.7, lam), plain["kkt"](x, p, 0.7, lam), strict=True
            ):
                np.testing.assert_array_equal(a.full(), b.full())


@needs_cc
def test_a_solve_on_the_kernel_residual_is_the_interpreted_solve(tmp_path, monkeypatch):
    # the shape and the verdict of a solve on the kernel route within 1e-9 m of the
    # interpreted path's (which differentiates the expanded sum)
    from magchain.models.ball_chain import build_ball_chain

    _long_chain_policy(tmp_path, monkeypatch)
    a = np.radians(70.0)
    env = Environment(
        field=UniformField(0.01, (np.cos(a), np.sin(a), 0.0)), gravity=Gravity((0.0, 0.0, -9.81))
    )
    p = pack_params(Base(), env)
    kernel = make_method("newton", build_ball_chain(_SIX)).solve(p)
    monkeypatch.setenv("MAGCHAIN_COMPILE", "off")
    plain = make_method("newton", build_ball_chain(_SIX)).solve(p)
    assert kernel.success and plain.success
    assert np.max(np.abs(kernel.positions - plain.positions)) <= 1e-9
    assert kernel.stable == plain.stable
    assert plain.positions[-1][1] > 1e-3  # bent towards the field, not straight along x
