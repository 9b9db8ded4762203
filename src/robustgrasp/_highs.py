"""Dense float64 LPs by HiGHS through its own Python interface (``highspy``).

The library's float64 re-solves of a preload LP (synthesis' final placement, the margins
search) call HiGHS here rather than through ``scipy.optimize.linprog(method="highs")``: the same
solver, but ``import highspy`` costs ~10 ms where ``import scipy.optimize`` costs 0.3-0.7 s, a
tenth of a fresh process' first design. scipy's HiGHS stays the independent reference of the
tests (and the analysis paths, which need scipy for hulls anyway).

The interface mirrors ``linprog``'s: minimise c.x subject to A_ub x <= b_ub, A_eq x = b_eq and
per-variable bounds; status 0 = optimal, 2 = infeasible, 3 = unbounded, 4 = anything else.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import sys

import numpy as np

__all__ = ["LPResult", "linprog"]

OPTIMAL, INFEASIBLE, UNBOUNDED, FAILED = 0, 2, 3, 4


@dataclasses.dataclass(frozen=True)
class LPResult:
    """``status`` (0 optimal, 2 infeasible, 3 unbounded, 4 failed), ``x`` (n,) and ``fun`` (the
    optimal value; both NaN unless optimal), ``message`` (HiGHS's model status)."""

    status: int
    x: np.ndarray
    fun: float
    message: str


_BANNER_SHOWN = False


def _highs():
    """A fresh ``highspy.Highs`` without its once-per-process banner on the C stdout."""
    global _BANNER_SHOWN
    import highspy

    if _BANNER_SHOWN:
        return highspy.Highs()
    _BANNER_SHOWN = True
    try:
        libc = ctypes.CDLL(None)  # POSIX; elsewhere (or without fd 1) the banner is accepted
        if sys.stdout is not None:
            sys.stdout.flush()
        saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    except (OSError, TypeError, AttributeError, ValueError):
        return highspy.Highs()
    try:
        os.dup2(null, 1)
        h = highspy.Highs()
        libc.fflush(None)  # C stdio may hold the banner in its buffer
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)
    return h


def _rows(A, b, n):
    if A is None:
        return np.zeros((0, n)), np.zeros(0)
    A = np.atleast_2d(np.asarray(A, np.float64))
    b = np.asarray(b, np.float64).reshape(-1)
    if A.shape != (b.shape[0], n):
        raise ValueError(f"A: expected shape ({b.shape[0]}, {n}), got {A.shape}")
    return A, b


def _bounds(bounds, n):
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    if bounds is None:
        return np.zeros(n), hi  # linprog's default: x >= 0
    for j, (a, b) in enumerate(bounds):
        lo[j] = -np.inf if a is None else a
        hi[j] = np.inf if b is None else b
    return lo, hi


def linprog(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, bounds=None, *,
            primal_feasibility_tolerance=None, dual_feasibility_tolerance=None) -> LPResult:
    """Solve one dense LP with HiGHS (its default strategy, presolve on).

    Args:
        c: (n,) costs.
        A_ub, b_ub: (m1, n), (m1,) inequality rows A_ub x <= b_ub, or None.
        A_eq, b_eq: (m2, n), (m2,) equality rows, or None.
        bounds: n pairs (lower, upper), None meaning unbounded; None: x >= 0 (as ``linprog``).
        primal_feasibility_tolerance, dual_feasibility_tolerance: HiGHS's options (absolute).

    Returns:
        An :class:`LPResult`. "Infeasible or unbounded" (presolve's answer on some degenerate
        LPs) is resolved by a second run without presolve.
    """
    import highspy

    c = np.asarray(c, np.float64).reshape(-1)
    n = c.shape[0]
    Au, bu = _rows(A_ub, b_ub, n)
    Ae, be = _rows(A_eq, b_eq, n)
    A = np.concatenate([Au, Ae])
    lo_r = np.concatenate([np.full(bu.shape[0], -np.inf), be])
    hi_r = np.concatenate([bu, be])
    lo, hi = _bounds(bounds, n)

    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = n, A.shape[0]
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = c, lo, hi
    lp.row_lower_, lp.row_upper_ = lo_r, hi_r
    nz = A.T != 0.0  # column-wise
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int32)
    lp.a_matrix_.index_ = np.nonzero(nz)[1].astype(np.int32)
    lp.a_matrix_.value_ = A.T[nz]

    Status = highspy.HighsModelStatus
    for presolve in ("on", "off"):
        h = _highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("presolve", presolve)
        if primal_feasibility_tolerance is not None:
            h.setOptionValue("primal_feasibility_tolerance", float(primal_feasibility_tolerance))
        if dual_feasibility_tolerance is not None:
            h.setOptionValue("dual_feasibility_tolerance", float(dual_feasibility_tolerance))
        h.passModel(lp)
        h.run()
        st = h.getModelStatus()
        if st != Status.kUnboundedOrInfeasible:
            break
    message = h.modelStatusToString(st)
    if st == Status.kOptimal:
        x = np.array(h.getSolution().col_value, np.float64)
        return LPResult(OPTIMAL, x, float(c @ x), message)
    nan = np.full(n, np.nan)
    code = {Status.kInfeasible: INFEASIBLE, Status.kUnbounded: UNBOUNDED}.get(st, FAILED)
    return LPResult(code, nan, float("nan"), message)
