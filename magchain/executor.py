"""Where sweeps run: a standard :class:`concurrent.futures.Executor` for independent tasks.

- ``workers=0``: in this process, one task after the other (:class:`SerialExecutor`);
- ``workers=N`` (default: the number of CPUs): N local worker processes;
- ``scheduler="tcp://host:port"``: the workers of a running ``dask.distributed`` cluster, through
  its client's executor (the optional extra ``pip install "magchain[dask]"``).

Local workers are started with the ``spawn`` method and with one BLAS thread each
(``OPENBLAS_NUM_THREADS`` and friends set to 1 unless already set): a sweep's tasks are small
dense problems, and on a busy machine a BLAS thread pool per process only oversubscribes the cores
(we measured 0.05 s instead of 0.7 ms for one null space of a 60 × 132 matrix).

When the body of :func:`make_executor` raises (Ctrl-C included), the queued tasks are cancelled
and the local worker processes terminated at once instead of finishing their tasks; workers
ignore SIGINT themselves (:func:`magchain.interrupt.ignore_in_worker`).
"""

from __future__ import annotations

import concurrent.futures.process
import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

from . import interrupt
from .errors import InputError, MagchainError

__all__ = ["BLAS_THREAD_VARIABLES", "SerialExecutor", "make_executor"]

BLAS_THREAD_VARIABLES = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)
"""Environment variables that set the thread count of the BLAS libraries numpy may use."""


class SerialExecutor(Executor):
    """An executor that runs each task in the calling process when it is submitted."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Run ``fn(*args, **kwargs)`` now; return a finished future with its result."""
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except (KeyboardInterrupt, SystemExit):  # stop the caller, not only this task
            raise
        except BaseException as err:  # delivered through the future, as any executor does
            future.set_exception(err)
        return future


@contextmanager
def _single_blas_thread() -> Iterator[None]:
    """Set every BLAS thread variable that is not set to 1 (for child processes), then restore."""
    saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARIABLES}
    for k, v in saved.items():
        if v is None:
            os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


@contextmanager
def make_executor(workers: int | None = None, scheduler: str | None = None) -> Iterator[Executor]:
    """An executor for a sweep, shut down (and its client closed) on exit.

    Parameters
    ----------
    workers : int or None
        Local worker processes; 0 runs the tasks in this process; None: ``os.cpu_count()``.
        Ignored when ``scheduler`` is given.
    scheduler : str or None
        Address of a ``dask.distributed`` scheduler (e.g. ``"tcp://127.0.0.1:8786"``).

    Raises
    ------
    InputError
        ``workers`` is negative or not an integer, or dask is not installed.
    MagchainError
        The scheduler cannot be reached.
    """
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError:
            raise InputError(
                "--scheduler", 'needs dask.distributed: pip install "magchain[dask]"'
            ) from None
        try:
            client = Client(scheduler, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError) as err:
            raise MagchainError(f"cannot reach the dask scheduler at {scheduler}: {err}") from None
        try:
            with client.get_executor() as executor:
                yield executor
        finally:
            client.close()
        return
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise InputError("--workers", f"must be an integer >= 0; instead received {workers!r}")
    if workers == 0:
        with SerialExecutor() as executor:
            yield executor
        return
    # processes start on the first submissions: keep the variables set while the pool lives
    with _single_blas_thread():
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=interrupt.ignore_in_worker,
        )
        try:
            with interrupt.cleanup(lambda: _terminate(pool, wait=False)):
                yield pool
        except BaseException:
            _terminate(pool)
            raise
        pool.shutdown(wait=True)


def _terminate(pool: ProcessPoolExecutor, wait: bool = True) -> None:
    """Cancel the queued tasks of ``pool`` and end its worker processes now (without
    ``wait``: kill them and return at once, the process is about to exit)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # no public accessor
    if not wait:
        for proc in processes:
            proc.kill()
        return
    manager = getattr(pool, "_executor_manager_thread", None)  # shutdown() forgets it
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=0.5)
        if proc.is_alive():
            proc.kill()
            proc.join(timeout=0.5)
    if manager is not None:  # it exits once it sees them gone
        manager.join(timeout=0.5)
        # the pool is ended: the interpreter's exit hook must not write to the wake-up pipe
        # the manager closes (a race that printed an OSError traceback after Ctrl-C)
        concurrent.futures.process._threads_wakeups.pop(manager, None)
