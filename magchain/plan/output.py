"""The JSON of ``magchain plan``: one target and a trajectory of targets."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .problem import TargetPlan

__all__ = ["plan_json", "trajectory_json", "trajectory_status"]


def plan_json(result: TargetPlan) -> dict[str, Any]:
    """The JSON object of ``magchain plan`` for one target (the keys of docs/json.md first)."""
    eq = result.equilibrium
    return {
        "status": result.status,
        "target": [float(v) for v in result.target],
        "tip": [float(v) for v in result.tip],
        "tip_error": float(result.tip_error),
        "magnet": result.pose.json(),
        "path": [q.json() for q in result.path],
        "stable": bool(result.stable),
        "shape": {
            "positions": np.asarray(eq.positions, dtype=float).tolist(),
            "dipoles": np.asarray(eq.dipoles, dtype=float).tolist(),
        },
        "solve_time_s": float(result.solve_time_s),
        "method": result.method,
        "iterations": int(result.iterations),
        "forward_solves": int(result.forward_solves),
        "planned_tip": [float(v) for v in result.planned_tip],
        "repaired": bool(result.repaired),
        "snap": bool(result.snap),
        "clearance": float(result.clearance),
        "min_eigenvalue": float(eq.min_eigenvalue) if np.isfinite(eq.min_eigenvalue) else None,
        "message": result.message,
    }


def trajectory_status(results: Sequence[TargetPlan]) -> str:
    """``"failed"`` if any target failed, else ``"reached"`` if every one was, else
    ``"unreachable"``."""
    if any(r.status == "failed" for r in results):
        return "failed"
    return "reached" if all(r.reached for r in results) else "unreachable"


def trajectory_json(results: Sequence[TargetPlan], scene: str = "") -> dict[str, Any]:
    """The JSON object of ``magchain plan --targets``: one :func:`plan_json` entry per target."""
    entries = [plan_json(r) for r in results]
    reached = sum(r.reached for r in results)
    return {
        "scene": scene,
        "status": trajectory_status(results),
        "reached": int(reached),
        "count": len(results),
        "solve_time_s": float(sum(r.solve_time_s for r in results)),
        "trajectory": entries,
    }
