"""magchain: statics, inverse planning and design studies for magnetic ball chain robots.

The public API, in SI units throughout::

    import magchain as mc

    scene = mc.load_scene("problems/validation_down.toml")  # or build one: mc.Scene(...)
    result = mc.solve(scene)
    result.steps[-1].tip  # ndarray, shape (3,), m
    result.plot()  # a matplotlib Figure
    result.to_json()  # the JSON text `magchain solve --out` writes

Scenes are built from frozen, validated data classes whose keywords are the keys of a scene
file, checked as the file is (:class:`InputError` naming the key). The names below resolve on
first use, so ``import magchain`` loads no numerical library. Everything not in ``__all__`` is
private by convention.
"""

from __future__ import annotations

import importlib
import sys
import types

TYPE_CHECKING = False  # typing.TYPE_CHECKING for type checkers, without importing typing

__version__ = "0.1.0"

_EXPORTS: dict[str, str] = {
    # robot designs
    "BallChain": "robots",
    "TipMagnetRod": "robots",
    "ParticleRod": "robots",
    # scenes: the robot's base, its loads per step, settings
    "Base": "scene",
    "UniformField": "scene",
    "Magnet": "scene",
    "Gravity": "scene",
    "Environment": "scene",
    "Lumen": "lumen.geometry",
    "Branch": "lumen.geometry",
    "PlanSettings": "scene",
    "ModelSettings": "scene",
    "Scene": "scene",
    "load_scene": "scene_io",
    # computations and their results
    "solve": "api",
    "SolveResult": "api",
    "plan": "api_plan",
    "PlanResult": "api_plan",
    "TargetPlan": "plan.problem",
    "workspace": "api_workspace",
    "WorkspaceResult": "api_workspace",
    "WorkspaceSettings": "workspace",
    "WorkspaceStudy": "workspace",
    "load_workspace": "workspace",
    "fit": "fitting.estimate",
    "FitResult": "fitting.result",
    "navigate": "api_navigation",
    "NavigationResult": "api_navigation",
    "Pose": "plan.problem",
    "Equilibrium": "results",
    # errors
    "InputError": "errors",
    "MagchainError": "errors",
}
"""Public name -> the module (under magchain) that defines it."""

__all__ = [
    "BallChain",
    "Base",
    "Branch",
    "Environment",
    "Equilibrium",
    "FitResult",
    "Gravity",
    "InputError",
    "Lumen",
    "MagchainError",
    "Magnet",
    "ModelSettings",
    "NavigationResult",
    "ParticleRod",
    "PlanResult",
    "PlanSettings",
    "Pose",
    "Scene",
    "SolveResult",
    "TargetPlan",
    "TipMagnetRod",
    "UniformField",
    "WorkspaceResult",
    "WorkspaceSettings",
    "WorkspaceStudy",
    "fit",
    "load_scene",
    "load_workspace",
    "navigate",
    "plan",
    "solve",
    "workspace",
]

if TYPE_CHECKING:  # for type checkers and documentation tools; at run time: __getattr__
    from .api import SolveResult, solve
    from .api_navigation import NavigationResult, navigate
    from .api_plan import PlanResult, plan
    from .api_workspace import WorkspaceResult, workspace
    from .errors import InputError, MagchainError
    from .fitting.estimate import fit
    from .fitting.result import FitResult
    from .lumen.geometry import Branch, Lumen
    from .plan.problem import Pose, TargetPlan
    from .results import Equilibrium
    from .robots import BallChain, ParticleRod, TipMagnetRod
    from .scene import (
        Base,
        Environment,
        Gravity,
        Magnet,
        ModelSettings,
        PlanSettings,
        Scene,
        UniformField,
    )
    from .scene_io import load_scene
    from .workspace import WorkspaceSettings, WorkspaceStudy, load_workspace


_FUNCTIONS_OVER_PACKAGES = frozenset({"solve", "plan", "workspace"})
"""Public functions named like a subpackage or module of magchain (magchain/solve/, ...)."""


class _Package(types.ModuleType):
    """The type of the ``magchain`` module: ``magchain.solve`` (``plan``, ``workspace``) stays
    the public function when the subpackage of that name is imported. Import the machinery
    itself with from-imports: ``from magchain.solve.forward import SolverOptions``."""

    def __setattr__(self, name: str, value: object) -> None:
        if name in _FUNCTIONS_OVER_PACKAGES and isinstance(value, types.ModuleType):
            return  # the import system binding the subpackage: it stays in sys.modules
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> object:
    """Import the module of a public name on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
