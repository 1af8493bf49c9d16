"""How every fit parameter enters the model, with exact derivatives.

The solvers see a model through its parameter vector p (18 numbers per step:
:mod:`magchain.models.base`) and its robot constants, which are baked into the symbolic graph. A fit
needs the derivative of every step's equilibrium with respect to both. Both are exact CasADi
derivatives here, without rebuilding a model when a value changes:

*Loads and pose* (``magnet.*``, ``field.strength``, ``gravity.acceleration``, ``base.*``) are
functions of p: the parameter map p_i(θ) of step i is a CasADi expression (an offset added to the
magnet's position, the magnet's moment and the uniform field scaled, gravity and the base position
replaced, the base direction turned by a rotation vector), differentiated exactly.

*Robot constants* (``robot.*``) scale whole energy terms. In units of the model's energy scale E0
(fixed at the scene's values), the chain's energy is ∝ m², the external one ∝ m (m the sphere
moment, ∝ its remanence), the skin's ∝ E·I(t) with I(t) = π((d + 2t)⁴ − d⁴)/64, and gravity's ∝
the sphere mass; nothing else in the model depends on them. :func:`factored_model` multiplies each
term ``chain``, ``external``, ``skin``, ``gravity`` by a factor taken as four more entries of p (one
at the scene's values), so the model is built once and the factors are ordinary parameters with
exact derivatives. (``tests/test_fit.py`` checks the factored model against a model rebuilt at
other values.) A term the scene does not have (no skin, no mass) cannot be scaled: such a
parameter is refused.

The implicit-function derivatives of the equilibrium (:class:`magchain.solve.sensitivity.
KKTSensitivity`) are then taken with respect to the 22 entries of p, and the chain rule through
p_i(θ) gives those with respect to θ.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..models.base import N_PARAMS, PARAM_SLICES, SymbolicModel, pack_params
from ..physics.dipole import MU_0
from ..robots import BallChain
from ..scene import ParameterBounds, Scene

__all__ = [
    "TERM_FACTORS",
    "FitParameter",
    "ParameterMap",
    "factored_model",
    "rotate",
]

TERM_FACTORS = ("chain", "external", "skin", "gravity")
"""The energy terms scaled by the four extra parameters of :func:`factored_model`, in order."""

UNITS = {
    "robot.sphere_remanence": "T",
    "robot.sphere_moment": "A m^2",
    "robot.sphere_mass": "kg",
    "robot.skin_youngs_modulus": "Pa",
    "robot.skin_thickness": "m",
    "magnet.remanence": "T",
    "magnet.moment": "A m^2",
    "magnet.offset": "m",
    "field.strength": "T",
    "gravity.acceleration": "m/s^2",
    "base.position": "m",
    "base.rotation": "rad",
}


def factored_model(model: SymbolicModel) -> SymbolicModel:
    """``model`` with its four energy terms multiplied by factors appended to p (module doc).

    The parameter vector becomes (p, f_chain, f_external, f_skin, f_gravity), shape (22,); the
    factors are one at the values the model was built with.

    Raises
    ------
    InputError
        (key ``model.fidelity``) when the model already has parameters beyond the 18 of a scene
        (rungs that re-sample the exact field or work in a plane): a fit needs every parameter's
        derivative, and those extra parameters are not functions the fit can differentiate.
    """
    if int(model.p.numel()) != N_PARAMS:
        raise InputError(
            "model.fidelity",
            f"rung {model.rung!r} takes parameters beyond the scene's (a plane or a re-sampled "
            "field); a fit needs a rung whose every parameter is a scene value: full, kN, "
            "noskin, nogravity",
        )
    f = ca.SX.sym("term_factor", len(TERM_FACTORS))
    terms = dict(model.terms)
    for i, key in enumerate(TERM_FACTORS):
        terms[key] = f[i] * terms[key]
    initial = model.initial
    # the kernels' Hessian scaled the same way (without, Newton's matrix and the stability
    # test were those of the unscaled terms once a factor left 1)
    inner = dict(model.hessian_factors or {})
    factors = {
        key: inner[key] * f[i] if key in inner else f[i] for i, key in enumerate(TERM_FACTORS)
    }
    return replace(
        model,
        p=ca.vertcat(model.p, f),
        terms=terms,
        hessian_factors=factors,
        initial=lambda p: initial(np.asarray(p, dtype=float)[:N_PARAMS]),
        meta={**model.meta, "term_factors": TERM_FACTORS},
    )


def rotate(r: ca.SX, v: ca.SX) -> ca.SX:
    """``v`` turned by the rotation vector ``r`` (axis × angle, rad): Rodrigues' formula, its
    coefficients sin(a)/a and (1 − cos a)/a² as Taylor series to a¹⁰ (smooth at a = 0; relative
    error below 1e-10 for a <= 0.5 rad)."""
    a2 = ca.dot(r, r)
    s = 1 - a2 / 6 + a2**2 / 120 - a2**3 / 5040 + a2**4 / 362880 - a2**5 / 39916800
    c = 0.5 - a2 / 24 + a2**2 / 720 - a2**3 / 40320 + a2**4 / 3628800 - a2**5 / 479001600
    rv = ca.cross(r, v)
    return v + s * rv + c * ca.cross(r, rv)


@dataclass(frozen=True)
class FitParameter:
    """One parameter to estimate.

    Attributes
    ----------
    name : str
        Its key (:data:`magchain.scene.FIT_PARAMETERS`).
    start, lower, upper : ndarray, shape (size,)
        The scene's value and the bounds, SI (the unit in :attr:`unit`).
    unit : str
    """

    name: str
    start: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    unit: str

    @property
    def size(self) -> int:
        """Number of components."""
        return int(self.start.shape[0])

    @property
    def free(self) -> NDArray[np.bool_]:
        """Components estimated (the others have lower == upper and are held)."""
        return self.lower < self.upper

    def component_names(self) -> list[str]:
        """``name`` for a scalar, ``name[i]`` for each component of a vector."""
        return [self.name] if self.size == 1 else [f"{self.name}[{i}]" for i in range(self.size)]


def _first(scene: Scene, attr: str) -> Any:
    return next((getattr(e, attr) for e in scene.steps if getattr(e, attr) is not None), None)


def _start(scene: Scene, name: str) -> NDArray[np.float64]:
    """The scene's value of parameter ``name``; InputError when the scene cannot vary it."""
    robot = scene.robot
    group = name.split(".", 1)[0]
    if group == "robot":
        if not isinstance(robot, BallChain):  # the fields below are the ball chain's
            raise InputError(
                name, f"robot constants are estimated for the ball chain only, not {robot.design!r}"
            )
        d = robot.sphere_diameter
        values = {
            "robot.sphere_remanence": MU_0 * robot.sphere_moment / (math.pi * d**3 / 6.0),
            "robot.sphere_moment": robot.sphere_moment,
            "robot.sphere_mass": robot.sphere_mass,
            "robot.skin_youngs_modulus": robot.skin_youngs_modulus,
            "robot.skin_thickness": robot.skin_thickness,
        }
        v = values[name]
        if v <= 0.0:
            what = "gravity term" if name == "robot.sphere_mass" else "skin"
            raise InputError(
                name,
                f"the scene's value is {v!r}: the model has no {what} to scale (give a "
                "value > 0 to start from)",
            )
        return np.array([v])
    if group == "magnet":
        mag = _first(scene, "magnet")
        if mag is None:
            raise InputError(name, "the scene has no magnet")
        if name == "magnet.offset":
            return np.zeros(3)
        return np.array([mag.polarization if name == "magnet.remanence" else mag.moment])
    if name == "field.strength":
        fld = _first(scene, "field")
        if fld is None or fld.strength <= 0.0:
            raise InputError(name, "the scene has no uniform field (strength > 0) to scale")
        return np.array([fld.strength])
    if name == "gravity.acceleration":
        return np.asarray(scene.steps[0].gravity_vector, dtype=float)
    if name == "base.position":
        return np.asarray(scene.base.position, dtype=float)
    return np.zeros(3)  # base.rotation


def _check_pairs(names: Sequence[str]) -> None:
    for a, b in (
        ("robot.sphere_remanence", "robot.sphere_moment"),
        ("magnet.remanence", "magnet.moment"),
    ):
        if a in names and b in names:
            raise InputError(b, f"give {a} or {b}, not both (one is the other times a constant)")


class ParameterMap:
    """The fit parameters θ and every step's parameter vector p_i(θ) with its derivative.

    θ holds the free components (bounds apart) of the parameters, in the order given.

    Parameters
    ----------
    scene : Scene
    bounds : mapping of str to ParameterBounds
        The ``[fit.parameters]`` table.

    Raises
    ------
    InputError
        Naming ``parameters.<key>``: a parameter the scene cannot vary, bounds that do not
        hold the scene's value.
    """

    def __init__(self, scene: Scene, bounds: Mapping[str, ParameterBounds]) -> None:
        _check_pairs(list(bounds))
        params = []
        for name, b in bounds.items():
            try:
                start = _start(scene, name)
            except InputError as err:
                raise InputError(f"parameters.{name}", err.message) from None
            lo, hi = np.asarray(b.lower, dtype=float), np.asarray(b.upper, dtype=float)
            if lo.shape != start.shape or np.any(start < lo) or np.any(start > hi):

                def shown(a: NDArray[np.float64]) -> object:
                    return a.tolist() if a.size > 1 else float(a[0])

                raise InputError(
                    f"parameters.{name}",
                    f"the bounds {shown(lo)} to {shown(hi)} do not hold the scene's value "
                    f"{shown(start)}",
                )
            params.append(FitParameter(name, start, lo, hi, UNITS[name]))
        self.parameters: tuple[FitParameter, ...] = tuple(params)
        self.scene = scene
        self._p0 = [pack_params(scene.base, env) for env in scene.steps]
        full = np.concatenate([p.start for p in params]) if params else np.zeros(0)
        free = np.concatenate([p.free for p in params]) if params else np.zeros(0, bool)
        self._full_start = full
        self._free = free
        self.start = full[free]
        self.lower = np.concatenate([p.lower for p in params])[free] if params else full
        self.upper = np.concatenate([p.upper for p in params])[free] if params else full
        names = [n for p in params for n in p.component_names()]
        self.names: tuple[str, ...] = tuple(n for n, f in zip(names, free, strict=True) if f)
        self._fn = self._build()

    @property
    def size(self) -> int:
        """Number of estimated components."""
        return int(self.start.shape[0])

    def _build(self) -> ca.Function:
        theta = ca.SX.sym("theta", self.size)
        p0 = ca.SX.sym("p0", N_PARAMS)
        # θ with the held components as constants
        full: list[Any] = []
        k = 0
        for v, f in zip(self._full_start, self._free, strict=True):
            if f:
                full.append(theta[k])
                k += 1
            else:
                full.append(float(v))
        values: dict[str, ca.SX] = {}
        i = 0
        for prm in self.parameters:
            values[prm.name] = ca.vertcat(*full[i : i + prm.size])
            i += prm.size
        pieces = {k: p0[s] for k, s in PARAM_SLICES.items()}
        starts = {p.name: p.start for p in self.parameters}

        def ratio(name: str) -> ca.SX:
            return values[name] / float(starts[name][0])

        if "base.position" in values:
            pieces["base_pos"] = values["base.position"]
        if "base.rotation" in values:
            pieces["base_dir"] = rotate(values["base.rotation"], pieces["base_dir"])
        if "magnet.offset" in values:
            pieces["mag_pos"] = pieces["mag_pos"] + values["magnet.offset"]
        for key in ("magnet.remanence", "magnet.moment"):
            if key in values:
                pieces["mag_mom"] = pieces["mag_mom"] * ratio(key)
        if "field.strength" in values:
            pieces["field"] = pieces["field"] * ratio("field.strength")
        if "gravity.acceleration" in values:
            pieces["gravity"] = values["gravity.acceleration"]
        factors = [ca.SX(1.0) for _ in TERM_FACTORS]
        for key in ("robot.sphere_remanence", "robot.sphere_moment"):
            if key in values:
                factors[0] = ratio(key) ** 2
                factors[1] = ratio(key)
        if "robot.skin_youngs_modulus" in values:
            factors[2] = factors[2] * ratio("robot.skin_youngs_modulus")
        if "robot.skin_thickness" in values:
            d = self.scene.robot.sphere_diameter

            def second_moment(t: Any) -> Any:
                return (d + 2 * t) ** 4 - d**4

            t0 = float(starts["robot.skin_thickness"][0])
            factors[2] = (
                factors[2] * second_moment(values["robot.skin_thickness"]) / (second_moment(t0))
            )
        if "robot.sphere_mass" in values:
            factors[3] = ratio("robot.sphere_mass")
        p = ca.vertcat(*(pieces[k] for k in PARAM_SLICES), *factors)
        return ca.Function("fit_params", [theta, p0], [p, ca.jacobian(p, theta)])

    def step_params(
        self, theta: NDArray[np.float64]
    ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Per step: p_i(θ), shape (22,), and dp_i/dθ, shape (22, size)."""
        theta = np.asarray(theta, dtype=float)
        out = []
        for p0 in self._p0:
            p, dp = self._fn(theta, p0)
            out.append((np.asarray(p).ravel(), np.asarray(dp).reshape(p.shape[0], self.size)))
        return out

    def values(self, theta: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Every parameter's value (held components included) at ``theta``."""
        return self._split(theta, self._full_start)

    def expand(self, theta_values: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Per parameter, the entries of a θ-shaped array (NaN at held components)."""
        return self._split(theta_values, np.full(self._full_start.shape, np.nan))

    def _split(
        self, theta_values: NDArray[np.float64], held: NDArray[np.float64]
    ) -> dict[str, NDArray[np.float64]]:
        """``held`` (every component, as a copy) with ``theta_values`` at the free components,
        cut into one array per parameter."""
        full = np.array(held, dtype=float)
        full[self._free] = theta_values
        out, i = {}, 0
        for prm in self.parameters:
            out[prm.name] = full[i : i + prm.size]
            i += prm.size
        return out
