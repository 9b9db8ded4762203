"""The one LP builder: its jnp form (the engine's) and numpy form (HiGHS's) build the same LP."""

import math

import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp._problem import PreloadProblem, highs_lp, lp_data

A = np.deg2rad([90, 200, 330, 45])
P4 = np.stack([np.cos(A), 0.7 * np.sin(A)], 1)


@pytest.mark.parametrize("kappa", [math.inf, 10.0])
@pytest.mark.parametrize("mu", [0.6, [0.6, 0.0, 0.9, 0.4]])
def test_jnp_and_numpy_forms_agree(kappa, mu):
    c = rg.Contacts.planar(P4, -P4 + 0.1, mu=mu)
    W = rg.WrenchSet.box([-1, -0.5, -0.1], [1, 0.5, 0.1])
    normal_rows = bool(np.any(np.asarray(c.mu) <= 0))
    d = lp_data(c, W, kappa, cone="pyramid", facets=8, include_unloaded=True,
                normal_rows=normal_rows)
    h = highs_lp(c, W, PreloadProblem(stiffness_ratio=kappa), normal_rows)
    np.testing.assert_allclose(np.asarray(d.C), h["C"], atol=1e-15)
    # the offsets: the engine's bound maps vs the float64 numpy enumeration
    np.testing.assert_allclose(np.asarray(d.c), h["off"], rtol=1e-9, atol=1e-12)
    # the null basis spans ker G-bar
    G = np.asarray(d.Gbar)
    E = np.asarray(d.E)
    assert E.shape == (c.n_coords, c.n_coords - 3)
    np.testing.assert_allclose(G @ E, 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(E) == E.shape[1]
    assert float(d.atol) == pytest.approx(rg.tolerances().lp * h["load"], rel=1e-9)


def test_solvers_solve_the_same_problem():
    c = rg.Contacts.planar(P4, -P4 + 0.1, mu=0.6)
    W = rg.WrenchSet.box([-1, -0.5, -0.1], [1, 0.5, 0.1])
    vals = [float(rg.min_preload(c, W, solver=s).value)
            for s in (rg.solvers.Vertex(), rg.solvers.InteriorPoint(), rg.solvers.HiGHS(),
                      rg.solvers.Auto())]
    np.testing.assert_allclose(vals, vals[2], rtol=1e-7)
