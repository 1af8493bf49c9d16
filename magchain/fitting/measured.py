"""Measured centrelines: the CSV file ``step,x,y,z`` (m), validated line by line.

Each row is one point of the measured centreline of a step (the 0-based index of the scene's
``[[steps]]``), and a step's points are taken in the order of the file, which must be their order
along the robot. A first row ``step,x,y,z`` (those names, any case) is a header; blank lines and
lines starting with ``#`` are skipped. Every problem is an error naming the file and the line: a
row without four fields, a step that is not an index of the scene's steps, a value that is not a
finite number, and a step with fewer than :data:`MIN_POINTS` points.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import SceneError

__all__ = ["HEADER", "MIN_POINTS", "parse_measured", "read_measured", "write_measured"]

HEADER = ("step", "x", "y", "z")
MIN_POINTS = 2
"""Fewest points of a step's centreline (a polyline needs two)."""


def parse_measured(
    lines: Sequence[str], steps: int, source: str = "measured"
) -> tuple[NDArray[np.float64], ...]:
    """The measured centreline of every step from the text ``lines`` of a CSV file.

    Parameters
    ----------
    lines : sequence of str
        The file's lines.
    steps : int
        Number of steps of the scene.
    source : str
        The file's name, for the errors.

    Returns
    -------
    tuple of ndarray, shape (k_i, 3)
        Points of step i's centreline in m, in order.

    Raises
    ------
    SceneError
        Naming ``source`` and the line (key ``line N``) or the step.
    """
    points: list[list[tuple[float, float, float]]] = [[] for _ in range(steps)]
    first = True
    for n, row in enumerate(csv.reader(lines), start=1):
        fields = [f.strip() for f in row]
        if not any(fields) or fields[0].startswith("#"):
            continue
        if first and tuple(f.lower() for f in fields) == HEADER:
            first = False
            continue
        first = False
        key = f"line {n}"
        if len(fields) != 4:
            raise SceneError(source, key, f"must have 4 fields step,x,y,z; found {len(fields)}")
        try:
            step = int(fields[0])
        except ValueError:
            raise SceneError(
                source, key, f"step must be an integer step index; found {fields[0]!r}"
            ) from None
        if not 0 <= step < steps:
            raise SceneError(
                source, key, f"step {step}: the scene has no such step (0 to {steps - 1})"
            )
        xyz = []
        for name, text in zip(HEADER[1:], fields[1:], strict=True):
            try:
                v = float(text)
            except ValueError:
                raise SceneError(source, key, f"{name} must be a number; found {text!r}") from None
            if not math.isfinite(v):
                raise SceneError(source, key, f"{name} must be finite; found {text!r}")
            xyz.append(v)
        points[step].append((xyz[0], xyz[1], xyz[2]))
    for i, pts in enumerate(points):
        if len(pts) < MIN_POINTS:
            raise SceneError(
                source,
                f"step {i}",
                f"{len(pts)} measured point(s); a centreline needs at least {MIN_POINTS}",
            )
    return tuple(np.asarray(p, dtype=float) for p in points)


def read_measured(path: str | Path, steps: int) -> tuple[NDArray[np.float64], ...]:
    """Read the CSV file ``path`` (:func:`parse_measured`); a missing or unreadable file is a
    :class:`SceneError` naming it."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SceneError(str(path), "", "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(str(path), "", f"cannot be read ({err})") from None
    return parse_measured(text.splitlines(), steps, str(path))


def write_measured(centrelines: Sequence[NDArray[np.float64]]) -> str:
    """The CSV text (with header) of one centreline per step, in m."""
    rows = [",".join(HEADER)]
    for i, pts in enumerate(centrelines):
        rows += [f"{i},{x:.9e},{y:.9e},{z:.9e}" for x, y, z in np.asarray(pts, dtype=float)]
    return "\n".join(rows) + "\n"
