"""The exact field of an axially magnetized cylinder magnet, and how far the point dipole is off.

The field is the closed form of Derby and Olbert (Am. J. Phys. 78, 229, 2010) in Bulirsch's
complete elliptic integrals (:func:`magchain.physics.elliptic.cel`), evaluated in the magnet's
cylindrical frame and rotated back, vectorized over observers: the same formula as magpylib's
``magpylib.core.magnet_cylinder_axial_Bfield`` (the kernel of ``magpylib.magnet.Cylinder`` with
its polarization J = Br along the axis), against which the tests check it. magchain evaluates
it itself (all four integrals in one vectorized pass) because a solve on the exact field samples
it several times per step: on the validation chain's 70 observers of a gradient it takes less
time than magpylib's kernel, and needs no import of magpylib (``bench/field.md``, from
``scripts/bench_field.py``). ``$MAGCHAIN_FIELD=magpylib`` (or
``backend="magpylib"``) evaluates magpylib's kernel instead. The gradient is a central
difference of the closed form (step :data:`GRADIENT_STEP` radii; the truncation and round-off
errors are both below 1e-9 of the gradient a few radii away).

The paper (Sec. II, after Petruska 2013) models the magnet as a point dipole "with an error less
than 2 % when every sphere is farther than D from its centre". :func:`dipole_error` measures that
error. For a flat magnet it is much larger than 2 % at one diameter: for the validation magnet
(D = 76.2 mm, L = 38.1 mm, L/D = 0.5) the largest relative error over directions is 30 % at 1 D,
12 % at 1.5 D, 6.6 % at 2 D and 2.8 % at 3 D; even the best aspect ratio (L/D = √3/2, no octupole)
has 11 % at 1 D and 2.4 % at 1.5 D. :data:`NEAR_FACTOR` and :data:`DIPOLE_ERROR_LIMIT` are the
thresholds at which magchain warns that a solve used the dipole model where it is off.
"""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from .dipole import KM, cylinder_moment, cylinder_remanence, dipole_field
from .elliptic import CEL_TOL, cel
from .native import native_field

__all__ = [
    "DIPOLE_ERROR_LIMIT",
    "FIELD_BACKENDS",
    "FIELD_ENV",
    "GRADIENT_STEP",
    "NEAR_FACTOR",
    "cylinder_field",
    "cylinder_field_and_gradient",
    "cylinder_remanence",
    "dipole_error",
    "dipole_field_and_gradient",
    "field_backend",
    "unit_axial_field",
    "unit_axial_field_numpy",
]

GRADIENT_STEP = 1e-5
"""Central-difference step of :func:`cylinder_field_and_gradient`, in magnet radii."""
NEAR_FACTOR = 1.0
"""A sphere closer than this many magnet diameters to the magnet centre triggers a warning."""
DIPOLE_ERROR_LIMIT = 0.02
"""Relative error of the dipole model (paper: 2 %) above which a solve warns."""
FIELD_ENV = "MAGCHAIN_FIELD"
"""The environment variable naming the default backend of :func:`cylinder_field`."""
FIELD_BACKENDS = ("magchain", "magpylib")
"""Who evaluates the closed form: magchain's own (:func:`unit_axial_field`) or magpylib's."""


def field_backend(backend: str | None = None) -> str:
    """``backend``, or ``$MAGCHAIN_FIELD`` when None (default ``"magchain"``).

    Raises
    ------
    InputError
        A name not in :data:`FIELD_BACKENDS` (key ``MAGCHAIN_FIELD``).
    """
    if backend is None:
        backend = os.environ.get(FIELD_ENV, "").strip().lower() or FIELD_BACKENDS[0]
    if backend not in FIELD_BACKENDS:
        raise InputError(
            FIELD_ENV, f"must be one of {', '.join(FIELD_BACKENDS)}; instead received {backend!r}"
        )
    return backend


def unit_axial_field(
    z0: NDArray[np.float64], r: NDArray[np.float64], z: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Radial and axial flux density (B_r, B_z) of a cylinder of unit radius and unit axial
    polarization (1 T), centred at the origin, at observers (r, z) in radii (arrays of one
    size); ``z0`` is the half length in radii (Derby and Olbert 2010, module doc; NaN on the
    edge circles r = 1, z = ±z0, where the field diverges). Compiled where magchain compiles
    (:mod:`magchain.physics.native`, the same values to the last bit), else
    :func:`unit_axial_field_numpy`."""
    native = native_field()
    if native is not None:
        return native.unit_axial(z0, r, z, CEL_TOL)
    return unit_axial_field_numpy(z0, r, z)


def unit_axial_field_numpy(
    z0: NDArray[np.float64], r: NDArray[np.float64], z: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`unit_axial_field` in NumPy."""
    zp, zm = z + z0, z - z0
    dp, dm = 1.0 + r, 1.0 - r
    sq_p = np.sqrt(zp * zp + dp * dp)
    sq_m = np.sqrt(zm * zm + dp * dp)
    k_p = np.sqrt((zp * zp + dm * dm) / (zp * zp + dp * dp))
    k_m = np.sqrt((zm * zm + dm * dm) / (zm * zm + dp * dp))
    gamma = dm / dp
    one = np.ones_like(gamma)
    # the four integrals in one pass: radial (p = 1, s = −1) and axial (p = γ², s = γ)
    ints = cel(
        np.concatenate([k_p, k_m, k_p, k_m]),
        np.concatenate([one, one, gamma * gamma, gamma * gamma]),
        1.0,
        np.concatenate([-one, -one, gamma, gamma]),
    ).reshape(4, -1)
    b_r = (ints[0] / sq_p - ints[1] / sq_m) / np.pi
    b_z = (zp * ints[2] / sq_p - zm * ints[3] / sq_m) / (np.pi * dp)
    return b_r, b_z


def cylinder_field(
    points: ArrayLike,
    diameter: float,
    length: float,
    remanence: float,
    position: ArrayLike,
    direction: ArrayLike,
    backend: str | None = None,
) -> NDArray[np.float64]:
    """Flux density of a uniformly, axially magnetized cylinder.

    Parameters
    ----------
    points : array-like, shape (k, 3)
        Observer positions in m (inside the magnet the field is the interior B).
    diameter, length : float
        Cylinder size in m.
    remanence : float
        Br in T (magpylib's polarization J along the axis).
    position : array-like, shape (3,)
        Centre of the cylinder in m.
    direction : array-like, shape (3,)
        Unit vector along the axis, the sense of the magnetization.
    backend : str or None
        ``"magchain"`` or ``"magpylib"`` (:func:`field_backend`; None: ``$MAGCHAIN_FIELD``).

    Returns
    -------
    ndarray, shape (k, 3)
        B in T.
    """
    if field_backend(backend) == "magpylib":
        # imported here: magpylib takes a tenth of a second or more to import
        from magpylib.core import magnet_cylinder_axial_Bfield as kernel
    else:
        kernel = None
    q = np.atleast_2d(np.asarray(points, dtype=float)) - np.asarray(position, dtype=float)
    a = np.asarray(direction, dtype=float)
    a = a / np.linalg.norm(a)
    radius = 0.5 * diameter
    z = q @ a
    native = None if kernel is not None else native_field()
    if native is not None:  # the rest compiled, NumPy's operations (module native)
        return native.cylinder_field(q, z, a, radius, 0.5 * length / radius, remanence, CEL_TOL)
    radial = q - z[:, None] * a
    r = np.linalg.norm(radial, axis=1)
    z0 = np.full(z.shape, 0.5 * length / radius)
    if kernel is None:  # not compiled (asked above): NumPy
        b_r, b_z = unit_axial_field_numpy(z0, r / radius, z / radius)
    else:
        b_r, _, b_z = kernel(z0, r / radius, z / radius)
    safe = np.where(r > 0.0, r, 1.0)
    rhat = np.where(r[:, None] > 0.0, radial / safe[:, None], 0.0)
    return remanence * (b_r[:, None] * rhat + b_z[:, None] * a)


def cylinder_field_and_gradient(
    points: ArrayLike,
    diameter: float,
    length: float,
    remanence: float,
    position: ArrayLike,
    direction: ArrayLike,
    backend: str | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`cylinder_field` and its gradient G[k, a, b] = ∂B_a/∂x_b (T/m), shape (k, 3, 3).

    The gradient is the central difference of the closed form with a step of
    :data:`GRADIENT_STEP` magnet radii; observers must not sit on the magnet's surface.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    h = GRADIENT_STEP * 0.5 * diameter
    # the observers, then each shifted by +h and -h along x, y and z: one array, one call
    steps = _SIGNS[:, None] * h * np.eye(3).repeat(2, 0)
    shifted = np.concatenate([pts[None, :, :], pts[None, :, :] + steps[:, None, :]])
    b = cylinder_field(
        shifted.reshape(-1, 3), diameter, length, remanence, position, direction, backend
    )
    b = b.reshape(7, pts.shape[0], 3)
    grad = np.ascontiguousarray(np.moveaxis((b[1::2] - b[2::2]) / (2.0 * h), 0, -1))
    return b[0], grad


_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
"""The central difference's shifts along x, y and z in turn: +h, −h."""


def dipole_field_and_gradient(
    points: ArrayLike, position: ArrayLike, moment: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Point-dipole field (T) and its analytic gradient (T/m, shape (k, 3, 3)) at ``points``.

    ∂B_a/∂x_b = (μ0/4π)·3/r⁵·(m_a r_b + m_b r_a + (m·r) δ_ab − 5 (m·r) r_a r_b / r²).
    """
    r = np.atleast_2d(np.asarray(points, dtype=float)) - np.asarray(position, dtype=float)
    m = np.asarray(moment, dtype=float)
    mr = r @ m
    native = native_field()
    if native is not None:  # the rest compiled, NumPy's operations (module native)
        return native.dipole_field_and_gradient(r, m, mr, KM)
    b = dipole_field(r, m)
    r2 = np.sum(r * r, axis=1)
    c = 3.0 * KM / r2**2.5
    grad = c[:, None, None] * (
        m[None, :, None] * r[:, None, :]
        + r[:, :, None] * m[None, None, :]
        + mr[:, None, None] * np.eye(3)[None]
        - 5.0 * (mr / r2)[:, None, None] * r[:, :, None] * r[:, None, :]
    )
    return b, grad


def dipole_error(
    points: ArrayLike,
    diameter: float,
    length: float,
    remanence: float,
    position: ArrayLike,
    direction: ArrayLike,
) -> NDArray[np.float64]:
    """Relative error |B_dipole − B_exact|/|B_exact| of the point-dipole model at ``points``.

    The dipole has the cylinder's moment Br·(πD²L/4)/μ0 at its centre. Returns shape (k,).
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    exact = cylinder_field(pts, diameter, length, remanence, position, direction)
    a = np.asarray(direction, dtype=float)
    moment = cylinder_moment(diameter, length, remanence) * a / np.linalg.norm(a)
    approx = dipole_field(pts - np.asarray(position, dtype=float), moment)
    return np.linalg.norm(approx - exact, axis=1) / np.linalg.norm(exact, axis=1)
