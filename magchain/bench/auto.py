"""``fidelity = "auto"`` against ``fidelity = "full"``: time, choice, estimated and actual error.

For each scene: :func:`magchain.scenes.solve.solve_scene` with ``auto`` and with ``full``,
each run once to build the solvers (``*_first_s``) and then ``repeats`` times more, reusing them
(``*_s``, the median: what a script solving many scenes of one robot pays per scene) — and the
reference (the exact field, all pairs, IPOPT at a tight tolerance, the same continuation).
``speedup`` is
``full_s / auto_s``; ``auto_error_m`` and ``full_error_m`` are the largest sphere position errors
of all steps against the reference.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

from ..scene import Base, ModelSettings, Scene
from ..scenes.fidelity import ladder_start, magnet_shape, scene_params, solve_steps
from ..scenes.solve import solve_scene
from .runner import csv_text, reference_solver, shape_error
from .suite import design_chain, field_env, validation_env, validation_robot

__all__ = ["AutoRow", "auto_csv", "auto_markdown", "auto_scenes", "run_auto"]


@dataclass(frozen=True)
class AutoRow:
    """One scene: auto's choice and estimate, times and errors of auto and full."""

    scene: str
    spheres: int
    tolerance: float
    auto_rung: str
    estimated_error: float
    auto_error_m: float
    full_error_m: float
    auto_first_s: float
    full_first_s: float
    auto_s: float
    full_s: float
    speedup: float
    reference_ok: bool = True
    auto_ok: bool = True
    full_ok: bool = True


def _validation_scene(name: str, psis: Sequence[float], direction: float) -> Scene:
    envs = tuple(replace(validation_env(p, direction), label=f"psi = {p:g} deg") for p in psis)
    return Scene(validation_robot(), Base(), envs, name=name)


def auto_scenes(quick: bool = False) -> list[Scene]:
    """The scenes compared: the validation experiment (both magnet directions) and design
    chains turned in a uniform field (no magnet: the symbolic rungs are exact there). A scene
    whose ``[model]`` asks for ``auto`` is compared at its own tolerance."""
    down = _validation_scene("validation-down", (0, 30, 60, 75, 90), 1.0)
    up = _validation_scene("validation-up", (90, 75, 60, 30), -1.0)
    chains = []
    envs = tuple(field_env(a) for a in (30.0, 60.0, 90.0))
    for n in (10, 20) if quick else (10, 20, 30):
        chains.append(Scene(design_chain(n), Base(), envs, name=f"chain-{n}-turn"))
    if not quick:  # long chains at a looser tolerance, where cheaper rungs qualify
        short = tuple(field_env(a) for a in (30.0, 32.0))  # all pairs of 100 spheres are slow
        loose = ModelSettings("auto", 1e-4)
        for n, steps in ((50, envs), (100, short)):
            scene = Scene(design_chain(n), Base(), steps, name=f"chain-{n}-turn", model=loose)
            chains.append(scene)
    return ([down] if quick else [down, up]) + chains


def _max_error(a, b) -> float:
    return max(shape_error(x, y) for x, y in zip(a, b, strict=True))


def _timed(scene: Scene, repeats: int) -> tuple[float, float, object]:
    """(first run, median of ``repeats`` further runs, the last result)."""
    t0 = time.perf_counter()
    solve_scene(scene)
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        res = solve_scene(scene)
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), res


def run_auto(
    scenes: Sequence[Scene],
    tolerance: float = 1e-5,
    progress: Callable[[str], None] | None = None,
    repeats: int = 3,
) -> list[AutoRow]:
    """One :class:`AutoRow` per scene (module doc); the repeated runs' time is the median of
    ``repeats``."""
    rows = []
    for scene in scenes:
        tol = scene.model.tolerance if scene.model.fidelity == "auto" else tolerance
        shape = magnet_shape(scene)
        ref_rung = "exact" if shape is not None else "full"
        ref_solver = reference_solver(scene.robot, ref_rung, shape)
        params = scene_params(scene)
        near = ladder_start(scene.robot, ref_rung, params[0], shape=shape)
        ref = solve_steps(ref_solver, params, near=near)
        a_first, a_time, auto = _timed(replace(scene, model=ModelSettings("auto", tol)), repeats)
        f_first, f_time, full = _timed(replace(scene, model=ModelSettings("full", tol)), repeats)
        est = auto.model["estimated_error"]
        rows.append(
            AutoRow(
                scene=scene.name,
                spheres=scene.robot.spheres,
                tolerance=tol,
                auto_rung=auto.model["name"],
                estimated_error=math.nan if est is None else float(est),
                auto_error_m=_max_error(auto.steps, ref),
                full_error_m=_max_error(full.steps, ref),
                auto_first_s=a_first,
                full_first_s=f_first,
                auto_s=a_time,
                full_s=f_time,
                speedup=f_time / a_time,
                reference_ok=all(r.success for r in ref),
                auto_ok=auto.success,
                full_ok=full.success,
            )
        )
        if progress is not None:
            r = rows[-1]
            progress(
                f"{r.scene:18s} auto -> {r.auto_rung:16s} {r.auto_s:7.3f} s (error "
                f"{r.auto_error_m:.2g} m)  full {r.full_s:7.3f} s (error {r.full_error_m:.2g} m)"
            )
    return rows


def auto_csv(rows: Sequence[AutoRow]) -> str:
    """The rows as CSV."""
    columns = [f.name for f in fields(AutoRow)]
    return csv_text(rows, columns, lambda v: f"{v:.4g}" if isinstance(v, float) else v)


def auto_markdown(rows: Sequence[AutoRow]) -> str:
    """The rows as a Markdown table."""
    lines = [
        "| scene | spheres | tolerance | auto picks | estimated | auto error | full error | auto "
        "| full | full / auto | first run: full / auto |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def err(e: float, ok: bool, ref_ok: bool) -> str:
        return "no reference" if not ref_ok else (f"{e:.2g} m" if ok else "**failed**")

    for r in rows:
        lines.append(
            f"| {r.scene} | {r.spheres} | {r.tolerance:.0e} m | `{r.auto_rung}` | "
            f"{r.estimated_error:.2g} m | "
            f"{err(r.auto_error_m, r.auto_ok, r.reference_ok)} | "
            f"{err(r.full_error_m, r.full_ok, r.reference_ok)} | {r.auto_s:.3g} s "
            f"({r.auto_first_s:.3g} s first) | {r.full_s:.3g} s ({r.full_first_s:.3g} s first) "
            f"| {r.speedup:.2f} | {r.full_first_s / r.auto_first_s:.2f} |"
        )
    return "\n".join(lines) + "\n"
