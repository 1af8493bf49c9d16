"""The JSON of ``magchain navigate`` (one object per insertion; see docs/ "Navigation")."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..physics.dipole import dipole_field
from .insertion import InsertionRun, InsertionStep

__all__ = ["navigation_json", "step_json"]


def _floats(a: Any) -> Any:
    arr = np.asarray(a, dtype=float)
    return np.where(np.isfinite(arr), arr, None).tolist()


def _number(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _field_at(step: InsertionStep, point: np.ndarray) -> np.ndarray:
    env = step.env
    b = np.array(env.field_vector, dtype=float)
    if env.magnet is not None:
        m = env.magnet
        b = b + np.asarray(
            dipole_field(point - np.asarray(m.position), np.asarray(m.moment_vector)), float
        ).reshape(3)
    return b


def step_json(run: InsertionRun, step: InsertionStep) -> dict[str, Any]:
    """One step's JSON object: the contract's keys first, then magchain's extensions."""
    eq = step.equilibrium
    n = run.n_robot
    pos = np.asarray(eq.positions, dtype=float)
    dip = np.asarray(eq.dipoles, dtype=float)
    contacts = []
    for c in eq.extra.get("contacts", []):
        row = int(c["sphere"])
        if row < n:
            contacts.append(dict(c))
        else:
            item = {k: v for k, v in c.items() if k != "sphere"}
            contacts.append({"tube_node": row - run.tube_rows.start, **item})
    env = step.env
    tip = np.asarray(eq.tip, dtype=float)
    b_tip = _field_at(step, tip)
    nb = float(np.linalg.norm(b_tip))
    out: dict[str, Any] = {
        "inserted": float(step.inserted),
        "success": bool(eq.success),
        "stable": bool(eq.stable),
        "snap": bool(eq.snap),
        "positions": _floats(pos[:n]),
        "dipoles": _floats(dip[:n]),
        "tip": _floats(tip),
        "tip_branch": step.tip_branch,
        "contacts": contacts,
        "insertion_force": _number(step.insertion_force),
        "field": None
        if env.field is None
        else {"strength": env.field.strength, "direction": list(env.field.direction)},
        "magnet": None
        if env.magnet is None
        else {"position": list(env.magnet.position), "direction": list(env.magnet.direction)},
        "tube": _floats(pos[run.tube_rows]) if run.tube_rows.stop > run.tube_rows.start else None,
        "status": eq.status,
        "stuck": bool(step.stuck),
        "tip_arc": _number(step.tip_arc),
        "clearance": _number(step.clearance),
        "tip_field": {
            "strength": nb,
            "direction": (b_tip / nb).tolist() if nb > 0.0 else [0.0, 0.0, 0.0],
        },
        "energy": {k: _number(v) for k, v in step.energy.items()},
        "iterations": int(eq.iterations),
        "substeps": int(eq.substeps),
        "solve_time_s": float(eq.solve_time_s),
    }
    return out


def navigation_json(run: InsertionRun) -> dict[str, Any]:
    """The JSON object of ``magchain navigate``."""
    nav = run.scene
    tube = nav.tube
    return {
        "scene": nav.name,
        "design": nav.scene.robot.design,
        "status": run.status,
        "target": nav.steer.target,
        "policy": nav.steer.policy,
        "source": nav.source,
        "tube": None
        if tube is None
        else {
            "outer_diameter": tube.outer_diameter,
            "inner_diameter": tube.inner_diameter,
            "youngs_modulus": tube.youngs_modulus,
        },
        "peak_insertion_force": _number(
            max(
                (s.insertion_force for s in run.steps if np.isfinite(s.insertion_force)),
                default=float("nan"),
            )
        ),
        "min_clearance": _number(min((s.clearance for s in run.steps), default=float("nan"))),
        "solve_time_s": float(run.solve_time_s),
        "steps": [step_json(run, s) for s in run.steps],
    }
