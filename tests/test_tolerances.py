"""The tolerances record: one per dtype, read by the engine, reported by every result."""

import math

import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import _numerics as nm

A = np.deg2rad([90, 210, 330])
TRI = np.stack([np.cos(A), np.sin(A)], 1)
W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])


def test_record_values_from_eps():
    for dt in (np.float64, np.float32):
        eps = float(np.finfo(dt).eps)
        t = rg.tolerances(dt)
        assert t.dtype == np.dtype(dt).name
        assert t.singular == (1e3 if dt == np.float64 else 10.0) * eps
        assert t.feasibility == t.equilibrium == t.dual == math.sqrt(eps)
        assert t.lp == pytest.approx(0.1 * t.certificate, rel=1e-15)
        # the accessor functions read the record
        assert nm.singular_tol(dt) == t.singular and nm.feas_tol(dt) == t.feasibility
        assert nm.load_rtol(dt) == t.certificate and nm.lp_rtol(dt) == t.lp
        assert nm.equilibrium_tol(dt) == t.equilibrium
    assert rg.tolerances(np.float64).certificate == 1e-8
    assert rg.tolerances(np.float32).certificate == 1e-3
    # float32 geometry in float64: the singular threshold of float32
    assert rg.tolerances(np.float64, "float32").singular == rg.singular_tol(np.float32)
    assert rg.tolerances(np.float64) is rg.tolerances(np.float64)
    with pytest.raises(dataclasses_error()):
        rg.tolerances(np.float64).lp = 1.0


def dataclasses_error():
    import dataclasses

    return dataclasses.FrozenInstanceError


def test_results_report_the_record():
    c = rg.Contacts.planar(TRI, -TRI, mu=0.5)
    r = rg.min_preload(c, W)
    assert r.tolerances == rg.tolerances(np.float64)
    # the reported force tolerance is the record's lp fraction of the load scale (a number in
    # newtons independent of the preload: scaling W scales it, the geometry does not)
    r2 = rg.min_preload(c, W.scale(10.0))
    np.testing.assert_allclose(float(r2.tol_newton), 10 * float(r.tol_newton), rtol=1e-12)
    cert = rg.certify(c, r.forces, W)
    assert cert.tolerances.certificate == 1e-8 and cert.robust
    assert math.isclose(cert.tol_newton, 1e-8 * cert.load_scale)
    cert2 = rg.certify(c, r.forces, W, rtol=1e-6)
    assert cert2.tolerances.certificate == 1e-6
    h = rg.min_preload(c, W, solver=rg.solvers.HiGHS())
    assert h.tolerances.highs == 1e-10


def test_certificate_tolerance_does_not_grow_with_the_preload():
    """A huge preload at a mu = 0 contact is not certified by scale."""
    c = rg.Contacts.planar(TRI, -TRI, mu=[0.5, 0.5, 0.0])
    f = 1e12 * np.array([0, 1, 0, 1, 0, 1.0])
    cert = rg.certify(c, f, W)
    assert not cert.robust
    assert cert.tol_newton < 1e-6  # newtons, set by the load, not the 1e12 N preload
