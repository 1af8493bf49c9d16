"""Tip targets for planning: the ``--target X Y Z`` option and ``--targets FILE.csv`` files.

A targets file holds one target ``x,y,z`` (m, world frame) per line. Blank lines and lines whose
first non-blank character is ``#`` are skipped. The first remaining line may be a header, and it
is recognized by its names only: ``x,y,z`` (any case, each optionally followed by a unit such as
``x_m``, ``x (m)`` or ``x [m]``). Every other line must hold three finite coordinates within the
coordinate range of :data:`magchain.validate.RANGES`; anything else is an :class:`InputError`
naming the file and the line number (counted from 1, comments and blank lines included).
"""

from __future__ import annotations

import csv
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .validate import RANGES, in_range

__all__ = ["parse_target", "read_targets"]

_HEADER = re.compile(r"^([xyz])\s*(?:_m|\(m\)|\[m\])?$", re.IGNORECASE)


def _is_header(cells: Sequence[str]) -> bool:
    names = [_HEADER.match(c) for c in cells]
    return all(names) and [m.group(1).lower() for m in names] == ["x", "y", "z"]  # type: ignore[union-attr]


def _coordinates(key: str, cells: Sequence[str]) -> list[float]:
    """Three coordinates in m from the strings ``cells``; InputError naming ``key``."""
    if len(cells) != 3:
        raise InputError(
            key, f"must have 3 columns x,y,z in m; instead received {len(cells)}: {list(cells)!r}"
        )
    out = []
    for axis, c in zip("xyz", cells, strict=True):
        try:
            v = float(c)
        except ValueError:
            raise InputError(
                key, f"{axis} must be a number in m; instead received {c.strip()!r}"
            ) from None
        try:
            out.append(in_range(axis, v, "coordinate"))
        except InputError as err:
            raise InputError(key, f"{axis} {err.message}") from None
    return out


def parse_target(values: Sequence[str], key: str = "--target") -> NDArray[np.float64]:
    """A target X Y Z in m from command-line strings; InputError naming ``key``.

    Returns
    -------
    ndarray, shape (3,)
    """
    if len(values) != 3:
        raise InputError(key, f"needs 3 numbers X Y Z in m; instead received {len(values)}")
    return np.asarray(_coordinates(key, values), dtype=float)


def read_targets(path: str | Path) -> NDArray[np.float64]:
    """Targets from a CSV file (module doc); raises InputError naming the file and the line.

    Returns
    -------
    ndarray, shape (k, 3)
        Targets in m (k >= 1).
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError(str(path), "no such file") from None
    except IsADirectoryError:
        raise InputError(str(path), "is a directory, not a CSV file") from None
    except UnicodeDecodeError as err:
        raise InputError(
            str(path), f"not UTF-8 text (byte {err.object[err.start]:#04x} at offset {err.start})"
        ) from None
    except OSError as err:
        raise InputError(str(path), f"cannot be read ({err.strerror})") from None
    out: list[list[float]] = []
    first = True
    limit = RANGES["steps"].high
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            cells = [c.strip() for c in next(csv.reader([line]))]
        except csv.Error as err:
            raise InputError(f"{path}: line {number}", f"not CSV ({err})") from None
        if first and _is_header(cells):
            first = False
            continue
        first = False
        out.append(_coordinates(f"{path}: line {number}", cells))
        if len(out) > limit:
            raise InputError(str(path), f"holds more than {limit:g} targets")
    if not out:
        raise InputError(str(path), "holds no targets")
    return np.asarray(out, dtype=float)
