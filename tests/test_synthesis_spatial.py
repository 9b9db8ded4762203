"""Spatial synthesis scoring on the batch-last kernel, against independent references here.

References: the preload LP of each placement is rebuilt by plain numpy (every stiffness corner or
6-column support of G-bar times every vertex of W, the inscribed 8-facet pyramid) and solved by
scipy HiGHS; gradients are compared with central differences of those HiGHS values.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import _synthesis as S
from test_soa_spatial import W6, highs_preload


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def _objective(shape, k, kappa, solver="spatial"):
    problem = rg.GraspProblem(shape, k, W6, mu=0.5, stiffness_ratio=kappa)
    return S._search_objective(problem, solver)


def _reference(obj, data, z):
    """HiGHS preload (max objective) of the placement each latent row maps to."""
    _, _, c = S._final_jit(jnp.asarray(z), data, obj)
    p, F = np.asarray(c.points, float), np.asarray(c.frames, float)
    kappa = float(data.kappa) if obj.cfg.finite else math.inf  # a finite kappa is data
    return highs_preload(p, F, np.full(len(p), 0.5), W6, kappa, "max")[0]


@pytest.mark.parametrize("shape,k,kappa", [(rg.shapes.Sphere(0.04), 3, 10.0),
                                           (rg.shapes.Sphere(0.04), 3, math.inf),
                                           pytest.param(rg.shapes.Box([0.04, 0.03, 0.02]), 4,
                                                        10.0, marks=pytest.mark.slow)])
def test_scores_match_highs(shape, k, kappa):
    obj, data = _objective(shape, k, kappa)
    assert obj.wkind == "box"  # the fast kernel with the closed-form box support
    z = obj.sample(jax.random.PRNGKey(1), 24, data)
    v, ok = (np.asarray(x) for x in jax.jit(obj.score)(z, data))
    n_ok = 0
    for b in range(len(v)):
        ref = _reference(obj, data, z[b])
        if math.isinf(ref):
            assert not ok[b] and math.isinf(v[b]), (b, v[b])
        elif ok[b]:
            n_ok += 1
            assert abs(v[b] - ref) <= 1e-7 * max(1.0, ref), (b, v[b], ref)
        else:  # the kernel may decline a grasp (not converged, singular): never a wrong number
            assert math.isinf(v[b])
    assert n_ok >= 3


def test_finite_kappa_is_data_in_spatial_scoring():
    """The spatial kernel's scores at a second finite kappa reuse the compiled scorer (same
    static objective, kappa traced) and match the HiGHS reference at each kappa."""
    shape = rg.shapes.Sphere(0.04)
    (oa, da), (ob, db) = (_objective(shape, 3, kappa) for kappa in (5.0, 40.0))
    assert oa == ob and oa.wkind == "box"
    z = oa.sample(jax.random.PRNGKey(4), 12, da)
    sizes, n_ok = [], 0
    for data in (da, db):
        v, ok = (np.asarray(x) for x in S._search._score_jit(z, data, oa))
        sizes.append(S._search._score_jit._cache_size())
        for b in range(len(v)):
            ref = _reference(oa, data, z[b])
            if math.isinf(ref):
                assert not ok[b] and math.isinf(v[b]), (b, v[b])
            elif ok[b]:
                n_ok += 1
                assert abs(v[b] - ref) <= 1e-7 * max(1.0, ref), (b, v[b], ref)
            else:
                assert math.isinf(v[b])
    assert n_ok >= 4
    assert sizes[1] == sizes[0]


@pytest.mark.parametrize("kappa", [math.inf, 10.0])
def test_gradient_matches_highs_differences(kappa):
    """jax.grad of the kernel's score against central differences of the HiGHS value, sphere
    k = 3. Envelope theorem twice: the value is read at the optimal basis, and at finite kappa
    each robust offset c_l = max over the 2^D stiffness corners is differentiated at its arg-max
    corner only; both must agree with differences of the reference LP at a generic point."""
    obj, data = _objective(rg.shapes.Sphere(0.04), 3, kappa)
    z = np.asarray(obj.sample(jax.random.PRNGKey(2), 64, data))
    # ranked by the HiGHS reference (ranking by the kernel would compile a 64-row scoring program
    # besides the one-row gradient program below)
    v = np.array([_reference(obj, data, zi) for zi in z])
    order = np.argsort(v)
    z0 = z[order[len(order) // 8]][None]  # a good, feasible placement (not the extreme one)
    assert np.isfinite(v[order[len(order) // 8]])

    def total(zz):
        vals, okk = obj.score(zz, data)
        return jnp.sum(jnp.where(okk, vals, 0.0))

    val, g = jax.jit(jax.value_and_grad(total))(jnp.asarray(z0))
    g = np.asarray(g)[0]
    assert np.all(np.isfinite(g)) and np.any(g != 0)
    h = 1e-7
    scale = abs(_reference(obj, data, z0[0]))
    assert abs(float(val) - scale) <= 1e-6 * scale  # the kernel's score is the HiGHS value
    for idx in np.ndindex(g.shape):
        e = np.zeros_like(z0)
        e[(0,) + idx] = h
        fd = (_reference(obj, data, (z0 + e)[0]) - _reference(obj, data, (z0 - e)[0])) / (2 * h)
        assert abs(g[idx] - fd) <= 1e-3 * (abs(fd) + scale), (idx, g[idx], fd)


def test_solver_names_choose_the_path():
    obj, _ = _objective(rg.shapes.Sphere(0.04), 3, 10.0)
    assert obj.wkind == "box"
    old, _ = _objective(rg.shapes.Sphere(0.04), 3, 10.0, solver="vertex")
    assert old.wkind is None
    for name in (None, "auto"):  # the automatic path of spatial point contacts in float64
        default, _ = _objective(rg.shapes.Sphere(0.04), 3, 10.0, solver=name)
        assert default.wkind == "box"
    bare = rg.GraspProblem(rg.shapes.Sphere(0.04), 7, W6, mu=0.5, model="frictionless")
    assert S._search_objective(bare, None)[0].wkind is None  # the engine's path
    with pytest.raises(ValueError, match="solver"):
        S._search_objective(bare, "spatial")
    with jax.enable_x64(False):
        assert _objective(rg.shapes.Sphere(0.04), 3, 10.0, solver=None)[0].wkind is None
        with pytest.raises(ValueError, match="solver"):
            _objective(rg.shapes.Sphere(0.04), 3, 10.0, solver="spatial")


def test_synthesize_certifies_with_the_kernel():
    """A small design end to end: scored by the kernel, certified in float64 (HiGHS re-solve
    and the certificate), and its value agrees with the reference LP at its placement."""
    W = W6
    d = rg.synthesize(rg.shapes.Sphere(0.04), 3, W, mu=0.5, stiffness_ratio=10.0,
                      solver="spatial", search=rg.Hybrid(rg.CEM(n_samples=128, n_iters=2),
                                       rg.Adam(steps=3, n_starts=4, chunk=3)))
    assert d.certified
    c = d.contacts
    ref = highs_preload(np.asarray(c.points, float), np.asarray(c.frames, float),
                        np.full(3, 0.5), W, 10.0, "max")[0]
    assert abs(d.value - ref) <= 1e-6 * ref


def _rotated_box():
    """W6 turned about the force and torque z axes: a polytope that is not an axis-aligned box
    (the re-solve then enumerates its 64 vertices instead of using the box support function)."""
    a = 0.3
    R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                  [0.0, 0.0, 1.0]])
    V = np.asarray(W6.vertices, float)
    return rg.WrenchSet.from_vertices(np.concatenate([V[:, :3] @ R.T, V[:, 3:] @ R.T], axis=1))


@pytest.mark.parametrize("shape,k,kappa,objective,W", [
    (rg.shapes.Sphere(0.04), 3, math.inf, "max", "box"),
    (rg.shapes.Sphere(0.04), 3, 10.0, "sum", "box"),
    (rg.shapes.Box([0.04, 0.03, 0.02]), 4, 10.0, "max", "box"),
    (rg.shapes.Sphere(0.04), 3, 10.0, "max", "rotated")])
def test_final_resolve_matches_the_reference_lp(shape, k, kappa, objective, W):
    """The float64 re-solve synthesis certifies (``_solvers.highs_preload``: closed-form box
    offsets for an axis-aligned box W, vertex enumeration otherwise) against the LP rebuilt
    here from enumerated bound maps and every vertex of W, for spatial placements."""
    from robustgrasp._solvers import highs_preload as engine_highs
    from robustgrasp._wrenches import box_of

    Wx = W6 if W == "box" else _rotated_box()
    assert (box_of(Wx) is not None) == (W == "box")  # which LP builder the re-solve takes
    obj, data = _objective(shape, k, kappa)
    z = obj.sample(jax.random.PRNGKey(3), 6, data)
    n_ok = 0
    for b in range(z.shape[0]):
        _, _, c = S._final_jit(z[b], data, obj)
        f0, val = engine_highs(c, Wx, stiffness_ratio=kappa, objective=objective)
        ref = highs_preload(np.asarray(c.points, float), np.asarray(c.frames, float),
                            np.full(k, 0.5), Wx, kappa, objective)[0]
        if math.isinf(ref):
            assert f0 is None
        else:
            n_ok += 1
            assert abs(val - ref) <= 1e-7 * max(1.0, ref), (b, val, ref)
            cert = rg.certify(c, f0, Wx, stiffness_ratio=kappa)
            assert cert.robust, cert.message
    assert n_ok >= 1


def test_certify_chunked_slacks_are_the_one_pass_numbers(monkeypatch):
    """The certificate's cone slacks in row chunks (a finite kappa has 511 x 64 bound points for
    k = 3) are the numbers of one pass over every row: same verdict, worst point and slacks."""
    from robustgrasp import _certify

    obj, data = _objective(rg.shapes.Sphere(0.04), 3, 10.0)
    z = obj.sample(jax.random.PRNGKey(5), 8, data)
    n_ok = 0
    for b in range(z.shape[0]):
        _, _, c = S._final_jit(z[b], data, obj)
        res = rg.min_preload(c, W6, stiffness_ratio=10.0, objective="max")
        if not bool(res.feasible):
            continue
        n_ok += 1
        f0 = np.asarray(res.forces, float)
        for scale in (1.0, 0.9):  # robust, and a rejected preload with a witness
            monkeypatch.setattr(_certify, "_ROWS", 1000)
            a = rg.certify(c, scale * f0, W6, stiffness_ratio=10.0)
            monkeypatch.setattr(_certify, "_ROWS", 10**9)
            ref = rg.certify(c, scale * f0, W6, stiffness_ratio=10.0)
            assert (a.robust, a.worst_contact, a.worst_vertex, a.worst_support) == (
                ref.robust, ref.worst_contact, ref.worst_vertex, ref.worst_support)
            assert a.slack_newton == ref.slack_newton and a.margin == ref.margin
            assert a.safety_factor == ref.safety_factor
    assert n_ok >= 1
