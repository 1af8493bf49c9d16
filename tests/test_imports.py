"""Import-time laziness: the command line loads plotting and the exact magnet field only on use."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import scipy.constants

from magchain.physics.dipole import MU_0

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("matplotlib", "magpylib", "scipy.optimize", "scipy.constants")
OTHER_COMMANDS = ("magchain.plan.planner", "magchain.scenes.plan", "magchain.workspace")
"""Modules of the planning and workspace commands, which a solve does not use."""


def _loaded_after(code: str, watched: tuple[str, ...] = HEAVY) -> list[str]:
    probe = f"import sys\n{code}\nprint(' '.join(m for m in {watched!r} if m in sys.modules))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, env=env, check=True
    )
    return out.stdout.split()


def test_cli_parser_loads_no_plotting_nor_exact_field():
    assert _loaded_after("from magchain.cli import build_parser\nbuild_parser()") == []


def test_solving_a_scene_without_magnet_loads_neither(tmp_path):
    scene = ROOT / "problems" / "particle_rod.toml"
    out = tmp_path / "out.json"
    args = ["solve", str(scene), "--out", str(out)]
    code = f"from magchain.cli import main\nassert main({args!r}) == 0"
    assert _loaded_after(code) == []
    assert out.exists()


def test_the_exact_field_needs_no_magpylib_unless_asked_for(tmp_path, monkeypatch):
    """A magnet scene whose model picks the exact cylinder field (``fidelity = "auto"``) is
    solved without magpylib; with ``MAGCHAIN_FIELD=magpylib`` magpylib evaluates the same
    closed form, and the shapes agree within 1e-9 m."""
    scene = ROOT / "problems" / "validation_down.toml"
    shapes = []
    for backend in ("magchain", "magpylib"):
        monkeypatch.setenv("MAGCHAIN_FIELD", backend)
        out = tmp_path / f"{backend}.json"
        args = ["solve", str(scene), "--out", str(out)]
        code = f"from magchain.cli import main\nassert main({args!r}) == 0"
        loaded = _loaded_after(code, ("magpylib",))
        assert loaded == ([] if backend == "magchain" else ["magpylib"])
        data = json.loads(out.read_text())
        assert data["model"]["name"] == "exact"
        shapes.append(np.array([s["positions"] for s in data["steps"]]))
    np.testing.assert_allclose(shapes[0], shapes[1], rtol=0, atol=1e-9)


def test_solving_loads_neither_the_planners_nor_the_workspace_study(tmp_path):
    scene = ROOT / "problems" / "particle_rod.toml"
    args = ["solve", str(scene), "--out", str(tmp_path / "out.json")]
    code = f"from magchain.cli import main\nassert main({args!r}) == 0"
    assert _loaded_after(code, OTHER_COMMANDS) == []
    script = "import magchain as mc\nmc.solve(mc.load_scene(" + repr(str(scene)) + "))"
    assert _loaded_after(script, OTHER_COMMANDS) == []
    # and planning does load the planner (the probe sees what it watches)
    planning = _loaded_after("import magchain as mc\nmc.plan", OTHER_COMMANDS)
    assert "magchain.plan.planner" in planning


def test_mu0_is_scipy_codata_value():
    assert MU_0 == scipy.constants.mu_0


def test_a_chain_scene_is_solved_without_importing_scipy_linalg(tmp_path):
    """The validation chain's solve (model choice, continuation, verdicts) calls SciPy's LAPACK
    through :mod:`magchain.solve.lapack` and so never imports ``scipy.linalg`` (a few tenths
    of a second), compiled or interpreted; the probe does see it once it is imported."""
    watched = ("scipy.linalg", "scipy.sparse")
    for policy in ("off", "auto"):
        out = tmp_path / f"{policy}.json"
        args = ["solve", str(ROOT / "problems" / "validation_down.toml"), "--out", str(out)]
        code = (
            f"import os\nos.environ['MAGCHAIN_COMPILE'] = {policy!r}\n"
            f"from magchain.cli import main\nassert main({args!r}) == 0"
        )
        assert _loaded_after(code, watched) == []
        assert json.loads(out.read_text())["steps"][0]["success"]
    assert _loaded_after("import magchain.solve.lapack\nimport scipy.linalg", watched) == [
        "scipy.linalg"
    ]


def test_a_long_all_pairs_chain_is_certified_without_scipy_sparse(tmp_path):
    """A 40-sphere chain with all pairs (its stability certificate tried first, from 200
    variables) has a dense Hessian: the certificate's products are dense and no band ordering
    is looked for, so neither SciPy's sparse matrices nor their graphs are imported."""
    scene = tmp_path / "chain.toml"
    scene.write_text(
        'name = "chain-40"\n[robot]\ndesign = "ball_chain"\nspheres = 40\n'
        "sphere_diameter = 0.9e-3\nsphere_remanence = 1.48\nskin_youngs_modulus = 42.7e3\n"
        'skin_thickness = 0.05e-3\n[model]\nfidelity = "full"\n[[steps]]\nlabel = "30 deg"\n'
        "field = { strength = 0.01, direction = [0.866025403784, 0.5, 0.0] }\n"
    )
    out = tmp_path / "out.json"
    args = ["solve", str(scene), "--out", str(out)]
    code = f"from magchain.cli import main\nassert main({args!r}) == 0"
    assert _loaded_after(code, ("scipy.sparse",)) == []
    step = json.loads(out.read_text())["steps"][0]
    assert step["success"] and step["stable"]
