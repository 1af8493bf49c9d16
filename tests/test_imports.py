"""Import-time laziness: the command line loads plotting and the exact magnet field only on use."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import scipy.constants

from magchain.physics.dipole import MU_0

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("matplotlib", "magpylib", "scipy.optimize", "scipy.constants")


def _loaded_after(code: str) -> list[str]:
    probe = f"import sys\n{code}\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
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


def test_mu0_is_scipy_codata_value():
    assert MU_0 == scipy.constants.mu_0
