"""Writing results: checked before any work, written atomically, all or nothing.

- :func:`check_output` (and :func:`check_outputs` for a command's every output option) runs
  before a command computes anything: the folder must exist, the path must not be a folder, nor
  an input of the command, nor another output; a figure's suffix must be a format Matplotlib
  writes (``.png``, ``.pdf``, ``.svg``, ...), an animation's one of :data:`ANIMATION_FORMATS`.
- JSON, text and figures go to a temporary file beside the target first, then replace it
  (:func:`os.replace`), so a failed or interrupted run never leaves a half-written file over a
  good one. A new file gets the permissions a plain ``open(path, "w")`` would give it (0666
  less the umask); a replaced file keeps its mode.
- :class:`Outputs` collects a command's outputs and replaces the targets only when every one of
  them has been written: a figure that fails leaves the old JSON in place too.
"""

from __future__ import annotations

import json
import os
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = [
    "ANIMATION_FORMATS",
    "Outputs",
    "check_output",
    "check_outputs",
    "check_writable",
    "figure_formats",
    "json_text",
    "save_figure",
    "write_animation",
    "write_json",
    "write_text",
]

ANIMATION_FORMATS = {".gif": "pillow"}
"""Animation suffix -> the Matplotlib writer that makes it."""


def figure_formats() -> list[str]:
    """The file suffixes (without the dot) Matplotlib's ``savefig`` writes."""
    from matplotlib.backend_bases import FigureCanvasBase

    return sorted(FigureCanvasBase.get_supported_filetypes())


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _probe_folder(folder: Path, key: str) -> None:
    """Fail when no file can be created in ``folder``."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".magchain-probe.", suffix=".tmp")
    except OSError as err:
        raise InputError(key, f"cannot write into {str(folder)!r} ({err.strerror})") from None
    os.close(fd)
    Path(tmp).unlink(missing_ok=True)


def check_output(
    path: str | Path | None, key: str, kind: str = "json", inputs: Iterable[str | Path] = ()
) -> None:
    """Fail early, before any work, when ``path`` cannot take an output of ``kind``.

    Parameters
    ----------
    path : str, Path or None
        The output file (None: standard output, nothing to check).
    key : str
        The option that named it (e.g. ``"--plot"``), named in the error.
    kind : str
        ``"json"`` or ``"text"`` (any suffix), ``"figure"`` (a Matplotlib format),
        ``"animation"`` (:data:`ANIMATION_FORMATS`).
    inputs : iterable of paths
        The command's input files, which the output must not overwrite.

    Raises
    ------
    InputError
        Naming ``key``: the folder does not exist or cannot be written, the path is a folder or
        an input, or the format is unknown.
    """
    if path is None:
        return
    path = Path(path)
    if str(path) == "" or path.name in ("", ".", ".."):
        raise InputError(key, f"must name a file; instead received {str(path)!r}")
    if path.is_dir():
        raise InputError(key, f"{str(path)!r} is a directory")
    for inp in inputs:
        if _same_file(path, Path(inp)):
            raise InputError(key, f"{str(path)!r} is an input of this command; not replacing it")
    suffix = path.suffix.lower()
    if kind == "figure":
        known = figure_formats()
        if suffix[1:] not in known:
            raise InputError(
                key,
                f"{str(path)!r}: unknown figure format {suffix or '(no suffix)'!r} (use one of "
                f"{', '.join('.' + k for k in known)})",
            )
    elif kind == "animation":
        if suffix not in ANIMATION_FORMATS:
            raise InputError(
                key,
                f"{str(path)!r}: unknown animation format {suffix or '(no suffix)'!r} (use one "
                f"of {', '.join(ANIMATION_FORMATS)})",
            )
        from matplotlib import animation

        writer = ANIMATION_FORMATS[suffix]
        if not animation.writers.is_available(writer):
            raise InputError(key, f"writing {suffix} needs the {writer!r} Matplotlib writer")
    elif kind not in ("json", "text"):
        raise ValueError(f"unknown output kind {kind!r}")
    folder = path.parent
    if not folder.exists():
        raise InputError(key, f"the folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise InputError(key, f"{str(folder)!r} is not a folder")
    _probe_folder(folder, key)


def check_outputs(
    outputs: Iterable[tuple[str, str | Path | None, str]], inputs: Iterable[str | Path] = ()
) -> None:
    """:func:`check_output` for every ``(key, path, kind)``, and no two outputs the same file."""
    inputs = list(inputs)
    seen: list[tuple[str, Path]] = []
    for key, path, kind in outputs:
        check_output(path, key, kind, inputs)
        if path is None:
            continue
        for other_key, other in seen:
            if _same_file(Path(path), other):
                raise InputError(key, f"{str(path)!r} is also the {other_key} file")
        seen.append((key, Path(path)))


def check_writable(path: str | Path | None, key: str, directory: bool = False) -> None:
    """Fail early when ``path`` cannot be written: a file (its folder must exist), or with
    ``directory`` a folder to write files into (created, with its parents, when missing)."""
    if path is None:
        return
    path = Path(path)
    if not directory:
        check_output(path, key, "text")
        return
    if path.exists() and not path.is_dir():
        raise InputError(key, f"{str(path)!r} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(key, f"cannot create {str(path)!r} ({err.strerror})") from None
    _probe_folder(path, key)


# -- atomic writes -----------------------------------------------------------------------------
def _new_file_mode(path: Path) -> int:
    """The mode ``open(path, "w")`` would leave: the existing file's, else 0666 less the umask."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        mask = os.umask(0o022)
        os.umask(mask)
        return 0o666 & ~mask


def _temp_beside(path: Path, suffix: str) -> str:
    """A temporary file beside ``path`` (its folder created); an unwritable place is bad input
    naming the path."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    except OSError as err:
        raise InputError(str(path), f"cannot be written ({err.strerror})") from None
    os.close(fd)
    return tmp


@contextmanager
def _staged(path: Path, suffix: str) -> Iterator[str]:
    """A temporary file to write; removed unless the body succeeds, then given its final mode."""
    tmp = _temp_beside(path, suffix)
    try:
        yield tmp
        os.chmod(tmp, _new_file_mode(path))
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class Outputs:
    """A command's outputs, staged to temporary files and put in place together.

    Use as a context manager: inside, :meth:`text`, :meth:`json` and :meth:`figure` write to
    temporary files (standard output is held back too); on a normal exit every target is
    replaced, on an exception (Ctrl-C included) every temporary file is removed and no target
    is touched.
    """

    def __init__(self) -> None:
        self._staged: list[tuple[str, Path]] = []
        self._stdout: list[str] = []

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()

    def text(self, path: str | Path | None, text: str) -> None:
        """Stage ``text`` for ``path`` (standard output when None)."""
        if path is None:
            self._stdout.append(text)
            return
        path = Path(path)
        with _staged(path, ".tmp") as tmp, open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
        self._staged.append((tmp, path))

    def json(self, path: str | Path | None, obj: Any) -> None:
        """Stage ``obj`` as indented JSON for ``path`` (standard output when None)."""
        self.text(path, json_text(obj))

    def figure(self, fig: Any, path: str | Path, dpi: int = 150, close: bool = True) -> None:
        """Stage a Matplotlib figure for ``path`` (format from its suffix); closed afterwards
        with ``close``."""
        path = Path(path)
        try:
            with _staged(path, path.suffix) as tmp:
                fig.savefig(tmp, dpi=dpi, format=path.suffix[1:].lower() or None)
            self._staged.append((tmp, path))
        finally:
            if close:
                import matplotlib.pyplot as plt

                plt.close(fig)

    def animation(self, path: str | Path, write: Any) -> None:
        """Stage a file that ``write(tmp)`` writes at a temporary path (e.g. a GIF) for
        ``path``."""
        path = Path(path)
        with _staged(path, path.suffix) as tmp:
            write(tmp)
        self._staged.append((tmp, path))

    def commit(self) -> None:
        """Put every staged file in place, then write what was held for standard output."""
        try:
            while self._staged:
                tmp, path = self._staged[0]
                os.replace(tmp, path)
                self._staged.pop(0)
        finally:
            self.discard()
        for text in self._stdout:
            sys.stdout.write(text)
        sys.stdout.flush()
        self._stdout.clear()

    def discard(self) -> None:
        """Remove every staged file; no target is touched."""
        for tmp, _ in self._staged:
            Path(tmp).unlink(missing_ok=True)
        self._staged.clear()


def json_text(obj: Any) -> str:
    """``obj`` as the text of magchain's JSON outputs: indented by 2, no NaN, a final newline."""
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


def write_text(path: str | Path | None, text: str) -> None:
    """Write ``text`` atomically to ``path`` (standard output when None)."""
    with Outputs() as out:
        out.text(path, text)


def write_json(path: str | Path | None, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically to ``path`` (standard output when None)."""
    with Outputs() as out:
        out.json(path, obj)


def save_figure(fig: Any, path: str | Path, dpi: int = 150, close: bool = True) -> None:
    """Save a Matplotlib figure atomically (the format follows the suffix of ``path``).

    With ``close`` (default) the figure is closed afterwards, so repeated calls in one process do
    not pile figures up.
    """
    with Outputs() as out:
        out.figure(fig, path, dpi, close)


def write_animation(path: str | Path, write: Any) -> None:
    """Call ``write(tmp)`` to write a file (e.g. a GIF) at a temporary path beside ``path``,
    then move it over ``path``: a failed run never leaves half a file."""
    with Outputs() as out:
        out.animation(path, write)
