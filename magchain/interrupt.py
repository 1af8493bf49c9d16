"""Ctrl-C (SIGINT) that stops a command within a second, whatever it is running.

CasADi catches an interrupt raised inside IPOPT and turns it into a return status
(``NonIpopt_Exception_Thrown``), so a plain ``KeyboardInterrupt`` would be lost and the command
would go on. The command line therefore installs :func:`install`: the first SIGINT sets a flag
and raises ``KeyboardInterrupt``; the solver helpers call :func:`check` after every solver call,
which raises it again when the flag is set. A watchdog then makes sure the process is gone
within :data:`GRACE_S`: if the normal unwinding (which removes temporary files and terminates
worker processes) has not finished by then, it runs the registered cleanups itself and exits
with status 130. A second Ctrl-C exits at once, after the same cleanups.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = [
    "EXIT_INTERRUPTED",
    "GRACE_S",
    "check",
    "cleanup",
    "ignore_in_worker",
    "install",
    "interrupted",
    "reset",
]

EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT), as a shell reports it."""

GRACE_S = 0.8
"""Seconds the normal unwinding gets after the first SIGINT before the watchdog exits."""

_flag = threading.Event()
_cleanups: dict[int, Callable[[], None]] = {}
_lock = threading.Lock()
_next = [0]
_watchdog: list[threading.Timer] = []


def interrupted() -> bool:
    """A SIGINT has arrived since :func:`install` (or :func:`reset`)."""
    return _flag.is_set()


def check() -> None:
    """Raise ``KeyboardInterrupt`` when a SIGINT has arrived (call after solver calls that may
    have swallowed it)."""
    if _flag.is_set():
        raise KeyboardInterrupt


def reset() -> None:
    """Forget an earlier SIGINT and stop its watchdog (the command has finished unwinding)."""
    while _watchdog:
        _watchdog.pop().cancel()
    _flag.clear()


@contextlib.contextmanager
def cleanup(fn: Callable[[], None]) -> Iterator[None]:
    """Register ``fn`` to run if the watchdog ends the process while the body runs (e.g.
    remove a temporary file, terminate worker processes)."""
    with _lock:
        key = _next[0]
        _next[0] += 1
        _cleanups[key] = fn
    try:
        yield
    finally:
        with _lock:
            _cleanups.pop(key, None)


def _run_cleanups() -> None:
    with _lock:
        fns = list(_cleanups.values())
        _cleanups.clear()
    for fn in fns:
        with contextlib.suppress(Exception):
            fn()


def _force_exit() -> None:
    _run_cleanups()
    with contextlib.suppress(Exception):
        sys.stderr.write("magchain: interrupted\n")
        sys.stderr.flush()
    os._exit(EXIT_INTERRUPTED)


def _handler(signum: int, frame: Any) -> None:
    if _flag.is_set():  # a second Ctrl-C: stop now
        _force_exit()
    _flag.set()
    watchdog = threading.Timer(GRACE_S, _force_exit)
    watchdog.daemon = True
    _watchdog.append(watchdog)
    watchdog.start()
    raise KeyboardInterrupt


def install() -> Callable[[], None]:
    """Install the SIGINT handler (main thread only; elsewhere nothing happens). Returns a
    function that restores the previous handler."""
    reset()
    if threading.current_thread() is not threading.main_thread():
        return reset
    previous = signal.signal(signal.SIGINT, _handler)

    def restore() -> None:
        reset()
        signal.signal(signal.SIGINT, previous)

    return restore


def ignore_in_worker() -> None:
    """Initializer of worker processes: Ctrl-C at a terminal reaches the whole process group,
    and the parent terminates its workers itself, so a worker ignores SIGINT (no traceback from
    each of them)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
