"""Grasp synthesis: the objective against independent LPs and finite differences, designs against
random search, known optima, constraints, infeasible problems and jit-cache reuse."""

import dataclasses
import itertools
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

import reference  # tests/reference.py: float64 numpy + HiGHS, no library internals
import robustgrasp as rg
from robustgrasp import _batched as Bt
from robustgrasp import _synthesis as S
from robustgrasp import shapes
from robustgrasp._numerics import soa_jit

CI = os.environ.get("CI", "").lower() == "true"
ELLIPSE = shapes.Ellipse(0.05, 0.025)
TRIANGLE = shapes.Polygon(np.array([[-0.03, -0.02], [0.03, -0.02], [0.0, 0.032]]), rounding=0.002)
W_BOX = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])


def highs_max_preload(contacts, W, kappa=math.inf):
    """Reference: min max_i f_i^n s.t. G f = 0, mu f^n -+ f^t >= max_b (+-b^t - mu b^n), HiGHS,
    over the bound points b of the independent float64 reference (``tests/reference.py``)."""
    prob = reference.Problem(reference.Grasp.from_contacts(contacts),
                             reference.Wrenches.from_wrenchset(W), kappa=kappa)
    assert not prob.maps.ambiguous.any(), "a near-singular support: the reference is ambiguous"
    G, pts = prob.G, prob.points()
    k, D = contacts.k, G.shape[1]
    mu = np.asarray(contacts.mu, float)
    rows, rhs = [], []
    for i in range(k):
        for sgn in (1.0, -1.0):
            row = np.zeros(D + 1)
            row[2 * i + 1], row[2 * i] = mu[i], -sgn
            rows.append(row)
            rhs.append(max(0.0, np.max(sgn * pts[:, 2 * i] - mu[i] * pts[:, 2 * i + 1])))
        row = np.zeros(D + 1)
        row[2 * i + 1], row[D] = -1.0, 1.0  # t >= f_i^n
        rows.append(row)
        rhs.append(0.0)
    obj = np.zeros(D + 1)
    obj[D] = 1.0
    res = linprog(obj, A_ub=-np.array(rows), b_ub=-np.array(rhs),
                  A_eq=np.concatenate([G, np.zeros((3, 1))], 1), b_eq=np.zeros(3),
                  bounds=[(None, None)] * (D + 1), method="highs")
    return res.fun if res.status == 0 else math.inf


def test_required_preload_matches_highs(rng):
    P = rng.uniform(size=(40, 3))
    vals = jax.jit(jax.vmap(lambda u: rg.required_preload(u, ELLIPSE, W_BOX, 0.5)))(P)
    ref = np.array([highs_max_preload(ELLIPSE.contacts(jnp.asarray(u), 0.5), W_BOX) for u in P])
    fin = np.isfinite(ref)
    assert fin.sum() >= 5 and (~fin).sum() >= 5  # both cases exercised
    np.testing.assert_array_equal(np.isfinite(np.asarray(vals)), fin)
    np.testing.assert_allclose(np.asarray(vals)[fin], ref[fin], rtol=1e-8)


def test_grasp_preload_matches_engine_sum_and_kappa(rng):
    P = rng.uniform(size=(3, 3))
    for obj, kappa in (("sum", math.inf), ("max", 10.0)):
        gp = jax.jit(lambda u, obj=obj, kappa=kappa: rg.grasp_preload(
            u, ELLIPSE, W_BOX, 0.7, kappa, objective=obj))
        for u in P:
            c = ELLIPSE.contacts(jnp.asarray(u), 0.7)
            ref = rg.min_preload(c, W_BOX, stiffness_ratio=kappa, objective=obj)
            mine = gp(jnp.asarray(u))
            assert bool(ref.feasible) == bool(mine.feasible)
            if bool(ref.feasible):
                np.testing.assert_allclose(float(mine.value), float(ref.value), rtol=1e-8)
                assert float(rg.robust_margin(c, mine.forces, W_BOX, kappa)) >= -1e-9


def test_gradient_matches_finite_differences():
    def raw(u):
        return rg.required_preload(u, ELLIPSE, W_BOX, 0.5, infeasible_value=1e6)

    f = jax.jit(raw)
    vg = jax.jit(jax.value_and_grad(raw))
    u0 = jnp.array([0.1, 0.45, 0.75])
    v, g = vg(u0)
    assert float(v) < 1e6 and float(v) == pytest.approx(float(f(u0)), rel=1e-12)
    eps = 1e-6
    fd = [(float(f(u0.at[i].add(eps))) - float(f(u0.at[i].add(-eps)))) / (2 * eps)
          for i in range(3)]
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-5, atol=1e-6)
    # infeasible point: the documented finite penalty with a zero (not NaN) gradient
    vb, gb = vg(jnp.array([0.1, 0.12, 0.14]))
    assert float(vb) == 1e6 and np.all(np.asarray(gb) == 0.0)


def _random_feasible_best(shape, k, W, mu, n, seed=1):
    key = jax.random.PRNGKey(seed)
    if shape.dim == 2:
        U = jax.random.uniform(key, (n, k))
    else:
        U = shape.random_params(key, n * k).reshape(n, k, 2)
    f = jax.jit(jax.vmap(lambda u: rg.required_preload(u, shape, W, mu, facets=4)))
    v = np.concatenate([np.asarray(f(U[i:i + 2048])) for i in range(0, n, 2048)])
    return np.min(v), np.mean(np.isfinite(v))


@pytest.mark.parametrize("shape", [ELLIPSE, TRIANGLE], ids=["ellipse", "triangle"])
def test_design_certified_and_beats_random_search(shape):
    d = rg.synthesize(shape, 3, W_BOX, mu=0.5, seed=0)
    assert d.status == "certified" and d.certificate.robust
    best, frac = _random_feasible_best(shape, 3, W_BOX, 0.5, 2000)
    assert frac > 0
    # the design's preload (HiGHS re-solve) matches the JAX objective at its parameters
    assert float(d.value) == pytest.approx(float(rg.required_preload(
        jnp.asarray(d.params), shape, W_BOX, 0.5)), rel=1e-7)
    assert float(d.value) <= best * (1 + 1e-9), (float(d.value), best)
    print(f"{type(shape).__name__}: design {float(d.value):.5g} N vs best of 2000 random "
          f"{best:.5g} N ({100 * (1 - float(d.value) / best):.2f} % better)")


def test_gradient_and_sampling_agree():
    a = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, search=rg.CEM(), seed=0)
    b = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, search="gradient", seed=0)
    assert a.certified and b.certified
    assert float(a.value) == pytest.approx(float(b.value), rel=0.01)


def test_disc_pure_torque_equal_spacing():
    disc = shapes.Ellipse(0.04, 0.04)
    W = rg.WrenchSet.box([0.0, 0.0, -0.01], [0.0, 0.0, 0.01])
    # kappa = 10, not inf: equally spaced disc contacts have concurrent normals (singular
    # supports), where the kappa = inf bound is discontinuous and the optimum is an isolated
    # point no search can approach; a finite stiffness ratio makes the objective continuous.
    d = rg.synthesize(disc, 3, W, mu=0.5, stiffness_ratio=10.0, seed=0)
    assert d.certified
    s = np.sort(np.asarray(d.params))
    gaps = np.diff(np.concatenate([s, s[:1] + 1.0]))
    np.testing.assert_allclose(gaps, 1 / 3, atol=2e-3)
    # equally spaced contacts at any rotation give the same (optimal) value
    for rot in (0.0, 0.123):
        eq = float(rg.required_preload(jnp.array([rot, rot + 1 / 3, rot + 2 / 3]), disc, W, 0.5,
                                       stiffness_ratio=10.0))
        assert float(d.value) == pytest.approx(eq, rel=1e-4)


def test_constraints_respected():
    # spacing 0.04 m = 0.165 in s: admissible s in [0, 0.085] and [0.415, 0.6] (at 0.06 m the
    # admissible set is 0.1 % of the region, and finding it is luck of the seed)
    cons = rg.Constraints(min_spacing=0.04, regions=[(0.0, 0.6)], fixed={0: 0.25})
    d = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, seed=0, constraints=cons)
    assert d.certified
    s = np.asarray(d.params)
    assert s[0] == pytest.approx(0.25, abs=1e-12)
    assert np.all((s[1:] >= 0.0) & (s[1:] <= 0.6 + 1e-12))
    per = float(ELLIPSE.perimeter)
    for i in range(3):
        for j in range(i + 1, 3):
            dd = abs(s[i] - s[j])
            assert min(dd, 1 - dd) * per >= 0.04 * (1 - 1e-6)
    # the unconstrained optimum is better or equal
    free = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, seed=0)
    assert float(free.value) <= float(d.value) * (1 + 1e-9)


def test_infeasible_problems_have_infeasible_status():
    d = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.0, seed=0, search=rg.CEM(n_iters=2))
    assert d.status == "infeasible" and d.contacts is None and d.certificate is None
    assert not np.isfinite(float(d.value))
    d2 = rg.synthesize(ELLIPSE, 2, W_BOX, mu=0.5, model="frictionless", seed=0)
    assert d2.status == "infeasible" and "null space" in d2.message


def test_no_retracing_on_second_call():
    quick = rg.Hybrid(rg.CEM(n_iters=3), rg.Adam(steps=25, n_starts=16))
    rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, seed=0, search=quick)
    before = S._cache_size()
    # same shape type and table size (a traced leaf), other W, mu and seed: no new compile
    other = shapes.Ellipse(0.05, 0.025)
    assert other._table.shape == ELLIPSE._table.shape
    rg.synthesize(rg.GraspProblem(other, 3, 2.0 * W_BOX, mu=0.6), seed=1, search=quick)
    assert S._cache_size() == before


def test_grasp_preload_finite_kappa_is_data(rng):
    """A second finite stiffness ratio reuses grasp_preload's compiled program; both match the
    independent HiGHS reference at their kappa."""
    P = rng.uniform(size=(4, 3))
    sizes = []
    for kappa in (6.0, 30.0):
        for u in P:
            mine = rg.grasp_preload(u, ELLIPSE, W_BOX, 0.5, kappa)
            want = highs_max_preload(ELLIPSE.contacts(jnp.asarray(u), 0.5), W_BOX, kappa)
            assert bool(mine.feasible) == math.isfinite(want)
            if math.isfinite(want):
                assert float(mine.value) == pytest.approx(want, rel=1e-8)
            v = rg.required_preload(u, ELLIPSE, W_BOX, 0.5, kappa)
            assert float(v) == pytest.approx(want, rel=1e-8) if math.isfinite(want) else \
                math.isinf(float(v))
        sizes.append(S._grasp_preload_jit._cache_size())
    assert sizes[1] == sizes[0]


def test_stiffness_ratio_validated_before_it_becomes_data():
    u = [0.0, 1 / 3, 2 / 3]
    for bad in (float("nan"), 0.5):
        with pytest.raises(ValueError, match="stiffness_ratio"):
            rg.grasp_preload(u, ELLIPSE, W_BOX, 0.5, bad)
        with pytest.raises(ValueError, match="stiffness_ratio"):
            rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, stiffness_ratio=bad, search="cem")
    with pytest.raises(ValueError, match="stiffness_ratio"):
        jax.jit(lambda kap: rg.required_preload(u, ELLIPSE, W_BOX, 0.5, kap))(10.0)


def test_synthesis_finite_kappa_is_data():
    """Synthesis at a second finite kappa compiles nothing: the search objective (the static
    key of the CEM / Adam / scoring programs) is the same object for every finite kappa, the
    value is traced data; scores and designs match the HiGHS reference at their kappa."""
    problems = [rg.GraspProblem(ELLIPSE, 3, W_BOX, mu=0.5, stiffness_ratio=kappa)
                for kappa in (4.0, 50.0)]
    (oa, da), (ob, db) = (S._search_objective(p, None) for p in problems)
    assert oa == ob and hash(oa) == hash(ob)
    assert oa != S._search_objective(problems[0].replace(stiffness_ratio=math.inf), None)[0]
    z = jnp.asarray(np.random.default_rng(3).uniform(size=(16, 3)))
    quick = rg.Hybrid(rg.CEM(n_samples=128, n_iters=2), rg.Adam(steps=6, n_starts=4, chunk=3))
    sizes = []
    for prob, obj, data in zip(problems, (oa, ob), (da, db)):
        kappa = prob.stiffness_ratio
        vals, ok = S._search._score_jit(z, data, obj)
        refs = []
        for zi in z:
            c = S._final_jit(zi, data, obj)[2]
            refs.append(highs_max_preload(c, W_BOX, kappa))
        refs = np.array(refs)
        fin = np.isfinite(refs)
        assert fin.sum() >= 3
        np.testing.assert_array_equal(np.asarray(ok), fin)
        np.testing.assert_allclose(np.asarray(vals)[fin], refs[fin], rtol=1e-8)
        d = rg.synthesize(prob, search=quick, seed=0)
        assert d.certified
        assert d.value == pytest.approx(highs_max_preload(d.contacts, W_BOX, kappa), rel=1e-7)
        sizes.append((S._cache_size(), S._final_jit._cache_size()))
    assert sizes[1] == sizes[0]


@pytest.mark.slow
def test_spatial_sphere_design_certified():
    sph = shapes.Sphere(0.04)
    W = rg.WrenchSet.box([-1, -1, -1, -0.01, -0.01, -0.01], [1, 1, 1, 0.01, 0.01, 0.01])
    d = rg.synthesize(sph, 3, W, mu=0.8, seed=0, facets=4,
                      search=rg.Hybrid(rg.CEM(512, 4), rg.Adam(steps=20, n_starts=4)))
    assert d.certified, d.message
    best, _ = _random_feasible_best(sph, 3, W, 0.8, 512)
    assert float(d.value) <= best * (1 + 1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match="^search: "):
        rg.synthesize(ELLIPSE, 3, W_BOX, search="magic")
    with pytest.raises(TypeError, match="method"):
        rg.synthesize(ELLIPSE, 3, W_BOX, method="hybrid")
    with pytest.raises(ValueError, match="wrenches"):
        rg.synthesize(ELLIPSE, 3, rg.WrenchSet.box([0] * 6, [1] * 6))
    with pytest.raises(ValueError, match="params"):
        rg.required_preload(jnp.zeros((3, 2)), ELLIPSE, W_BOX, 0.5)


SLOW_SHAPES = {
    "ellipse": ELLIPSE,
    "triangle": TRIANGLE,
    "superellipse": lambda: shapes.Superellipse(0.04, 0.03, 4.0),
    "fourier_star": lambda: shapes.FourierStar(np.array([0.04, 0.0, 0.0, 0.006, 0.0])),
    "square": lambda: shapes.Polygon(np.array([[-.03, -.03], [.03, -.03], [.03, .03], [-.03, .03]]),
                                     rounding=0.003),
    "sphere": lambda: shapes.Sphere(0.04),
    "box": lambda: shapes.Box(np.array([0.04, 0.03, 0.02]), rounding=0.004),
    "ellipsoid": lambda: shapes.Ellipsoid(np.array([0.05, 0.04, 0.03])),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SLOW_SHAPES))
def test_slow_designs_beat_10k_random(name):
    shape = SLOW_SHAPES[name]
    shape = shape() if callable(shape) else shape
    n = 2000 if CI else 10_000
    if shape.dim == 2:
        W, mu = W_BOX, 0.5
    else:
        W = rg.WrenchSet.box([-1, -1, -1, -0.01, -0.01, -0.01], [1, 1, 1, 0.01, 0.01, 0.01])
        mu = 0.8
    d = rg.synthesize(shape, 3, W, mu=mu, seed=0, facets=4)
    assert d.certified, d.message
    best, frac = _random_feasible_best(shape, 3, W, mu, n)
    assert float(d.value) <= best * (1 + 1e-9)
    print(f"{name}: design {float(d.value):.5g} N, best of {n} random {best:.5g} N "
          f"(feasible {100 * frac:.1f} %), {100 * (1 - float(d.value) / best):.2f} % better")


def test_max_objective_k4_matches_highs(rng):
    # k = 4 planar: m = 5 null-space coordinates, candidate systems with up to 4 equal normal
    # preloads (j = 2..4 active epigraph rows eliminated) -- against HiGHS on the epigraph LP
    P = rng.uniform(size=(24, 4))
    vals = jax.jit(jax.vmap(lambda u: rg.required_preload(u, ELLIPSE, W_BOX, 0.3)))(P)
    ref = np.array([highs_max_preload(ELLIPSE.contacts(jnp.asarray(u), 0.3), W_BOX) for u in P])
    fin = np.isfinite(ref)
    assert fin.sum() >= 5
    np.testing.assert_array_equal(np.isfinite(np.asarray(vals)), fin)
    np.testing.assert_allclose(np.asarray(vals)[fin], ref[fin], rtol=1e-8)


def test_candidate_count_formula():
    # the analytic count (used to choose vertex enumeration or the IPM before enumerating)
    # against the enumerated systems
    for shape, k, obj, model in ((ELLIPSE, 3, "max", "point"), (ELLIPSE, 5, "max", "point"),
                                 (ELLIPSE, 4, "sum", "point"),
                                 (ELLIPSE, 5, "max", "frictionless"),
                                 (shapes.Sphere(0.03), 3, "max", "point")):
        cfg = S._make_config(shape, k, model, math.inf, obj, "pyramid", 4, True, 0.5)
        assert Bt._n_lp_bases(cfg) == len(Bt._lp_bases(cfg))
    cfg = S._make_config(ELLIPSE, 3, "point", math.inf, "max", "pyramid", 8, True, 0.5)
    assert Bt._lp_bases(cfg).shape == (71, 3)  # 20 + 3 * 15 + 6, documented in the docstring


def test_soa_kernels_compile_without_ynnpack_fusions(monkeypatch):
    # the synthesis kernels are compiled with YNNPACK's fusions off (3-4x faster batch-last
    # reductions); the option must really reach XLA, and a jaxlib that refuses it falls back
    from robustgrasp import _numerics

    opts = _numerics.soa_compiler_options()
    if jax.default_backend() != "cpu" or opts is None:
        pytest.skip("option not supported by this jaxlib / backend")
    cfg = S._make_config(ELLIPSE, 3, "point", math.inf, "max", "pyramid", 8, True, 0.5)
    mu = jnp.full(3, 0.5)

    def kernel(p):
        return S._evaluate(lambda q: S._make_contacts(ELLIPSE, q, None, mu, "point"), p, W_BOX,
                           cfg)[0]

    P = jnp.asarray(np.random.default_rng(0).uniform(size=(512, 3)))
    ours = soa_jit(kernel).lower(P).compile().as_text()
    default = jax.jit(kernel).lower(P).compile().as_text()
    assert "__ynn_fusion" in default  # the default does fuse (else this test checks nothing)
    assert "__ynn_fusion" not in ours
    a, b = np.asarray(soa_jit(kernel)(P)), np.asarray(jax.jit(kernel)(P))
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
    np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-12)

    # the fast-compile variant (LLVM level 1, synthesis' final placement): the same options plus
    # the level, and the same values as the default compilation
    fast = _numerics.soa_compiler_options(fast_compile=True)
    assert fast == dict(opts, xla_backend_optimization_level=1)
    c = np.asarray(soa_jit(kernel, fast_compile=True)(P))
    np.testing.assert_array_equal(np.isfinite(c), np.isfinite(b))
    np.testing.assert_allclose(c[np.isfinite(c)], b[np.isfinite(b)], rtol=1e-12)

    # the loop emitters (the vertex-enumeration kernels): the same options plus the emitter
    # choice, the same values
    loop = _numerics.soa_compiler_options(loop_emitters=True)
    assert loop == dict(opts, xla_cpu_use_fusion_emitters=False)
    e = np.asarray(soa_jit(kernel, loop_emitters=True)(P))
    np.testing.assert_array_equal(np.isfinite(e), np.isfinite(b))
    np.testing.assert_allclose(e[np.isfinite(e)], b[np.isfinite(b)], rtol=1e-12)

    monkeypatch.setattr(_numerics, "_SOA_OPTIONS", {"xla_cpu_no_such_option_exists": ""})
    _numerics._options_accepted.cache_clear()
    try:
        assert _numerics.soa_compiler_options() is None
        assert _numerics.soa_compiler_options(fast_compile=True) is None
        assert _numerics.soa_compiler_options(loop_emitters=True) is None
    finally:
        _numerics._options_accepted.cache_clear()


_FRESH_DEFAULT_FLOAT = r"""
import logging, jax
compiled = []
class Count(logging.Handler):
    def emit(self, record):
        if record.getMessage().startswith("Finished XLA compilation"):
            compiled.append(record.getMessage())
for n in ("jax._src.dispatch", "jax._src.interpreters.pxla"):
    logging.getLogger(n).addHandler(Count())
jax.config.update("jax_log_compiles", True)
logging.getLogger("jax").setLevel(logging.WARNING)
from robustgrasp._numerics import default_float
d = default_float()
n = len(compiled)
import jax.numpy as jnp
jnp.zeros(()).dtype  # the old way: an eager program (the counter sees it)
print(d, n, len(compiled) - n)
"""


def test_default_float_follows_the_configuration_without_compiling(float32):
    """The default dtype is read from the configuration: in a fresh process asking it compiles
    nothing (an eager ``jnp.zeros(())`` compiles a program there), and it follows x64 and the
    thread's ``enable_x64`` context."""
    import os
    import subprocess
    import sys

    from robustgrasp._numerics import default_float

    src = os.path.join(os.path.dirname(__file__), os.pardir, "src")
    env = dict(os.environ, PYTHONPATH=os.path.abspath(src), JAX_ENABLE_X64="0")
    out = subprocess.run([sys.executable, "-c", _FRESH_DEFAULT_FLOAT], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    assert out == ["float32", "0", "1"]
    assert default_float() == np.float32
    with jax.enable_x64(True):
        assert default_float() == np.float64


def test_loop_emitters_for_the_vertex_kernel_only():
    """The search kernels choose their compiler options per call from the objective: the loop
    emitters for the engine's vertex enumeration (planar), not for the spatial dual simplex."""
    from robustgrasp import _search

    planar, pdata = S._search_objective(rg.GraspProblem(ELLIPSE, 3, W_BOX, mu=0.5), None)
    W6 = rg.WrenchSet.box([-1.0] * 3 + [-0.02] * 3, [1.0] * 3 + [0.02] * 3)
    spatial, sdata = S._search_objective(rg.GraspProblem(shapes.Sphere(0.04), 3, W6, mu=0.5),
                                         None)
    assert planar.loop_emitters and spatial.wkind is not None and not spatial.loop_emitters
    choose = _search._loop_emitters(2)  # _score_jit(z, data, objective)
    assert choose((None, pdata, planar), {}) and not choose((None, sdata, spatial), {})
    assert choose((None, pdata), {"objective": planar})
    assert not choose((None, pdata), {})  # a strategy without an objective attribute: default


def test_search_scores_match_highs_and_the_full_engine(rng):
    """The search's scores (the engine's value and feasibility only, its diagnostics not traced)
    against the independent HiGHS reference at kappa = inf, and equal to the full engine's."""
    problem = rg.GraspProblem(ELLIPSE, 3, W_BOX, mu=0.5)
    obj, data = S._search_objective(problem, None)
    z = jnp.asarray(rng.uniform(size=(24, 3)))
    vals, ok = S._search._score_jit(z, data, obj)
    params, _ = obj.params(z, data)
    full = rg.grasp_preload  # the full engine path, one grasp at a time
    refs = []
    for zi, pi in zip(z, params):
        refs.append(highs_max_preload(S._final_jit(zi, data, obj)[2], W_BOX))
        r = full(pi, ELLIPSE, W_BOX, 0.5)
        i = len(refs) - 1
        assert bool(r.feasible) == bool(ok[i])
        if bool(ok[i]):
            assert float(vals[i]) == float(r.value)
    refs = np.array(refs)
    fin = np.isfinite(refs)
    assert 3 <= fin.sum() < len(refs)  # both feasible and infeasible placements are checked
    np.testing.assert_array_equal(np.asarray(ok), fin)
    np.testing.assert_allclose(np.asarray(vals)[fin], refs[fin], rtol=1e-8)


def test_float32_final_solve_repairs_round_off_by_the_scaling_rule(float32):
    # the demo's problem, float32 (JAX's default): the placement a default float32 search finds
    # at seed 0. Its contacts carry float32 coordinates, so HiGHS's optimal preload, projected
    # onto ker G-bar, misses the cones by ~2e-7 N (more than the certificate's 8e-8 N): the
    # design used to come out "uncertified". The float64 re-solve now applies the scaling rule.
    e32 = shapes.Ellipse(0.05, 0.025)
    w32 = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    p = jnp.asarray(np.array([0.632570028, 0.374594331, 0.993148327]), jnp.float32)
    c32 = e32.contacts(p, 0.5)
    assert c32.points.dtype == jnp.float32
    problem = rg.GraspProblem(e32, 3, w32, mu=0.5)
    cfg = S._search_objective(problem, None)[0].cfg
    f0, value, cert, margin = S._final_solve(c32, problem, cfg)
    assert cert.robust, cert.message
    # independent float64 references: the preload resists every bound point (tests/reference.py)
    # and is the HiGHS minimum to round-off
    ref = reference.Problem(reference.Grasp.from_contacts(c32),
                            reference.Wrenches.from_wrenchset(w32))
    chk = reference.worst_slack(ref, f0)
    assert chk.slack >= -reference.tolerance_newtons(ref, f0)
    best = highs_max_preload(c32, w32)
    assert best <= value <= best * (1 + 1e-6)
    assert value == pytest.approx(float(np.max(f0[1::2])), rel=1e-12)
    # the rule is applied only within the equilibrium tolerance: a preload short by 1e-6 is
    # scaled up (and its scaled value is the HiGHS minimum to 1e-6), one short by 1 % is not
    full = np.asarray(cert.preload)
    for short, repaired in ((1e-6, True), (1e-2, False)):
        f = (1 - short) * full
        bad = rg.certify(c32, f, w32)
        assert not bad.robust
        f1, v1, c1 = S._scaled_to_robust(c32, f, float(np.max(f[1::2])), bad, problem)
        assert c1.robust is repaired
        if repaired:
            assert reference.worst_slack(ref, f1).slack >= -reference.tolerance_newtons(ref, f1)
            assert best <= v1 <= best * (1 + 2e-6)
        else:
            assert v1 == float(np.max(f[1::2])) and np.array_equal(f1, f)


@pytest.mark.slow
def test_float32_synthesis_is_certified_in_float64(float32):
    # the search runs in float32 (JAX's default dtype); the design's preload is re-solved by
    # HiGHS and certified in float64, and it is as good as the float64 design to ~1e-2
    # (shape and W built in float32, as a float32 user builds them)
    e32 = shapes.Ellipse(0.05, 0.025)
    w32 = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    search = rg.Hybrid(rg.CEM(n_iters=6 if CI else 10))
    d32 = rg.synthesize(e32, 3, w32, mu=0.5, seed=0, search=search)
    assert jnp.asarray(d32.params).dtype == jnp.float32
    assert d32.certified, d32.message
    jax.config.update("jax_enable_x64", True)
    d64 = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, seed=0, search=search)
    assert d64.certified
    assert float(d32.value) == pytest.approx(float(d64.value), rel=2e-2)


# ======================================================================== problem and search API
def test_grasp_problem_validates_every_argument():
    ok = dict(shape=ELLIPSE, n_contacts=3, wrenches=W_BOX, mu=0.5)
    bad = [("shape", dict(shape="ellipse")), ("n_contacts", dict(n_contacts=0)),
           ("n_contacts", dict(n_contacts=2.5)), ("wrenches", dict(wrenches=np.ones((4, 3)))),
           ("wrenches", dict(wrenches=rg.WrenchSet.box([0] * 6, [1] * 6))),
           ("mu", dict(mu=[0.5, 0.5])), ("mu", dict(mu=math.nan)),
           ("stiffness_ratio", dict(stiffness_ratio=0.5)), ("objective", dict(objective="min")),
           ("model", dict(model="soft")), ("cone", dict(cone="coulomb")),
           ("facets", dict(facets=2)), ("include_unloaded", dict(include_unloaded="yes")),
           ("frames", dict(frames="optimize")), ("constraints", dict(constraints={}))]
    for name, change in bad:
        with pytest.raises(ValueError, match=f"^{name}: "):
            rg.GraspProblem(**{**ok, **change})
    sph = shapes.Sphere(0.04)
    W6 = rg.WrenchSet.box([-1.0] * 6, [1.0] * 6)
    for frames in ("spin", [0.0, 1.0], [0.0, math.inf, 1.0]):
        with pytest.raises(ValueError, match="^frames: "):
            rg.GraspProblem(sph, 3, W6, frames=frames)
    with pytest.raises(ValueError, match="^cone: "):
        rg.GraspProblem(sph, 3, W6, cone="exact")
    p = rg.GraspProblem(**ok)
    with pytest.raises(ValueError, match="^mu: "):
        rg.synthesize(p, mu=0.3)  # problem fields go into the problem, not beside it
    with pytest.raises(ValueError, match="^n_contacts: "):
        rg.synthesize(ELLIPSE)
    for name, kw in (("seed", dict(seed=1.5)), ("progress", dict(progress="no")),
                     ("callback", dict(callback=3)), ("solver", dict(solver="simplex"))):
        with pytest.raises(ValueError, match=f"^{name}: "):
            rg.synthesize(p, **kw)


def test_strategies_validate_hyper_parameters():
    for name, make in (("n_samples", lambda: rg.CEM(n_samples=1)),
                       ("n_iters", lambda: rg.CEM(n_iters=0)),
                       ("elite_fraction", lambda: rg.CEM(elite_fraction=1.5)),
                       ("steps", lambda: rg.Adam(steps=-1)), ("lr", lambda: rg.Adam(lr=math.nan)),
                       ("n_starts", lambda: rg.Adam(n_starts=0)),
                       ("jump", lambda: rg.Adam(jump=0.5)),
                       ("search", lambda: rg.Hybrid(rg.Adam(), rg.CEM()))):
        with pytest.raises(ValueError, match=f"^{name}: "):
            make()
    assert rg.Hybrid() == rg.Hybrid(rg.CEM(), rg.Adam(n_starts=16))
    assert hash(rg.CEM()) == hash(rg.CEM())  # hashable, frozen


def test_both_call_forms_and_strategy_names_give_the_same_design():
    search = rg.Hybrid(rg.CEM(n_samples=256, n_iters=3), rg.Adam(steps=10, n_starts=4))
    a = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, seed=3, search=search)
    b = rg.synthesize(rg.GraspProblem(ELLIPSE, 3, W_BOX, mu=0.5), search=search, seed=3)
    np.testing.assert_array_equal(a.params, b.params)
    assert a.value == b.value and a.certified
    c = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, seed=3, search="sampling")
    d = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, seed=3, search=rg.CEM())
    np.testing.assert_array_equal(c.params, d.params)
    # the design's value is the independent float64 LP at its contacts
    assert a.value == pytest.approx(highs_max_preload(a.contacts, W_BOX), rel=1e-7)
    assert a.problem.n_contacts == 3 and a.shape is ELLIPSE and a.wrenches is W_BOX
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.value = 0.0


def test_callback_reports_every_iteration_and_step():
    calls = []
    search = rg.Hybrid(rg.CEM(n_samples=128, n_iters=3), rg.Adam(steps=12, n_starts=4, chunk=5))
    d = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, search=search,
                      callback=lambda *a: calls.append(a))
    assert [c[:3] for c in calls] == [("cem", 1, 3), ("cem", 2, 3), ("cem", 3, 3),
                                      ("adam", 5, 12), ("adam", 10, 12), ("adam", 12, 12)]
    best = [c[3] for c in calls]
    assert all(b1 <= b0 for b0, b1 in zip(best, best[1:]))  # best so far never increases
    # the history has one entry per iteration / step and ends at the design's search value
    assert len(d.history["best"]) == 3 + 12
    assert np.all(np.diff(d.history["evaluations"]) > 0)


def test_design_to_dict_is_json_with_frames():
    import json

    d = rg.synthesize(ELLIPSE, 3, W_BOX, mu=0.5, search=rg.CEM(n_samples=128, n_iters=2))
    out = json.loads(json.dumps(d.to_dict()))
    np.testing.assert_allclose(out["frames"], np.asarray(d.contacts.frames))
    assert out["search"] == "cem" and out["n_contacts"] == 3 and out["frame_angles"] is None


# ============================================================================ finger frames
def _turned(frames, angles):
    """Independent numpy: frames (k, 3, 3) (columns t1 t2 n) turned by angles about n."""
    out = np.array(frames, float)
    for i, a in enumerate(angles):
        t1, t2 = out[i, :, 0].copy(), out[i, :, 1].copy()
        out[i, :, 0] = math.cos(a) * t1 + math.sin(a) * t2
        out[i, :, 1] = np.cross(out[i, :, 2], out[i, :, 0])
    return out


def _ref_value(contacts, W, kappa=math.inf):
    g = reference.Grasp.from_contacts(contacts)
    r = reference.preload_lp(reference.Problem(g, reference.Wrenches.from_wrenchset(W),
                                               kappa=kappa, cone="pyramid", facets=8), "max")
    return r.value if r.status == "optimal" else math.inf


SPH = shapes.Sphere(0.04)
W6 = rg.WrenchSet.box([-2.0] * 3 + [-0.05] * 3, [2.0] * 3 + [0.05] * 3)
U3 = np.array([[0.0, 0.3], [0.33, 0.6], [0.66, 0.45]])


def test_fixed_frame_angles_turn_the_fingers():
    angles = np.array([0.3, -1.0, 2.0])
    cons = rg.Constraints(fixed={i: tuple(U3[i]) for i in range(2)})
    p = rg.GraspProblem(SPH, 3, W6, mu=0.5, frames=angles, constraints=cons)
    d = rg.synthesize(p, search=rg.CEM(n_samples=128, n_iters=2))
    assert d.certified, d.message
    default = rg.Contacts.spatial(d.contacts.points, d.contacts.normals, mu=0.5)
    np.testing.assert_allclose(np.asarray(d.contacts.frames),
                               _turned(default.frames, angles), atol=1e-12)
    np.testing.assert_allclose(d.frame_angles, angles)
    assert d.value == pytest.approx(_ref_value(d.contacts, W6), rel=1e-6)
    out = d.to_dict()
    np.testing.assert_allclose(out["tangents"], np.asarray(d.contacts.frames)[:, :, 0])


@pytest.mark.slow
def test_optimised_frames_match_brute_force_over_angles():
    # at kappa = inf the per-coordinate stiffness model makes the answer depend on the finger
    # frames: with the contacts fixed, the frame angles are the only design variables; the
    # design must match HiGHS at its own frames and be no worse than a brute-force grid of
    # angles (period pi: a finger turned by pi is the same finger)
    cons = rg.Constraints(fixed={i: tuple(U3[i]) for i in range(3)})
    p = rg.GraspProblem(SPH, 3, W6, mu=0.5, frames="optimize", constraints=cons)
    d = rg.synthesize(p, seed=0, search=rg.Hybrid(rg.CEM(n_samples=256, n_iters=4),
                                                 rg.Adam(steps=30, n_starts=8)))
    assert d.certified, d.message
    assert d.value == pytest.approx(_ref_value(d.contacts, W6), rel=1e-6)
    base = SPH.contacts(jnp.asarray(U3), 0.5)
    n = 4 if CI else 6
    grid = np.arange(n) * math.pi / n
    best = math.inf
    for a in itertools.product(grid, repeat=3):
        best = min(best, _ref_value(base.replace(frames=jnp.asarray(_turned(base.frames, a))),
                                    W6))
    default = _ref_value(base, W6)
    print(f"optimised frames {d.value:.5g} N, best of {n}^3 grid {best:.5g} N, "
          f"default {default:.5g} N")
    assert best < 0.9 * default  # the frames matter here (else this test checks nothing)
    assert d.value <= best * (1 + 1e-6)
    # the simulated fingers slide along the design's (optimised) frames
    pytest.importorskip("mujoco")
    from robustgrasp.sim._model import Scene, build_model

    model, lay = build_model(Scene.from_design(d), np.full(d.contacts.n_coords, 1e4))
    axes = np.asarray(model.jnt_axis[lay.finger_joint])
    want = np.asarray(d.contacts.frames).transpose(0, 2, 1).reshape(-1, 3)
    np.testing.assert_allclose(axes, want, atol=1e-9)


def test_adam_traced_ahead_on_a_thread_is_the_program_adam_runs(monkeypatch):
    """Hybrid traces Adam's program on a second thread while the CEM step compiles (a first
    design in a fresh process): the traced program must be the one Adam calls (no second trace
    on the main thread), and the design must equal the one without the trace-ahead."""
    import logging
    import threading

    from robustgrasp import _search

    W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
    # sizes no other test uses: every program here is new to this process
    search = rg.Hybrid(rg.CEM(n_samples=72, n_iters=2), rg.Adam(steps=6, n_starts=3, chunk=3))
    problem = rg.GraspProblem(shapes.Ellipse(0.05, 0.025), 3, W, mu=0.5)
    traces = []

    class Handler(logging.Handler):
        def emit(self, record):
            msg = record.getMessage()
            if msg.startswith("Finished tracing") and "_adam_chunk" in msg:
                traces.append(threading.current_thread().name)

    handler, logger = Handler(), logging.getLogger("jax")  # JAX's compile log
    logger.addHandler(handler)
    monkeypatch.setattr(_search._adam_chunk, "_cache_size", lambda: 0)  # as in a fresh process
    jax.config.update("jax_log_compiles", True)  # globally: the context manager is per thread
    try:
        ahead = rg.synthesize(problem, search=search, seed=3)
    finally:
        jax.config.update("jax_log_compiles", False)
        logger.removeHandler(handler)
    assert traces == ["robustgrasp-trace-adam"]
    monkeypatch.setattr(rg.Hybrid, "_trace_adam_ahead", lambda self, *a: None)
    plain = rg.synthesize(problem, search=search, seed=3)
    assert ahead.status == plain.status == "certified"
    assert float(ahead.value) == float(plain.value)
    np.testing.assert_array_equal(np.asarray(ahead.params), np.asarray(plain.params))
