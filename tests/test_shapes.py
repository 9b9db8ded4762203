"""Shapes: boundary points, inward normals and the arc-length parametrisation.

Every check is against an independent reference: the implicit equation of the curve or surface,
matplotlib's point-in-polygon test, scipy.special.ellipe / scipy.integrate.quad perimeters,
closed-form areas, finite differences and plain Python loops.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.special
from matplotlib.path import Path

import robustgrasp as rg
from robustgrasp import shapes

# ------------------------------------------------------------------------------------ fixtures

# Jitted batch evaluators taking the shape as an argument, always at one padded batch size, so
# each shape compiles once per evaluator for the whole file (eager vmap of jacfwd is slow).
_N = 2048


@jax.jit
def _bnd_jit(shape, s):
    return jax.vmap(shape.boundary)(s)


@jax.jit
def _all_jit(shape, s):
    def one(x):
        p, n = shape.boundary(x)
        f = lambda x: shape.boundary(x)  # noqa: E731
        dp, dn = jax.jacfwd(f)(x)
        _, dn_rev = jax.jacrev(f)(x)
        hp, hn = jax.jacfwd(jax.jacfwd(f))(x)
        return dict(p=p, n=n, dp=dp, dn=dn, dn_rev=dn_rev, hp=hp, hn=hn)

    return jax.vmap(one)(s)


def _padded(fn, shape, s):
    s = np.asarray(s, np.float64)
    m = s.shape[0]
    assert m <= _N
    pad = np.zeros((_N - m,) + s.shape[1:])
    out = fn(shape, jnp.asarray(np.concatenate([s, pad])))
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[:m], out)


def _bnd(shape, s):
    return _padded(_bnd_jit, shape, s)


def _all(shape, s):
    return _padded(_all_jit, shape, s)


STAR_C = np.array([1.0, 0.2, 0.1, 0.0, 0.15])  # r = 1 + 0.2 cos t + 0.1 sin t + 0.15 sin 2t
STAR5_C = np.array([1.0] + [0.0] * 8 + [0.25, 0.0])  # r = 1 + 0.25 cos 5t: non-convex
TRI = np.array([[0.0, 0.0], [1.0, 0.0], [0.2, 0.8]])
ARROW = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 0.7], [0.0, 2.0]])  # non-convex


def _blob(n):
    t = 2 * np.pi * np.arange(n) / n
    r = 1 + 0.3 * np.cos(3 * t) + 0.1 * np.sin(t)
    return np.c_[r * np.cos(t), r * np.sin(t)]


def _star_r(c, th):
    K = (len(c) - 1) // 2
    k = np.arange(1, K + 1)
    return c[0] + (np.cos(np.outer(th, k)) @ c[1::2] + np.sin(np.outer(th, k)) @ c[2::2])


def _seg_dist(P, A, B):
    """Distance from points P (m, 2) to segments A_i B_i (n, 2): (m, n)."""
    AB = B - A
    t = np.clip(np.einsum("mnd,nd->mn", P[:, None] - A[None], AB) / np.sum(AB * AB, -1), 0, 1)
    Q = A[None] + t[..., None] * AB[None]
    return np.linalg.norm(P[:, None] - Q, axis=-1)


def _arc_centres(V, r):
    """Corner-arc centres: intersection of the two edge lines offset by r to the turn side."""
    n = len(V)
    C = []
    for i in range(n):
        a, v, b = V[i - 1], V[i], V[(i + 1) % n]
        d1 = (v - a) / np.linalg.norm(v - a)
        d2 = (b - v) / np.linalg.norm(b - v)
        side = np.sign(d1[0] * d2[1] - d1[1] * d2[0])
        n1 = side * np.array([-d1[1], d1[0]])
        n2 = side * np.array([-d2[1], d2[0]])
        # solve a + r n1 + x d1 = v + r n2 + y d2
        M = np.c_[d1, -d2]
        x, _ = np.linalg.solve(M, v + r * n2 - a - r * n1)
        C.append(a + r * n1 + x * d1)
    return np.array(C)


def _polygon_residual(V, r):
    """On-curve residual of a (rounded) polygon: distance to an edge or to a corner circle."""
    A, B = V, np.roll(V, -1, axis=0)

    def res(P):
        e = _seg_dist(P, A, B).min(1)
        if r == 0:
            return e
        C = _arc_centres(V, r)
        c = np.abs(np.linalg.norm(P[:, None] - C[None], axis=-1) - r).min(1)
        return np.minimum(e, c)

    return res


def _path_inside(poly):
    path = Path(np.asarray(poly))
    return lambda P: path.contains_points(np.asarray(P))


def _planar_cases():
    """name -> (shape factory, on-curve residual(P), inside(P) -> bool) with independent refs."""

    def ell_F(a, b):
        return lambda P: (P[:, 0] / a) ** 2 + (P[:, 1] / b) ** 2 - 1

    def sup_F(a, b, n):
        return lambda P: np.abs(P[:, 0] / a) ** n + np.abs(P[:, 1] / b) ** n - 1

    def star_F(c):
        return lambda P: np.linalg.norm(P, axis=-1) - _star_r(c, np.arctan2(P[:, 1], P[:, 0]))

    def implicit(F):
        return (lambda P: np.abs(F(P))), (lambda P: F(P) < 0)

    blob = _blob(40)
    return {
        "ellipse": (lambda: shapes.Ellipse(2.0, 1.0), *implicit(ell_F(2.0, 1.0))),
        "superellipse4": (
            lambda: shapes.Superellipse(2.0, 1.0, 4.0),
            *implicit(sup_F(2.0, 1.0, 4.0)),
        ),
        "superellipse10": (
            lambda: shapes.Superellipse(1.0, 1.5, 10.0),
            *implicit(sup_F(1.0, 1.5, 10.0)),
        ),
        "star": (lambda: shapes.FourierStar(STAR_C), *implicit(star_F(STAR_C))),
        "star5": (lambda: shapes.FourierStar(STAR5_C), *implicit(star_F(STAR5_C))),
        "triangle": (lambda: shapes.Polygon(TRI), _polygon_residual(TRI, 0.0), _path_inside(TRI)),
        "triangle_round": (
            lambda: shapes.Polygon(TRI, rounding=0.05),
            _polygon_residual(TRI, 0.05),
            None,  # inside test from a dense sample of the curve (see test)
        ),
        "arrow": (
            lambda: shapes.Polygon(ARROW),
            _polygon_residual(ARROW, 0.0),
            _path_inside(ARROW),
        ),
        "arrow_round": (
            lambda: shapes.Polygon(ARROW, rounding=0.1),
            _polygon_residual(ARROW, 0.1),
            None,
        ),
        "spline": (
            lambda: shapes.from_points(blob),
            None,  # interpolation checked in test_spline_interpolates
            None,
        ),
    }


PLANAR = _planar_cases()
_BUILT = {}


def planar(name):
    if name not in _BUILT:
        _BUILT[name] = PLANAR[name][0]()
    return _BUILT[name]


def _eval(shape, s):
    return _bnd(shape, s)


def _special_s(shape):
    """s = 0, the quadrant points and, for polygons, the vertices and arc ends."""
    s = [0.0, 0.25, 0.5, 0.75, 1.0, -0.25]
    if isinstance(shape, shapes.Polygon):
        pieces = shapes._polygon_pieces(np.asarray(shape.vertices), float(shape.rounding), np)
        s += list(pieces[0] / float(shape.perimeter))
    return np.array(s)


# ------------------------------------------------------------------------------ planar tests


@pytest.mark.parametrize("name", [k for k in PLANAR if PLANAR[k][1] is not None])
def test_points_on_curve(name, rng):
    shape, res = planar(name), PLANAR[name][1]
    s = np.concatenate([rng.uniform(0, 1, 300), _special_s(shape)])
    p, _ = _eval(shape, s)
    scale = float(shape.perimeter)
    assert res(p).max() < 1e-12 * scale + 2e-9 * (name.startswith("super") or name == "star5")


@pytest.mark.parametrize("name", list(PLANAR))
def test_normals_unit_orthogonal_inward(name, rng):
    shape = planar(name)
    inside = PLANAR[name][2]
    if inside is None:
        inside = _path_inside(np.asarray(shape.sample_boundary(20000)))
    s = np.concatenate([rng.uniform(0, 1, 200), _special_s(shape) + 1e-4])
    d = _all(shape, s)
    p, n, dp = d["p"], d["n"], d["dp"]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-13)
    assert np.abs(np.sum(dp * n, -1)).max() < 1e-11 * float(shape.perimeter)
    # tangent, normal right-handed: n = J t (ccw traversal with the interior on the left)
    t = dp / np.linalg.norm(dp, axis=-1, keepdims=True)
    np.testing.assert_allclose(n, np.c_[-t[:, 1], t[:, 0]], atol=1e-12)
    eps = 1e-3 * float(shape.perimeter) / 2 / np.pi
    if isinstance(shape, shapes.Polygon) and float(shape.rounding) == 0:
        eps = 1e-3 * 0.05  # stay away from the other edges near vertices
    assert np.all(inside(p + eps * n))
    assert not np.any(inside(p - eps * n))


@pytest.mark.parametrize("name", list(PLANAR))
def test_arc_length_speed(name, rng):
    shape = planar(name)
    s = rng.uniform(0, 1, 2000)
    dp = _all(shape, s)["dp"]
    err = np.abs(np.linalg.norm(dp, axis=-1) / float(shape.perimeter) - 1).max()
    assert shape.arc_length_error <= shapes.ARC_LENGTH_TOL
    assert err <= 1.5 * shape.arc_length_error + 1e-12
    # positions: equal arc-length spacing by chords of a fine sample vs perimeter / n
    P = np.asarray(shape.sample_boundary(4096))
    chord = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=-1)
    if not isinstance(shape, shapes.Polygon):
        np.testing.assert_allclose(chord, float(shape.perimeter) / 4096, rtol=2e-5)


def _quad_perimeter(r, dr):
    f = lambda t: np.hypot(r(t), dr(t))  # noqa: E731
    pts = np.linspace(0, 2 * np.pi, 9)
    return sum(
        scipy.integrate.quad(f, a, b, epsabs=1e-13, epsrel=1e-13, limit=200)[0]
        for a, b in zip(pts[:-1], pts[1:])
    )


def test_perimeters_against_references():
    # ellipse: 4 a E(m), m = 1 - b^2 / a^2
    for a, b in [(2.0, 1.0), (1.0, 3.0), (1.0, 0.2)]:
        e = shapes.Ellipse(a, b)
        big, small = max(a, b), min(a, b)
        ref = 4 * big * scipy.special.ellipe(1 - (small / big) ** 2)
        np.testing.assert_allclose(float(e.perimeter), ref, rtol=1e-11)

    # superellipse: polar r(t) with its analytic derivative
    a, b, n = 1.0, 1.5, 10.0

    def rs(t):
        return (np.abs(np.cos(t) / a) ** n + np.abs(np.sin(t) / b) ** n) ** (-1 / n)

    def drs(t):
        c, s = np.cos(t), np.sin(t)
        F = np.abs(c / a) ** n + np.abs(s / b) ** n
        dF = (
            n * np.abs(c / a) ** (n - 1) * np.sign(c) * (-s) / a
            + n * np.abs(s / b) ** (n - 1) * np.sign(s) * c / b
        )
        return -(1 / n) * F ** (-1 / n - 1) * dF

    np.testing.assert_allclose(
        float(planar("superellipse10").perimeter), _quad_perimeter(rs, drs), rtol=1e-10
    )

    # Fourier star: r and r' from the coefficients
    c = STAR_C
    K = (len(c) - 1) // 2
    k = np.arange(1, K + 1)

    def dr(t):
        return float(np.sum(-k * c[1::2] * np.sin(k * t) + k * c[2::2] * np.cos(k * t)))

    ref = _quad_perimeter(lambda t: float(_star_r(c, np.array([t]))[0]), dr)
    np.testing.assert_allclose(float(planar("star").perimeter), ref, rtol=1e-10)

    # polygons: edges minus tangent lengths plus arcs, from the interior angles
    for V, r in [(TRI, 0.0), (TRI, 0.05), (ARROW, 0.1)]:
        L = np.linalg.norm(np.roll(V, -1, axis=0) - V, axis=-1)
        ref = L.sum()
        for i in range(len(V)):
            u, w = V[i] - V[i - 1], V[(i + 1) % len(V)] - V[i]
            turn = np.arccos(np.dot(u, w) / np.linalg.norm(u) / np.linalg.norm(w))
            ref += r * turn - 2 * r * np.tan(turn / 2)
        np.testing.assert_allclose(float(shapes.Polygon(V, rounding=r).perimeter), ref, rtol=1e-13)


@pytest.mark.parametrize("name", list(PLANAR))
def test_periodic_and_smooth_across_zero(name, rng):
    shape = planar(name)
    s = rng.uniform(0, 1, 50)
    p0, n0 = _eval(shape, s)
    for shift in (1.0, -3.0, 7.0):
        p1, n1 = _eval(shape, s + shift)
        np.testing.assert_allclose(p1, p0, atol=1e-12)
        np.testing.assert_allclose(n1, n0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(shape.wrap(s + 5)), s, atol=1e-12)
    # continuity of p across s = 0 (and of the tangent for curves with continuous normal)
    h = 1e-9
    pm, nm = _eval(shape, np.array([-h]))
    pp, npl = _eval(shape, np.array([h]))
    assert np.linalg.norm(pm - pp) <= 2.5 * h * float(shape.perimeter)
    sharp = isinstance(shape, shapes.Polygon) and float(shape.rounding) == 0
    if not sharp:
        np.testing.assert_allclose(nm, npl, atol=1e-6)
        d = _all(shape, [-h, h])["dp"]
        np.testing.assert_allclose(d[0], d[1], atol=1e-5 * float(shape.perimeter))


@pytest.mark.parametrize("name", list(PLANAR))
def test_gradients_match_finite_differences(name, rng):
    shape = planar(name)
    s = rng.uniform(0, 1, 20)
    if isinstance(shape, shapes.Polygon):  # keep away from the pieces' ends (kinks of p')
        pieces = shapes._polygon_pieces(np.asarray(shape.vertices), float(shape.rounding), np)
        ends = pieces[0] / float(shape.perimeter)
        s = s[np.min(np.abs(s[:, None] - ends[None]), 1) > 1e-3]
    h = 1e-6
    d = _all(shape, s)
    for which, key in ((0, "dp"), (1, "dn")):
        fd = (_bnd(shape, s + h)[which] - _bnd(shape, s - h)[which]) / (2 * h)
        scale = np.abs(fd).max()
        np.testing.assert_allclose(d[key], fd, atol=1e-6 * scale)
    np.testing.assert_allclose(d["dn_rev"], d["dn"], atol=1e-12 * scale)
    # second derivative of p vs finite differences of the first
    fd2 = (_all(shape, s + h)["dp"] - _all(shape, s - h)["dp"]) / (2 * h)
    np.testing.assert_allclose(d["hp"], fd2, atol=1e-5 * np.abs(fd2).max())


@pytest.mark.parametrize("name", list(PLANAR))
def test_no_nan_gradients_at_special_points(name):
    shape = planar(name)
    d = _all(shape, _special_s(shape))
    for key, x in d.items():
        assert np.all(np.isfinite(x)), key


@pytest.mark.parametrize("name", ["ellipse", "superellipse4", "star5", "arrow_round", "spline"])
def test_vmap_matches_loop(name, rng):
    shape = planar(name)
    s = rng.uniform(-2, 2, 1000)
    p, n = _bnd(shape, s)
    one = jax.jit(shape.boundary)
    loop = [one(x) for x in s]
    np.testing.assert_allclose(
        np.asarray(p), np.stack([np.asarray(q[0]) for q in loop]), atol=1e-14
    )
    np.testing.assert_allclose(
        np.asarray(n), np.stack([np.asarray(q[1]) for q in loop]), atol=1e-14
    )


def test_polygon_vertex_normal_is_next_edge():
    shape = shapes.Polygon(TRI)
    L = np.linalg.norm(np.roll(TRI, -1, axis=0) - TRI, axis=-1)
    s_v1 = L[0] / L.sum()
    p, n = shape.boundary(s_v1)
    np.testing.assert_allclose(np.asarray(p), TRI[1], atol=1e-14)
    e1 = (TRI[2] - TRI[1]) / L[1]
    np.testing.assert_allclose(np.asarray(n), [-e1[1], e1[0]], atol=1e-14)
    _, n_before = shape.boundary(s_v1 - 1e-12)
    np.testing.assert_allclose(np.asarray(n_before), [0.0, 1.0], atol=1e-14)
    # clockwise input is reversed, keeping vertex 0 first
    cw = shapes.Polygon(TRI[::-1])
    np.testing.assert_allclose(np.asarray(cw.vertices)[0], TRI[2])
    assert cw.is_convex and shape.is_convex and not shapes.Polygon(ARROW).is_convex


def test_polygon_differentiable_in_vertices():
    # d p / d vertices by autodiff through the shape's leaves vs finite differences of freshly
    # constructed polygons (the polygon is closed form in its vertices)
    base = planar("triangle_round")
    V = np.asarray(base.vertices)
    r = float(base.rounding)
    g = np.asarray(jax.jit(jax.jacfwd(lambda sh: sh.boundary(0.37)[0]))(base).vertices)
    h = 1e-6
    fd = np.zeros_like(g)
    for i in range(3):
        for j in range(2):
            dV = np.zeros((3, 2))
            dV[i, j] = h
            plus = shapes.Polygon(V + dV, r).boundary(0.37)[0]
            minus = shapes.Polygon(V - dV, r).boundary(0.37)[0]
            fd[:, i, j] = (np.asarray(plus) - np.asarray(minus)) / (2 * h)
    np.testing.assert_allclose(g, fd, atol=1e-7)


def test_constructor_always_validates():
    # derived fields cannot be passed in to skip the checks; rebuilding from leaves does not
    # re-run them (the leaves may be tracers)
    with pytest.raises(TypeError):
        shapes.Ellipse(-1.0, 1.0, is_convex=True)
    with pytest.raises(ValueError, match="a: must be > 0"):
        shapes.Ellipse(-1.0, 1.0)
    with pytest.raises(ValueError, match="vertices"):
        shapes.Polygon(np.zeros((3, 2)))
    box = shapes.Box([1.0, 2.0, 3.0])
    with pytest.raises(AttributeError):
        box.rounding = 1.0
    leaves, tree = jax.tree_util.tree_flatten(box)
    doubled = jax.tree_util.tree_unflatten(tree, [2 * x for x in leaves])
    np.testing.assert_allclose(np.asarray(doubled.half_extents), [2.0, 4.0, 6.0])
    np.testing.assert_allclose(np.asarray(box.half_extents), [1.0, 2.0, 3.0])


def test_from_points_reproduces_ellipse():
    a, b = 2.0, 1.0
    t = 2 * np.pi * np.arange(64) / 64
    curve = shapes.from_points(np.c_[a * np.cos(t), b * np.sin(t)])
    P, N = _eval(curve, np.linspace(0, 1, 2001))
    F = (P[:, 0] / a) ** 2 + (P[:, 1] / b) ** 2 - 1
    grad = np.c_[2 * P[:, 0] / a**2, 2 * P[:, 1] / b**2]
    dist = np.abs(F) / np.linalg.norm(grad, axis=-1)
    assert dist.max() < 1e-3  # measured ~1e-5
    normal_ref = -grad / np.linalg.norm(grad, axis=-1, keepdims=True)
    assert np.abs(np.sum(N * normal_ref, -1) - 1).max() < 1e-3
    ref = 4 * a * scipy.special.ellipe(1 - (b / a) ** 2)
    np.testing.assert_allclose(float(curve.perimeter), ref, rtol=1e-3)
    # s = 0 is the first sample, and a clockwise list gives the same ccw curve
    np.testing.assert_allclose(P[0], [a, 0.0], atol=1e-12)
    cw = shapes.from_points(np.c_[a * np.cos(-t), b * np.sin(-t)])
    np.testing.assert_allclose(_eval(cw, [0.3])[0], _eval(curve, [0.3])[0], atol=1e-12)
    assert curve.is_convex


def test_spline_interpolates_samples():
    blob = _blob(40)
    curve = planar("spline")
    dense = np.asarray(curve.sample_boundary(40000))
    spacing = float(curve.perimeter) / 40000
    d = np.linalg.norm(blob[:, None] - dense[None], axis=-1).min(1)
    assert d.max() <= spacing
    assert not curve.is_convex


@pytest.mark.parametrize("name", ["arrow_round"])
def test_contacts_and_grasp_matrix_gradients(name):
    shape = planar(name)
    s = jnp.array([0.1, 0.45, 0.8])
    c = shape.contacts(s, mu=0.7)
    p, n = _bnd(shape, s)
    np.testing.assert_allclose(np.asarray(c.points), np.asarray(p))
    np.testing.assert_allclose(np.asarray(c.normals), np.asarray(n), atol=1e-15)
    np.testing.assert_allclose(np.asarray(c.mu), 0.7)

    @jax.jit
    def f(sh, s):
        return jnp.sum(rg.grasp_matrix(sh.contacts(s, mu=0.5)) ** 2)

    g = np.asarray(jax.jit(jax.grad(f, argnums=1))(shape, s))
    h = 1e-6
    fd = [(f(shape, s.at[i].add(h)) - f(shape, s.at[i].add(-h))) / (2 * h) for i in range(3)]
    np.testing.assert_allclose(g, np.asarray(fd), rtol=1e-6, atol=1e-8)


def test_pytree_roundtrip_and_jit_argument():
    for shape in (planar("ellipse"), planar("arrow_round"), shapes.Box([1.0, 2.0, 3.0], 0.2)):
        leaves, tree = jax.tree_util.tree_flatten(shape)
        again = jax.tree_util.tree_unflatten(tree, leaves)
        assert type(again) is type(shape) and again.is_convex == shape.is_convex
        u = jnp.array([0.3, 0.4]) if shape.dim == 3 else jnp.array(0.3)
        p1 = jax.jit(lambda sh, u: sh.boundary(u)[0])(again, u)
        np.testing.assert_allclose(np.asarray(p1), np.asarray(shape.boundary(u)[0]))


def test_random_params_planar(key):
    s = np.asarray(planar("ellipse").random_params(key, 10000))
    assert s.shape == (10000,) and s.min() >= 0 and s.max() < 1
    # uniform in arc length: Kolmogorov-Smirnov distance against U(0, 1)
    ks = np.abs(np.sort(s) - (np.arange(10000) + 0.5) / 10000).max()
    assert ks < 0.02


def test_float32(float32):
    e = shapes.Ellipse(2.0, 1.0)
    p, n = e.boundary(0.3)
    assert p.dtype == jnp.float32
    assert abs((float(p[0]) / 2) ** 2 + float(p[1]) ** 2 - 1) < 1e-5


@pytest.mark.parametrize(
    "make, arg",
    [
        (lambda: shapes.Ellipse(0.0, 1.0), "a:"),
        (lambda: shapes.Ellipse(1.0, -2.0), "b:"),
        (lambda: shapes.Ellipse(np.nan, 1.0), "a:"),
        (lambda: shapes.Ellipse([1.0, 2.0], 1.0), "a:"),
        (lambda: shapes.Superellipse(1.0, 1.0, 1.5), "exponent:"),
        (lambda: shapes.Superellipse(1.0, np.inf, 4.0), "b:"),
        (lambda: shapes.FourierStar([1.0, 1.5, 0.0]), "coefficients:"),
        (lambda: shapes.FourierStar([1.0, 0.5]), "coefficients:"),
        (lambda: shapes.FourierStar([[1.0]]), "coefficients:"),
        (lambda: shapes.Polygon([[0, 0], [1, 0]]), "vertices:"),
        (lambda: shapes.Polygon([[0, 0], [1, 1], [1, 0], [0, 1]]), "vertices:"),  # bow tie
        (lambda: shapes.Polygon([[0, 0], [1, 0], [1, 0], [0, 1]]), "vertices:"),
        (lambda: shapes.Polygon([[0, 0], [1, 0], [2, 0]]), "vertices:"),
        (lambda: shapes.Polygon([[0, 0], [1, 0], [np.nan, 1]]), "vertices:"),
        (lambda: shapes.Polygon(TRI, rounding=0.5), "rounding:"),
        (lambda: shapes.Polygon(TRI, rounding=-0.1), "rounding:"),
        (lambda: shapes.from_points([[0, 0], [1, 0]]), "points:"),
        (lambda: shapes.from_points([[0, 0], [1, 1], [1, 0], [0, 1]]), "points:"),
        (lambda: shapes.from_points(np.zeros((5, 3))), "points:"),
        (lambda: shapes.Sphere(0.0), "radius:"),
        (lambda: shapes.Ellipsoid([1.0, 2.0]), "radii:"),
        (lambda: shapes.Ellipsoid([1.0, -2.0, 1.0]), "radii:"),
        (lambda: shapes.Box([1.0, 1.0, 1.0], rounding=1.5), "rounding:"),
        (lambda: shapes.Box([1.0, 0.0, 1.0]), "half_extents:"),
        (lambda: shapes.Superquadric([1.0, 1.0, 1.0], [1.0, 4.0]), "exponents:"),
        (lambda: shapes.Superquadric([1.0, 1.0, 1.0], [4.0]), "exponents:"),
    ],
)
def test_bad_inputs_raise(make, arg):
    with pytest.raises(ValueError, match=arg):
        make()


def test_bad_parameter_shapes_raise():
    with pytest.raises(ValueError, match="s:"):
        planar("ellipse").boundary(jnp.zeros(2))
    with pytest.raises(ValueError, match="params:"):
        planar("ellipse").contacts(jnp.zeros((3, 1)))
    with pytest.raises(ValueError, match="u:"):
        shapes.Sphere(1.0).boundary(jnp.zeros(3))
    with pytest.raises(ValueError, match="params:"):
        shapes.Sphere(1.0).contacts(jnp.zeros(3))


# ----------------------------------------------------------------------------- spatial tests

H, R_BOX = np.array([1.0, 1.5, 0.7]), 0.2
RADII = np.array([1.0, 2.0, 3.0])
SQ_R, SQ_E = np.array([1.0, 1.5, 0.8]), np.array([4.0, 3.0])


def _box_sdf(P, h, r):
    q = np.abs(P) - (h - r)
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0) - r


def _sq_F(P):
    a = np.abs(P / SQ_R)
    return (a[:, 0] ** SQ_E[1] + a[:, 1] ** SQ_E[1]) ** (SQ_E[0] / SQ_E[1]) + a[:, 2] ** SQ_E[0] - 1


SPATIAL = {
    "sphere": (lambda: shapes.Sphere(1.3), lambda P: np.linalg.norm(P, axis=-1) - 1.3),
    "ellipsoid": (lambda: shapes.Ellipsoid(RADII), lambda P: np.sum((P / RADII) ** 2, -1) - 1),
    "box_round": (lambda: shapes.Box(H, rounding=R_BOX), lambda P: _box_sdf(P, H, R_BOX)),
    "box": (lambda: shapes.Box(H), lambda P: _box_sdf(P, H, 0.0)),
    "superquadric": (lambda: shapes.Superquadric(SQ_R, SQ_E), _sq_F),
}
_SBUILT = {}


def spatial(name):
    if name not in _SBUILT:
        _SBUILT[name] = SPATIAL[name][0]()
    return _SBUILT[name]


def _special_u():
    """Poles, the u1 = 0 seam, the equator and directions through box edges and corners."""
    u = [[0.3, 0.0], [0.3, 1.0], [0.0, 0.5], [0.0, 0.0], [0.25, 0.5], [0.125, 0.5], [0.0, 0.25]]
    for d in (H, [H[0], H[1], 0.0], [H[0], 0.0, H[2]], [0.0, H[1], H[2]], H - R_BOX):
        d = np.asarray(d) / np.linalg.norm(d)
        u.append([np.mod(np.arctan2(d[1], d[0]) / 2 / np.pi, 1), np.arccos(d[2]) / np.pi])
    return np.array(u)


def _u_eval(shape, u):
    return _bnd(shape, u)


@pytest.mark.parametrize("name", list(SPATIAL))
def test_spatial_points_normals(name, rng):
    shape, F = spatial(name), SPATIAL[name][1]
    u = np.concatenate([rng.uniform(0, 1, (300, 2)), _special_u()])
    d = _all(shape, u)
    p, n, J = d["p"], d["n"], d["dp"]
    assert np.abs(F(p)).max() < 1e-12
    # the documented ray parametrisation: p along d(u)
    th, ph = np.pi * u[:, 1], 2 * np.pi * u[:, 0]
    d = np.c_[np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]
    np.testing.assert_allclose(np.cross(p, d), 0, atol=1e-12)
    assert np.all(np.sum(p * d, -1) > 0)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-13)
    assert np.abs(np.einsum("kij,ki->kj", J, n)).max() < 1e-10
    eps = 1e-4
    if name == "box":  # at a sharp edge the step along one face's normal stays on the other face
        assert np.all(F(p + eps * n) <= 1e-15) and np.mean(F(p + eps * n) < 0) > 0.9
    else:
        assert np.all(F(p + eps * n) < 0)
    assert np.all(F(p - eps * n) > 0)
    # the normal is the (normalised, negated) gradient of the implicit function where smooth
    if name != "box":
        G = np.stack([(F(p + 1e-6 * e) - F(p - 1e-6 * e)) / 2e-6 for e in np.eye(3)], -1)
        np.testing.assert_allclose(n, -G / np.linalg.norm(G, axis=-1, keepdims=True), atol=1e-7)


@pytest.mark.parametrize("name", list(SPATIAL))
def test_spatial_gradients(name, rng):
    shape = spatial(name)
    u = rng.uniform(0.05, 0.95, (10, 2))
    h = 1e-6
    d = _all(shape, u)
    for which, key in ((0, "dp"), (1, "dn")):
        J = d[key]
        for j in range(2):
            e = np.zeros(2)
            e[j] = h
            fd = (_bnd(shape, u + e)[which] - _bnd(shape, u - e)[which]) / (2 * h)
            np.testing.assert_allclose(J[..., j], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))
    # no NaN at poles, seams, box edges and corners (first and second derivatives)
    np.testing.assert_allclose(d["dn_rev"], d["dn"], atol=1e-12)
    for key, x in _all(shape, _special_u()).items():
        assert np.all(np.isfinite(x)), key


@pytest.mark.parametrize("name", list(SPATIAL))
def test_spatial_wrap_vmap_sample(name, rng):
    shape = spatial(name)
    u = rng.uniform(-3, 3, (1000, 2))
    w = np.asarray(shape.wrap(u))
    assert w[:, 0].min() >= 0 and w[:, 0].max() < 1 and w[:, 1].min() >= 0 and w[:, 1].max() <= 1
    p, n = _bnd(shape, u)
    pw, nw = _u_eval(shape, w)
    np.testing.assert_allclose(np.asarray(p), pw, atol=1e-12)
    np.testing.assert_allclose(np.asarray(n), nw, atol=1e-9)
    one = jax.jit(shape.boundary)
    loop = np.stack([np.asarray(one(x)[0]) for x in u])
    np.testing.assert_allclose(np.asarray(p), loop, atol=1e-14)
    cloud = np.asarray(shape.sample_boundary(500))
    assert cloud.shape == (500, 3) and np.abs(SPATIAL[name][1](cloud)).max() < 1e-12
    c = shape.contacts(u[:4], mu=0.4, model="soft", torsion=0.01)
    assert c.model == "soft" and c.points.shape == (4, 3)
    np.testing.assert_allclose(np.asarray(c.normals), np.asarray(n[:4]), atol=1e-15)


def _ellipsoid_area(a, b, c, th0=np.pi):
    """Area of the ellipsoid cap 0 <= theta <= th0 in the standard parametrisation (scipy quad
    in theta; the periodic phi integral by the trapezoid rule, spectrally accurate)."""
    ph = 2 * np.pi * np.arange(256) / 256

    def ring(th):
        xt = np.stack(
            [a * np.cos(th) * np.cos(ph), b * np.cos(th) * np.sin(ph), -c * np.sin(th) + 0 * ph], -1
        )
        xp = np.stack([-a * np.sin(th) * np.sin(ph), b * np.sin(th) * np.cos(ph), 0 * ph], -1)
        return np.linalg.norm(np.cross(xt, xp), axis=-1).mean() * 2 * np.pi

    return scipy.integrate.quad(ring, 0, th0, epsabs=1e-11, epsrel=1e-11, limit=200)[0]


def test_random_params_area_uniform(key):
    k = 100_000
    # ellipsoid: fraction of samples above z = 1.5 vs the exact cap area fraction
    e = spatial("ellipsoid")
    u = jax.jit(e.random_params, static_argnums=1)(key, k)
    z = np.asarray(jax.jit(jax.vmap(e.boundary))(u)[0])[:, 2]
    a, b, c = RADII
    frac = _ellipsoid_area(a, b, c, np.arccos(1.5 / c)) / _ellipsoid_area(a, b, c)
    assert abs(np.mean(z > 1.5) - frac) < 5e-3  # sampling sd ~1.1e-3
    # rounded box: fraction on the +z face vs closed-form Minkowski-sum areas
    box = spatial("box_round")
    ub = jax.jit(box.random_params, static_argnums=1)(key, k)
    n = np.asarray(jax.jit(jax.vmap(box.boundary))(ub)[1])
    bx, by, bz = H - R_BOX
    area = 8 * (bx * by + by * bz + bz * bx) + 4 * np.pi * R_BOX * (bx + by + bz)
    area += 4 * np.pi * R_BOX**2
    frac = 4 * bx * by / area
    assert abs(np.mean(n[:, 2] < -1 + 1e-12) - frac) < 5e-3
    # sphere: exactly uniform -> z uniform on [-r, r] (Archimedes)
    sph = spatial("sphere")
    zs = np.sort(_bnd(sph, sph.random_params(key, 2000))[0][:, 2])
    ks = np.abs((zs / 1.3 + 1) / 2 - (np.arange(2000) + 0.5) / 2000).max()
    assert ks < 0.04  # KS 1 % critical value 1.63 / sqrt(2000)


@pytest.mark.parametrize("m", [3, 8, 257])
def test_periodic_spline_matches_scipy(m, rng):
    """The arc-length table's numpy periodic spline (FFT on the circulant system) is scipy's
    ``CubicSpline(..., bc_type="periodic")`` on uniform knots."""
    from scipy.interpolate import CubicSpline

    from robustgrasp.shapes._planar import _periodic_spline

    y = rng.normal(size=m + 1)
    y[-1] = y[0]
    ref = CubicSpline(np.arange(m + 1) / m, y, bc_type="periodic").c.T
    np.testing.assert_allclose(_periodic_spline(y), ref, rtol=1e-10, atol=1e-10 * m ** 3)


def test_inverse_arc_length_by_newton_on_hermite():
    """t(s) on a closed curve with a known arc length: x = t + 0.1 sin(2 pi t) / (2 pi) has
    L(t) = x, so the inverse must solve x(t) = s to round-off."""
    from robustgrasp.shapes._planar import _inverse_arc

    n = 64
    t = np.arange(n + 1) / n
    L = t + 0.1 * np.sin(2 * np.pi * t) / (2 * np.pi)
    dL = 1 + 0.1 * np.cos(2 * np.pi * t)
    s = np.linspace(0, 1, 1001)
    tt = _inverse_arc(L, dL, s)
    x = tt + 0.1 * np.sin(2 * np.pi * tt) / (2 * np.pi)
    assert np.max(np.abs(x - s)) < 1e-8  # the Hermite interpolant's error at h = 1/64: 4e-9
