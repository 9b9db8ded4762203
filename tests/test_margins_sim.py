"""Margins in physics (MuJoCo, ``robustgrasp.sim.verify``): placement tolerance and load capacity.

The bound is first order in the displacements (MuJoCo's steady forces differ from it by a few %),
so designs checked "at" a margin carry a small physical reserve (load factor 1.2 in the placement
test; the friction factor in the load test), as an engineer would build them. Failures are shown
with the float64 certificate's witness (a wrench and stiffnesses whose quasi-rigid forces leave a
cone), replayed in MuJoCo. With CI=true fewer offsets and stiffness draws are simulated.
"""

import os

import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import shapes

pytest.importorskip("mujoco")
from robustgrasp import sim  # noqa: E402

CI = os.environ.get("CI", "").lower() == "true"
KAPPA = 10.0
E = shapes.Ellipse(0.05, 0.025)
W = rg.WrenchSet.box([-0.5, -0.5, -0.01], [0.5, 0.5, 0.01])
KW = dict(mu=0.5, search=rg.CEM(n_samples=256, n_iters=4), seed=0, stiffness_ratio=KAPPA)


def moved(design, offset, delta):
    """The design's grasp with contacts moved by delta * offset (arc length) and its preload
    projected onto the moved grasp's equilibria."""
    p = np.asarray(design.params, float) + np.asarray(offset) * delta / float(E.perimeter)
    c = E.contacts(p, 0.5)
    G = np.asarray(rg.grasp_matrix(c), float)
    f0 = np.asarray(design.preload, float)
    return c, f0 - np.linalg.pinv(G) @ (G @ f0)


def witness_fails(c, f0, W_):
    cert = rg.certify(c, f0, W_, stiffness_ratio=KAPPA)
    assert not cert.robust and cert.witness_sigma is not None
    ws = np.asarray(cert.witness_sigma, float)
    rep = sim.verify((c, f0, E), W_, sigmas=[ws / ws.min() * 1e5], wrench_points=[cert.witness_w],
                     stiffness_ratio=KAPPA)
    return not rep.held[0, 0]


@pytest.mark.slow
def test_placement_tolerance_holds_in_physics():
    delta = 3e-3
    plain = rg.synthesize(E, 3, W, margins=dict(load_factor=1.2), **KW)
    tol = rg.synthesize(E, 3, W, margins=dict(load_factor=1.2, placement_tolerance=delta,
                                             check_samples=64), **KW)
    assert tol.certified and tol.margins.placement_holds
    rng = np.random.default_rng(7)
    for _ in range(2 if CI else 5):
        c, f0 = moved(tol, rng.uniform(-1, 1, 3), delta)
        rep = sim.verify((c, f0, E), W, n_stiffness=1 if CI else 3, n_worst=2, n_interior=0,
                         stiffness_ratio=KAPPA)
        assert rep.all_held, rep.summary()
    # the design made without a placement tolerance fails at some offset within delta
    worst = min(((o, rg.margins(*moved(plain, o, delta), W, stiffness_ratio=KAPPA).load_capacity)
                 for o in rg._margins.unit_offsets(3, 2, 9)), key=lambda t: t[1])
    assert worst[1] < 1
    assert witness_fails(*moved(plain, worst[0], delta), W)


@pytest.mark.slow
def test_load_capacity_holds_at_lambda_fails_above():
    d = rg.synthesize(E, 3, W, margins=dict(load_factor=1.5, friction_factor=1.2), **KW)
    lam = d.margins.load_capacity
    assert d.certified and lam >= 1.5
    c, f0 = d.contacts, np.asarray(d.preload, float)
    rep = sim.verify((c, f0, E), W.scale(1.5), n_stiffness=1 if CI else 3, n_worst=2,
                     n_interior=0 if CI else 2, stiffness_ratio=KAPPA)
    assert rep.all_held, rep.summary()
    assert witness_fails(c, f0, W.scale(1.3 * lam))
