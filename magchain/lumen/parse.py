"""The ``[lumen]`` scene table and branch centrelines from CSV files, to a :class:`Lumen`.

```toml
[lumen]
cross_section = "rectangle"      # or "circle"
width = 5e-3                     # rectangle, m (in the plane perpendicular to normal)
height = 5e-3                    # rectangle, m (along normal)
normal = [0.0, 0.0, 1.0]         # rectangle; default +z
# diameter = 5e-3                # circle, m (where a branch gives no radii)
entrance = "main"                # default: the first branch

[[lumen.branches]]
name = "main"
points = [[-0.05, 0.0, 0.0], [0.0, 0.0, 0.0], [0.03, 0.0, 0.0]]
[[lumen.branches]]
name = "vessel"
csv = "vessel.csv"               # instead of points (and radii): columns x, y, z[, r] in m
```

A CSV file has a header row naming its columns ``x``, ``y``, ``z`` and optionally ``r`` (any
order, no other names); every other row is one point. A relative path is relative to the scene
file. Errors name the key (``lumen.branches[1].points[2][0]``) or the file and line.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..tables import check_keys
from .geometry import Branch, Lumen

__all__ = ["LUMEN_KEYS", "parse_lumen", "read_branch_csv"]

LUMEN_KEYS = {"cross_section", "width", "height", "normal", "diameter", "entrance", "branches"}
BRANCH_KEYS = {"name", "points", "radii", "csv"}
CSV_COLUMNS = ("x", "y", "z", "r")


def read_branch_csv(path: str | Path, name: str) -> Branch:
    """A branch named ``name`` from a CSV file of x, y, z[, r] (m) with a header row.

    Raises InputError naming the file (and the line) when it cannot be read, its header is not
    made of the names x, y, z (and r), or a row is not that many finite numbers.
    """
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise InputError(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(str(path), f"cannot be read ({err})") from None
    rows = [(n, r) for n, r in enumerate(rows, start=1) if any(c.strip() for c in r)]
    if not rows:
        raise InputError(str(path), "is empty (it needs a header x,y,z[,r] and points)")
    line, head = rows[0]
    names = [c.strip().lower() for c in head]
    if sorted(names) not in (sorted(CSV_COLUMNS[:3]), sorted(CSV_COLUMNS)):
        raise InputError(
            f"{path}:{line}",
            f"the header must name the columns x, y, z and optionally r; instead {head!r}",
        )
    col = {c: names.index(c) for c in names}
    pts, radii = [], []
    for line, row in rows[1:]:
        if len(row) != len(names):
            raise InputError(
                f"{path}:{line}",
                f"must have {len(names)} values ({', '.join(names)}); instead {row!r}",
            )
        try:
            vals = {c: float(row[i]) for c, i in col.items()}
        except ValueError:
            raise InputError(f"{path}:{line}", f"must be numbers; instead {row!r}") from None
        bad = [c for c, v in vals.items() if not np.isfinite(v)]
        if bad:
            raise InputError(f"{path}:{line}", f"{bad[0]} must be finite; instead {row!r}")
        if "r" in vals and vals["r"] <= 0.0:
            raise InputError(f"{path}:{line}", f"r must be > 0; instead {row!r}")
        pts.append([vals["x"], vals["y"], vals["z"]])
        if "r" in vals:
            radii.append(vals["r"])
    try:
        return Branch(name, pts, radii if "r" in col else None)
    except InputError as err:
        msg = err.message if not err.key else f"{err.key}: {err.message}"
        raise InputError(str(path), msg) from None


def _branch(t: Any, base_dir: Path | None) -> Branch:
    if not isinstance(t, Mapping):
        raise InputError("", f"must be a table; instead received {t!r}")
    check_keys(t, BRANCH_KEYS, "", ("name",))
    if "csv" in t:
        for k in ("points", "radii"):
            if k in t:
                raise InputError(k, "give csv or points (and radii), not both")
        if not isinstance(t["csv"], str):
            raise InputError("csv", f"must be a file name; instead received {t['csv']!r}")
        path = Path(t["csv"])
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not isinstance(t["name"], str):
            raise InputError("name", f"must be a string; instead received {t['name']!r}")
        try:
            return read_branch_csv(path, t["name"])
        except InputError as err:
            raise InputError("csv", str(err)) from None
    if "points" not in t:
        raise InputError("points", "missing (or give csv)")
    return Branch(t["name"], t["points"], t.get("radii"))


def parse_lumen(table: Mapping[str, Any], base_dir: Path | None = None) -> Lumen:
    """A :class:`Lumen` from a parsed ``[lumen]`` table; errors name the key within it
    (``branches[1].points``); ``base_dir``: where relative CSV paths start."""
    if not isinstance(table, Mapping):
        raise InputError("", f"must be a table; instead received {table!r}")
    check_keys(table, LUMEN_KEYS, "")
    if "branches" not in table:
        raise InputError("branches", "missing (at least one [[lumen.branches]])")
    raw = table["branches"]
    if not isinstance(raw, list):
        raise InputError("branches", "must be an array of tables ([[lumen.branches]])")
    branches = []
    for i, t in enumerate(raw):
        try:
            branches.append(_branch(t, base_dir))
        except InputError as err:
            raise err.within(f"branches[{i}]") from None
    kw = {k: table[k] for k in ("width", "height", "diameter", "entrance") if k in table}
    if "normal" in table:
        kw["normal"] = table["normal"]
    return Lumen(tuple(branches), cross_section=table.get("cross_section", "rectangle"), **kw)
