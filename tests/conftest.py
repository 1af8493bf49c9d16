"""Shared fixtures: the shipped scenes, the paper's validation chain, small test chains."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
# the default method compiles its functions where a C compiler exists; the suite runs the
# interpreted graphs unless asked (MAGCHAIN_COMPILE=auto|on), and tests/test_codegen.py
# exercises the compiled path, its cache and its fallback explicitly
os.environ.setdefault("MAGCHAIN_COMPILE", "off")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from scipy.constants import mu_0

from magchain.robots import BallChain
from magchain.scene_io import load_scene

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"

D = 3.175e-3
"""Sphere diameter of the paper's validation chain, m."""
BR = 1.32
"""Remanence of its N42 spheres, T."""
SKIN_E = 42.7e3
"""Young's modulus of Ecoflex 00-30, Pa."""
SKIN_T = 0.3e-3
"""Skin wall thickness of the test chains, m."""


@pytest.fixture(scope="session")
def problems_dir() -> Path:
    """The directory of the shipped scene files."""
    return PROBLEMS


@pytest.fixture(scope="session")
def validation_robot() -> BallChain:
    """The ten-sphere chain of the paper's model-validation experiment, as shipped."""
    return load_scene(PROBLEMS / "validation_down.toml").robot


@pytest.fixture(scope="session")
def chain_factory():
    """``make(n, skin=False, mass=0.0)``: a chain of ``n`` validation spheres (N42, 3.175 mm)."""

    def make(n: int, skin: bool = False, mass: float = 0.0) -> BallChain:
        extra = {"skin_youngs_modulus": SKIN_E, "skin_thickness": SKIN_T} if skin else {}
        return BallChain.from_remanence(n, D, BR, sphere_mass=mass, **extra)

    return make


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator (each test gets the same stream)."""
    return np.random.default_rng(20240611)


@pytest.fixture(autouse=True)
def _close_figures():
    """Close every Matplotlib figure a test opened."""
    yield
    plt.close("all")


def _reference_energy(robot, base, env, positions, dipoles) -> dict[str, float]:
    """Energy terms in J of a ball chain shape, from plain NumPy formulas (not the model code).

    Parameters: a ``BallChain``, its ``Base``, an ``Environment``, sphere centres (n, 3) in m and
    unit dipoles (n, 3).
    """
    p = np.asarray(positions, dtype=float)
    u = np.asarray(dipoles, dtype=float)
    n = p.shape[0]
    km = mu_0 / (4.0 * np.pi)
    m = robot.sphere_moment
    chain = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            r = p[j] - p[i]
            dist = np.linalg.norm(r)
            rh = r / dist
            chain += km * m * m * (u[i] @ u[j] - 3.0 * (u[i] @ rh) * (u[j] @ rh)) / dist**3
    external = 0.0
    for i in range(n):
        b = env.field_vector.copy()
        if env.magnet is not None:
            r = p[i] - np.asarray(env.magnet.position)
            dist = np.linalg.norm(r)
            rh = r / dist
            mm = env.magnet.moment_vector
            b += km * (3.0 * (mm @ rh) * rh - mm) / dist**3
        external -= m * (u[i] @ b)
    skin = 0.0
    ei = robot.skin_bending_stiffness
    links = [np.asarray(base.direction)] + [p[k + 1] - p[k] for k in range(n - 1)]
    for a, b in itertools.pairwise(links):
        c = np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)
        theta = np.arccos(c)
        skin += ei / robot.sphere_diameter * theta * np.tan(theta / 2.0)
    gravity = -robot.sphere_mass * float(np.sum(p @ env.gravity_vector))
    terms = {"chain": chain, "external": external, "skin": skin, "gravity": gravity}
    terms["total"] = sum(terms.values())
    return terms


@pytest.fixture(scope="session")
def reference_energy():
    """``energy(robot, base, env, positions, dipoles) -> {term: J}``, independent of the model."""
    return _reference_energy


@pytest.fixture(scope="module")
def gimbal_path(problems_dir):
    """The validation chain's load path (``problems/validation_down.toml``, the magnet on its
    gimbal), for one test module."""
    from magchain.bench.loads import validation_path

    return validation_path(problems_dir / "validation_down.toml")


@pytest.fixture(scope="module")
def compiled_solver(gimbal_path):
    """The default method on the validation chain with its functions and the C kernels of
    :mod:`magchain.solve.chord` compiled, one per test module (tests change its attributes)."""
    from magchain.models.factory import build_model
    from magchain.solve.chord import ChordKernel
    from magchain.solve.methods import make_method

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MAGCHAIN_COMPILE", "on")
        s = make_method("newton", build_model(gimbal_path.robot))
    assert s.codegen == "compiled" and isinstance(s.chord_kernel, ChordKernel)
    return s
