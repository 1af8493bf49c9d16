"""One place for the options and the return status of every CasADi ``nlpsol`` call.

Every IPOPT solver in magchain is built with :func:`ipopt_options` and read back with
:func:`nlp_status`, so that

- each solve is bounded in iterations (``max_iter``) and in wall time (``max_wall_time``,
  default :data:`MAX_WALL_TIME_S`); a bound reached is a return status
  (``Maximum_Iterations_Exceeded``, ``Maximum_WallTime_Exceeded``) that ends up in the JSON,
  never a hang;
- the solvers say nothing (no IPOPT banner or iterations, no CasADi evaluation warnings such as
  "NaN detected") unless the command runs with ``--verbose`` (environment variable
  ``MAGCHAIN_VERBOSE=1``, read when a solver is built);
- a Ctrl-C that CasADi caught inside IPOPT (it returns ``NonIpopt_Exception_Thrown`` and goes
  on) stops the command: :func:`nlp_status` raises ``KeyboardInterrupt`` again
  (:mod:`magchain.interrupt`).

Other ``nlpsol`` plugins (``sqpmethod``) take :func:`quiet_options` for the same silence.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from .. import interrupt

__all__ = [
    "LIMIT_STATUSES",
    "MAX_WALL_TIME_S",
    "SUCCESS_STATUSES",
    "NlpStatus",
    "ipopt_options",
    "nlp_status",
    "quiet_options",
    "verbose",
]

SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""IPOPT return statuses of a converged solve."""

LIMIT_STATUSES = (
    "Maximum_Iterations_Exceeded",
    "Maximum_WallTime_Exceeded",
    "Maximum_CpuTime_Exceeded",
)
"""IPOPT return statuses of a solve stopped by one of its bounds."""

MAX_WALL_TIME_S = 60.0
"""Default wall-time bound of one IPOPT call in s (a forward solve of the 10-sphere validation
chain takes milliseconds; a 50-sphere cold solve a few seconds)."""

VERBOSE_VARIABLE = "MAGCHAIN_VERBOSE"


def verbose() -> bool:
    """The solvers may print (``--verbose``, environment variable ``MAGCHAIN_VERBOSE=1``)."""
    return os.environ.get(VERBOSE_VARIABLE, "") not in ("", "0")


def quiet_options() -> dict[str, Any]:
    """The ``nlpsol`` options (any plugin) that silence CasADi unless :func:`verbose`."""
    loud = verbose()
    return {"print_time": loud, "show_eval_warnings": loud, "calc_lam_p": False}


def ipopt_options(
    tol: float,
    max_iter: int,
    max_wall_time: float = MAX_WALL_TIME_S,
    acceptable_tol: float = 1e-7,
    **ipopt: Any,
) -> dict[str, Any]:
    """The ``nlpsol("...", "ipopt", ...)`` options dictionary.

    Parameters
    ----------
    tol, acceptable_tol : float
        IPOPT's convergence tolerances (scaled problem).
    max_iter : int
        Iteration bound.
    max_wall_time : float
        Wall-time bound in s.
    **ipopt
        Further IPOPT options without the ``ipopt.`` prefix (e.g. ``mu_strategy="adaptive"``).
    """
    loud = verbose()
    opts: dict[str, Any] = {
        **quiet_options(),
        "ipopt.print_level": 5 if loud else 0,
        "ipopt.sb": "yes",
        "ipopt.tol": tol,
        "ipopt.acceptable_tol": acceptable_tol,
        "ipopt.max_iter": int(max_iter),
        "ipopt.max_wall_time": float(max_wall_time),
    }
    opts.update({f"ipopt.{k}": v for k, v in ipopt.items()})
    return opts


@dataclass(frozen=True)
class NlpStatus:
    """How one ``nlpsol`` call ended.

    Attributes
    ----------
    status : str
        The solver's return status (e.g. ``"Solve_Succeeded"``).
    success : bool
        It converged (a status of :data:`SUCCESS_STATUSES`, or the plugin's own success flag).
    iterations : int
        Iterations used (-1 when the plugin does not say).
    """

    status: str
    success: bool
    iterations: int

    @property
    def limited(self) -> bool:
        """The solve stopped at one of its bounds (iterations, wall or CPU time)."""
        return self.status in LIMIT_STATUSES


def nlp_status(solver: Any) -> NlpStatus:
    """The :class:`NlpStatus` of ``solver``'s last call; raises ``KeyboardInterrupt`` when a
    Ctrl-C arrived during it (CasADi swallows it inside IPOPT)."""
    interrupt.check()
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    success = status in SUCCESS_STATUSES or bool(stats.get("success", False))
    return NlpStatus(status, success, int(stats.get("iter_count", -1)))
