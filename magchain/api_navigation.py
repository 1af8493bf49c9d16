"""``navigate``: quasi-static insertion of a robot through a lumen, steered into a branch."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .navigation.insertion import InsertionRun, insert
from .navigation.output import navigation_json
from .navigation.scene_io import load_navigation, parse_navigation
from .navigation.settings import NavigationScene
from .solve.methods import DEFAULT_METHOD

__all__ = ["NavigationResult", "navigate"]


@dataclass(frozen=True)
class NavigationResult:
    """A finished insertion.

    Attributes
    ----------
    run : InsertionRun
        Every step (shape, loads, insertion force, contacts) and the verdict.
    """

    run: InsertionRun

    @property
    def status(self) -> str:
        """``entered``, ``missed``, ``stuck`` or ``failed``."""
        return self.run.status

    @property
    def steps(self) -> tuple[Any, ...]:
        """The steps (:class:`magchain.navigation.insertion.InsertionStep`)."""
        return self.run.steps

    def json(self) -> dict[str, Any]:
        """The JSON object of ``magchain navigate``."""
        return navigation_json(self.run)

    def to_json(self) -> str:
        """The text ``magchain navigate --out`` writes."""
        return json.dumps(self.json(), indent=2, allow_nan=False) + "\n"

    def plot(self, ax: Any = None) -> Any:
        """The insertion sequence over the lumen and the insertion force (a Figure); with
        ``ax``, only the sequence, drawn into that Axes (its Figure is returned)."""
        from .plots.navigation import draw_insertion, navigation_figure

        if ax is None:
            return navigation_figure(self.run)
        draw_insertion(ax, self.run)
        return ax.figure

    def animate(self, path: str | Path, fps: int = 10) -> None:
        """Write the insertion as a GIF to ``path`` (atomically)."""
        from .outputs import write_animation
        from .plots.navigation import animate_insertion

        write_animation(path, lambda tmp: animate_insertion(self.run, tmp, fps=fps))


def navigate(
    scene: NavigationScene | Mapping[str, Any] | str | Path,
    *,
    method: str = DEFAULT_METHOD,
    progress: Callable[[int, int], None] | None = None,
) -> NavigationResult:
    """Insert the scene's robot through its lumen step by step, steering toward the target.

    Parameters
    ----------
    scene : NavigationScene, mapping or path
        A navigation scene; its tables as a mapping, keyed as in a scene file (``robot``,
        ``lumen``, ``insertion``, ``tube``, ``steer``, ``field`` or ``magnet``, ...), checked
        as a file is (:class:`magchain.InputError` naming the key); or the path of its TOML
        file.
    method : str
        Forward method (:mod:`magchain.solve.methods`).
    progress : callable or None
        ``progress(done, total)`` after each inserted length.
    """
    if isinstance(scene, NavigationScene):
        nav = scene
    elif isinstance(scene, Mapping):
        nav = parse_navigation(scene)
    else:
        nav = load_navigation(scene)
    return NavigationResult(insert(nav, method=method, progress=progress))
