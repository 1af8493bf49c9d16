"""The result of a fit as frozen data, and its JSON form (the ``magchain fit`` output)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..results import Equilibrium
from .metric import ErrorSummary

__all__ = ["Confounded", "FitResult", "ParameterEstimate", "StepFit"]


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(float(v)) else None


def _vec(a: NDArray[np.float64]) -> float | list[float | None] | None:
    vals = [_num(v) for v in np.ravel(a)]
    return vals[0] if len(vals) == 1 else vals


@dataclass(frozen=True)
class ParameterEstimate:
    """One estimated parameter, SI (``unit``); NaN where not reported (confounded).

    Attributes
    ----------
    name : str
    value, std, start, lower, upper : ndarray, shape (size,)
        Estimate, its standard deviation (0 for a held component), the scene's value, bounds.
    unit : str
    """

    name: str
    value: NDArray[np.float64]
    std: NDArray[np.float64]
    start: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    unit: str

    def json(self) -> dict[str, Any]:
        """``{"value", "std", "start", "lower", "upper", "unit"}`` (a number for a scalar
        parameter, a list for a vector; null where not reported)."""
        return {
            "value": _vec(self.value),
            "std": _vec(self.std),
            "start": _vec(self.start),
            "lower": _vec(self.lower),
            "upper": _vec(self.upper),
            "unit": self.unit,
        }


@dataclass(frozen=True)
class Confounded:
    """Parameters (components) the data cannot tell apart.

    ``correlation`` is the correlation of a pair's estimates; None for a single component the
    data do not depend on or for a group found from a near-singular direction.
    """

    parameters: tuple[str, ...]
    correlation: float | None

    def json(self) -> dict[str, Any]:
        """``{"parameters": [...], "correlation": number or null}``."""
        return {"parameters": list(self.parameters), "correlation": self.correlation}


@dataclass(frozen=True)
class StepFit:
    """One step: the measured centreline and the shapes at the scene's values and the estimate.

    Attributes
    ----------
    label : str
    measured : ndarray, shape (k, 3)
        m.
    before, after : Equilibrium
    errors_before, errors_after : ndarray, shape (n − 1,)
        Distance of every sphere centre but the base to the measured centreline, m.
    """

    label: str
    measured: NDArray[np.float64]
    before: Equilibrium
    after: Equilibrium
    errors_before: NDArray[np.float64]
    errors_after: NDArray[np.float64]

    def json(self) -> dict[str, Any]:
        """The step's entry of the fit JSON."""
        item: dict[str, Any] = {}
        if self.label:
            item["label"] = self.label
        item.update(
            {
                "error_mean": float(np.mean(self.errors_after)),
                "error_std": float(np.std(self.errors_after)),
                "error_max": float(np.max(self.errors_after)),
                "errors": [float(e) for e in self.errors_after],
                "before": {
                    "error_mean": float(np.mean(self.errors_before)),
                    "error_max": float(np.max(self.errors_before)),
                },
                "success": bool(self.after.success),
                "stable": bool(self.after.stable),
                "positions": np.asarray(self.after.positions).tolist(),
            }
        )
        return item


@dataclass(frozen=True)
class FitResult:
    """What :func:`magchain.fitting.estimate.fit` found.

    Attributes
    ----------
    scene : str
    status : str
        ``converged``; ``confounded`` (the least squares ended, but the data cannot tell the
        parameters in :attr:`confounded` apart); ``not_converged``; ``failed`` (the scene's
        own shapes could not be solved).
    parameters : tuple of ParameterEstimate
    before, after : ErrorSummary
        The paper's metric over all spheres of all steps at the scene's values and at the
        estimate, m.
    steps : tuple of StepFit
    iterations, evaluations, forward_solves : int
        Least-squares iterations (Jacobian evaluations), residual evaluations (sweeps over every
        step) and forward solves (continuation legs) spent.
    solve_time_s : float
    model : str
        The model rung used.
    confounded : tuple of Confounded
    correlation : ndarray, shape (P, P)
        Correlation of the estimated components (:attr:`names`).
    names : tuple of str
    condition_number : float
        Of the Jacobian with columns scaled to unit length.
    residual_std : float
        s, m: the residual standard deviation the uncertainties are scaled by.
    degrees_of_freedom : int
    """

    scene: str
    status: str
    parameters: tuple[ParameterEstimate, ...]
    before: ErrorSummary
    after: ErrorSummary
    steps: tuple[StepFit, ...]
    iterations: int
    evaluations: int
    forward_solves: int
    solve_time_s: float
    model: str
    confounded: tuple[Confounded, ...]
    correlation: NDArray[np.float64]
    names: tuple[str, ...]
    condition_number: float
    residual_std: float
    degrees_of_freedom: int

    @property
    def converged(self) -> bool:
        """The status is ``converged``."""
        return self.status == "converged"

    def value(self, name: str) -> NDArray[np.float64]:
        """The estimate of parameter ``name`` (shape (size,))."""
        return next(p.value for p in self.parameters if p.name == name)

    def std(self, name: str) -> NDArray[np.float64]:
        """The standard deviation of parameter ``name`` (shape (size,))."""
        return next(p.std for p in self.parameters if p.name == name)

    def json(self) -> dict[str, Any]:
        """The JSON object of ``magchain fit``."""
        corr = [[_num(v) for v in row] for row in np.asarray(self.correlation)]
        return {
            "scene": self.scene,
            "status": self.status,
            "model": self.model,
            "parameters": {p.name: p.json() for p in self.parameters},
            "error": {"before": self.before.json(), "after": self.after.json()},
            "confounded": [c.json() for c in self.confounded],
            "identifiability": {
                "names": list(self.names),
                "correlation": corr,
                "condition_number": _num(self.condition_number),
            },
            "residual_std": _num(self.residual_std),
            "degrees_of_freedom": self.degrees_of_freedom,
            "steps": [s.json() for s in self.steps],
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "forward_solves": self.forward_solves,
            "solve_time_s": self.solve_time_s,
        }

    def to_json(self) -> str:
        """The text ``magchain fit --out`` writes."""
        return json.dumps(self.json(), indent=2, allow_nan=False) + "\n"

    def plot(self, ax: Any = None) -> Any:
        """The fit figure (:func:`magchain.fitting.figure.fit_figure`); with ``ax``, only the
        measured centrelines and the shapes, drawn into that Axes. Returns the Figure."""
        from .figure import fit_figure

        return fit_figure(self, ax)
