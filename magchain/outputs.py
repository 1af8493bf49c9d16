"""Writing results: JSON and figures go to a temporary file first, then replace the target, so a
failed run never leaves a half-written file over a good one."""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = ["check_writable", "json_text", "save_figure", "write_json", "write_text"]


def _temp_in(path: Path, suffix: str, key: str | None = None) -> tuple[int, str]:
    """A temporary file beside ``path`` (its folder created); an unwritable place is bad input
    naming ``key`` (default: the path)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    except OSError as err:
        raise InputError(key or str(path), f"cannot be written ({err.strerror})") from None


def check_writable(path: str | Path | None, key: str, directory: bool = False) -> None:
    """Fail early, before a long computation, when ``path`` (a file, or with ``directory`` a
    folder to write files into) cannot be written: InputError naming the option ``key``."""
    if path is None:
        return
    path = Path(path)
    if directory:
        if path.exists() and not path.is_dir():
            raise InputError(key, f"{str(path)!r} exists and is not a directory")
        path = path / "probe"
    elif path.is_dir():
        raise InputError(key, f"{str(path)!r} is a directory")
    fd, tmp = _temp_in(path, ".tmp", key)
    os.close(fd)
    Path(tmp).unlink(missing_ok=True)


def write_text(path: str | Path | None, text: str) -> None:
    """Write ``text`` atomically to ``path`` (standard output when None)."""
    if path is None:
        sys.stdout.write(text)
        return
    path = Path(path)
    fd, tmp = _temp_in(path, ".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def json_text(obj: Any) -> str:
    """``obj`` as the text of magchain's JSON outputs: indented by 2, no NaN, a final newline."""
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


def write_json(path: str | Path | None, obj: Any) -> None:
    """Write ``obj`` as indented JSON (:func:`json_text`) atomically to ``path`` (standard output
    when None)."""
    write_text(path, json_text(obj))


def save_figure(fig: Any, path: str | Path, dpi: int = 150, close: bool = True) -> None:
    """Save a Matplotlib figure atomically (the format follows the suffix of ``path``).

    With ``close`` (default) the figure is closed afterwards, so repeated calls in one process do
    not pile figures up.
    """
    path = Path(path)
    fd, tmp = _temp_in(path, path.suffix)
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
