"""robustgrasp._highs (HiGHS through highspy) against scipy's linprog on the same LPs."""

import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linprog as scipy_linprog

from robustgrasp._highs import linprog


def _random_lp(rng, n, m_ub, m_eq, bounded=True):
    A_ub = rng.normal(size=(m_ub, n))
    x0 = rng.normal(size=n)
    b_ub = A_ub @ x0 + rng.uniform(0.1, 1.0, m_ub)  # x0 strictly feasible
    A_eq = rng.normal(size=(m_eq, n)) if m_eq else None
    b_eq = A_eq @ x0 if m_eq else None
    bounds = [(-5.0, 5.0) if bounded else (None, None)] * n
    return rng.normal(size=n), A_ub, b_ub, A_eq, b_eq, bounds


@pytest.mark.parametrize("seed", range(12))
def test_optimal_values_match_scipy(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    c, A_ub, b_ub, A_eq, b_eq, bounds = _random_lp(rng, n, int(rng.integers(1, 12)),
                                                   int(rng.integers(0, n)))
    ref = scipy_linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                        method="highs")
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds)
    assert ref.status == 0 and res.status == 0
    assert res.fun == pytest.approx(ref.fun, rel=1e-9, abs=1e-9)
    assert np.all(A_ub @ res.x <= b_ub + 1e-7)
    if A_eq is not None:
        np.testing.assert_allclose(A_eq @ res.x, b_eq, atol=1e-7)
    assert res.fun == pytest.approx(float(c @ res.x))


def test_default_bounds_are_nonnegative_as_in_linprog():
    # min x0 + x1 with no rows: 0 at the origin under x >= 0 (unbounded without bounds)
    res = linprog([1.0, 1.0])
    assert res.status == 0 and res.fun == 0.0
    assert linprog([1.0, 1.0], bounds=[(None, None)] * 2).status == 3


def test_infeasible_and_unbounded_statuses():
    # x <= -1 and -x <= -1 (x >= 1): infeasible, whatever the presolve reports
    res = linprog([1.0], A_ub=[[1.0], [-1.0]], b_ub=[-1.0, -1.0], bounds=[(None, None)])
    ref = scipy_linprog([1.0], A_ub=[[1.0], [-1.0]], b_ub=[-1.0, -1.0],
                        bounds=[(None, None)], method="highs")
    assert res.status == ref.status == 2
    assert np.all(np.isnan(res.x)) and np.isnan(res.fun)
    # min -x subject to x >= 0 only: unbounded
    res = linprog([-1.0], A_ub=[[-1.0]], b_ub=[0.0], bounds=[(None, None)])
    assert res.status == 3


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="A: expected shape"):
        linprog([1.0, 2.0], A_ub=[[1.0, 2.0, 3.0]], b_ub=[1.0])


def test_no_banner_on_stdout():
    # HiGHS prints a banner from C++ at its first construction in a process: a fresh one
    code = ("from robustgrasp._highs import linprog; "
            "print(linprog([1.0], A_ub=[[-1.0]], b_ub=[0.0]).status)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=dict(os.environ, JAX_PLATFORMS="cpu"))
    assert out.stdout == "0\n"
    assert "HiGHS" not in out.stderr
