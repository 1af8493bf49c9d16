"""Writing results: JSON and figures go to a temporary file first, then replace the target, so a
failed run never leaves a half-written file over a good one."""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["save_figure", "write_json", "write_text"]


def write_text(path: str | Path | None, text: str) -> None:
    """Write ``text`` atomically to ``path`` (standard output when None)."""
    if path is None:
        sys.stdout.write(text)
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: str | Path | None, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically to ``path`` (standard output when None)."""
    write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def save_figure(fig: Any, path: str | Path, dpi: int = 150, close: bool = True) -> None:
    """Save a Matplotlib figure atomically (the format follows the suffix of ``path``).

    With ``close`` (default) the figure is closed afterwards, so repeated calls in one process do
    not pile figures up.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        if close:
            import matplotlib.pyplot as plt

            plt.close(fig)
