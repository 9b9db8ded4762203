"""Force closure, form closure and grasp quality: the premise of Lemma 5.1 and the field's metrics.

Units and references. Forces in newtons; wrenches (f, tau) with the torque about the *object
origin* (the frame the contact points are given in), as in :func:`robustgrasp.grasp_matrix`.
Closure tests and the task-wrench quality do not depend on how torque is scaled (they only ask
whether some wrench is reachable). The Ferrari-Canny epsilon metric does: its wrench coordinates
are (f, tau / length_scale), both in newtons, with ``length_scale`` [m] a characteristic length of
the object (GraspIt! uses the largest distance from the centre of mass); the default 1 m keeps
tau in N m unchanged.

Friction cones. Planar point contacts are exact: the cone {|f_t| <= mu f_n} has the two edges
n +- mu t. Spatial Coulomb cones are not polyhedral; the polyhedral routes use the *inscribed*
pyramid with ``facets`` = p facets, the one convention of the whole library (closure, preload
LP, certificate): outward facet normals at angles phi_j = 2 pi j / p in the (t1, t2) plane,
cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi / p) f_n, and edges (rays) on the Coulomb cone at
th_j = 2 pi (j + 1/2) / p, n + mu (cos th_j t1 + sin th_j t2). It is conservative (a closure it
certifies is real). :func:`force_closure` with ``cone="exact"`` is exact: it brackets the
Coulomb margin between the inscribed pyramid and the circumscribed one (the same facet normals,
offset mu instead of mu cos(pi / p)) and refines p until the sign is decided. Soft fingers
add the torsion edges +- gamma (torque about n, limit |tau_n| <= gamma f_n).

The closure margin (Lemma 5.1's premise: "the grasping forces lie in the interior of the friction
cones"). For an equilibrium preload f (Gbar f = 0) normalised to a mean normal force of 1
(sum_i f_i^n = k), let t be the largest normal force that *every* contact could lose and still lie
in its cone: f_i - t e_n in FC_i for all i. The margin is the largest such t over all equilibrium
preloads (an LP), a number <= 1 in units of the mean normal preload. Then

    force closure  <=>  rank [contact wrench edges] = r  and  margin > 0,

because a grasp is force closure iff Gbar restricted to the cones' span is onto and some
equilibrium lies in the relative interior of the cones (the convex-analysis fact the proof of
Lemma 5.1 cites; Mason's theorem (6) is the frictionless case), and e_n is in that relative
interior (mu = 0 and gamma = 0 are handled by the same rule: the tangential / torsional forces are
then forced to zero). The maximising preload is returned: it is a valid f(q0) for Lemma 5.1, with
s_i = |f_i^t| / (mu f_i^n) < 1.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import jax.numpy as jnp
import numpy as np

from . import cones
from ._contacts import Contacts
from ._friction import cone_edges, local_rows
from ._grasp import grasp_matrix
from ._numerics import contact_length, feas_tol
from ._status import ClosureStatus
from ._typing import Wrenches, WrenchesLike
from ._wrenches import WrenchSet

__all__ = [
    "ClosureResult",
    "contact_screws",
    "friction_edges",
    "contact_wrench_edges",
    "contact_wrench_cone",
    "force_closure",
    "form_closure",
    "epsilon_metric",
    "task_wrench_quality",
]

#: largest point set handed to qhull for the L-inf Minkowski sum (6-D hulls of ~6000 points
#: already take ~10 s and have ~4e5 facets)
_MAX_MINKOWSKI = 10_000
#: pyramid sizes tried by force_closure(cone="exact") before giving up (status UNDECIDED)
_COULOMB_FACETS = (8, 32, 128, 512, 2048)


# ----------------------------------------------------------------------------- wrenches
def contact_screws(contacts: Contacts) -> Wrenches:
    """Contact screws of frictionless contacts: the unit normal wrench (n_i, p_i x n_i).

    Mason's frictionless contact is the ray pos(w_i) in wrench space. Jit/vmap-able.

    Args:
        contacts: k contacts (any model; only points and inward normals are used).

    Returns:
        (k, 3) planar (n_x, n_y, p x n) or (k, 6) spatial (n, p x n); torque about the origin.

    Examples:
        >>> c = rg.Contacts.planar([[0.0, 1.0]], [[1.0, 0.0]], check_rank=False)
        >>> rg.contact_screws(c).tolist()       # n = e_x at p = (0, 1): torque p x n = -1
        [[1.0, 0.0, -1.0]]
    """
    if not isinstance(contacts, Contacts):
        raise ValueError(f"contacts: expected a robustgrasp.Contacts, got "
                         f"{type(contacts).__name__}")
    p, n = contacts.points, contacts.normals
    if contacts.dim == 2:
        tau = p[..., 0] * n[..., 1] - p[..., 1] * n[..., 0]
        return jnp.concatenate([n, tau[..., None]], axis=-1)
    return jnp.concatenate([n, jnp.cross(p, n)], axis=-1)


def _check_facets(n_facets: int) -> int:
    if isinstance(n_facets, (bool, np.bool_)) or not isinstance(n_facets, (int, np.integer)) \
            or n_facets < 3:
        raise ValueError(
            f"facets: a friction pyramid needs an integer >= 3 edges, got {n_facets!r}"
        )
    return int(n_facets)


def _facets(facets, n_facets):
    """``facets``, or the older keyword ``n_facets`` (an alias; both given must agree)."""
    if n_facets is None:
        return facets
    if facets not in (8, n_facets):
        raise ValueError(f"facets: given twice, facets={facets!r} and n_facets={n_facets!r}")
    return n_facets


def _cone_arg(cone):
    """The spatial cone model: "pyramid" or "exact" ("coulomb" is an older alias of "exact")."""
    if cone == "coulomb":
        return "exact"
    if cone not in ("pyramid", "exact"):
        raise ValueError(f"cone: expected 'exact' or 'pyramid', got {cone!r}")
    return cone


def friction_edges(contacts: Contacts, n_facets: int = 8) -> np.ndarray:
    """Edges of each contact's (polyhedral) friction cone at unit normal force.

    In each contact's own force coordinates (``contacts.coords``): planar point (t, n):
    (-mu, 1), (mu, 1) (exact); frictionless: (1,); spatial point (t1, t2, n): the inscribed
    pyramid's edges (mu cos th_j, mu sin th_j, 1), th_j = 2 pi (j + 1/2) / p (its facet normals
    are at 2 pi j / p, module docstring); soft finger: each pyramid edge with tau = +- gamma.

    Returns:
        (k, m, c) numpy array, m edges per contact, c coordinates, every edge with f_n = 1.
    """
    contacts = _check_contacts(contacts)
    if contacts.model != "frictionless" and contacts.dim == 3:
        _check_facets(n_facets)
    return cone_edges(contacts, n_facets)


def _gbar_blocks(contacts: Contacts) -> np.ndarray:
    """Gbar split per contact: (k, r, c) numpy."""
    g = np.asarray(grasp_matrix(contacts), dtype=np.float64)
    c = len(contacts.coords)
    return np.transpose(g.reshape(g.shape[0], contacts.k, c), (1, 0, 2))


def _scale_rows(r: int, length_scale: float) -> np.ndarray:
    """Row scales dividing the torque rows (tau planar, tau_x..tau_z spatial) by length_scale."""
    try:
        length_scale = float(length_scale)
    except (TypeError, ValueError):
        raise ValueError(f"length_scale: expected a positive length [m], got {length_scale!r}"
                         ) from None
    if not (np.isfinite(length_scale) and length_scale > 0):
        raise ValueError(f"length_scale: expected a positive length [m], got {length_scale}")
    s = np.ones(r)
    s[2 if r == 3 else 3 :] = 1.0 / length_scale  # planar (f_x, f_y, tau): only tau
    return s


def contact_wrench_edges(
    contacts: Contacts, facets: int = 8, length_scale: float = 1.0, *, n_facets: int | None = None
) -> np.ndarray:
    """Wrenches of the friction-cone edges (unit normal force), (k, m, r) numpy.

    Edge j of contact i maps to Gbar_i e_ij = (f, p x f) with f its force in the object frame
    (or (0, n) for the torsion part); torques divided by ``length_scale``. ``facets`` is the
    spatial pyramid's size p (``n_facets`` is an older alias).
    """
    e = friction_edges(contacts, _facets(facets, n_facets))
    w = np.einsum("krc,kmc->kmr", _gbar_blocks(contacts), e)
    return w * _scale_rows(contacts.wrench_dim, length_scale)


def contact_wrench_cone(
    contacts: Contacts, facets: int = 8, length_scale: float = 1.0, *, n_facets: int | None = None
) -> cones.Cone:
    """The grasp's wrench cone G(FC) = pos{contact wrench edges} (Dellaert's F_B), a Cone.

    Exact for planar and frictionless contacts; the inscribed pyramid (conservative) for spatial
    friction. ``wrench_cone.is_whole_space`` is force closure for that cone model.

    Examples:
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> K = rg.contact_wrench_cone(c)      # two edges per planar contact
        >>> K, K.is_whole_space
        (Cone(form='edges', dim=3, m=4), True)
    """
    w = contact_wrench_edges(contacts, _facets(facets, n_facets), length_scale)
    return cones.pos(w.reshape(-1, w.shape[-1]))


# ----------------------------------------------------------------------------- closure LP
@dataclasses.dataclass(frozen=True)
class ClosureResult:
    """The answer of :func:`force_closure` / :func:`form_closure`.

    Attributes:
        closed: True iff the grasp is force (form) closure for the chosen cone model.
        margin: the closure margin (module docstring): largest normal force, as a fraction of the
            mean normal preload, every contact can lose in the best equilibrium preload. > 0 iff
            closed (given full rank). -inf if no equilibrium with positive total normal force
            exists. For ``cone="exact"`` a lower bound (inscribed pyramid).
        margin_upper: an upper bound on the margin (= margin except for ``cone="exact"``).
        preload: (D,) the maximising equilibrium preload f(q0) (Gbar f = 0, sum f_n = k), in
            Gbar's coordinate order; NaN if none exists.
        rank: rank of the contact wrench edges (r needed).
        cone: cone model used: "planar", "frictionless", "pyramid(p)" or "exact(p)" (the
            exact spatial cone, bracketed with pyramids of p facets).
        status: a :class:`robustgrasp.ClosureStatus` (str-valued: compares equal to
            ``"decided"`` / ``"undecided"``): UNDECIDED only for ``cone="exact"`` when the
            bracket still straddles 0 at the largest pyramid tried; ``closed`` is then the
            conservative False.
        tol: the tolerance on the margin and the relative rank tolerance.
        message: (property) the status's sentence.

    Examples:
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> r = rg.force_closure(c)          # two fingers, mu = 0.5: closed
        >>> bool(r), r.status == "decided", r.cone, r.rank
        (True, True, 'planar', 3)
        >>> round(r.margin, 6)               # every finger can lose its whole preload
        1.0
    """

    closed: bool
    margin: float
    margin_upper: float
    preload: np.ndarray
    rank: int
    cone: str
    status: ClosureStatus
    tol: float

    def __bool__(self) -> bool:
        return self.closed

    @property
    def message(self) -> str:
        """A readable sentence for ``status``."""
        return ClosureStatus(self.status).message


def _cone_rows(contacts: Contacts, n_facets: int, outer: bool) -> list[np.ndarray]:
    """Per contact, rows H (h, c) with FC_i = {f : H f >= 0}; the first row is always e_n."""
    if contacts.model != "frictionless" and contacts.dim == 3:
        _check_facets(n_facets)
    H = local_rows(contacts.dim, contacts.model, np.asarray(contacts.mu, float),
                   np.asarray(contacts.torsion, float), cone="pyramid", facets=n_facets,
                   normal="first", outer=outer, xp=np)
    return list(H)


def _margin_lp(gbar: np.ndarray, rows: list[np.ndarray], n_index: np.ndarray):
    """max t s.t. Gbar f = 0, sum f_n = k, H_i (f_i - t e_n) >= 0. Returns (t, f)."""
    import scipy.optimize

    r, big_d = gbar.shape
    k = len(rows)
    c = big_d // k
    n_loc = int(n_index[0] % c) if k else 0
    a_ub, b_ub = [], []
    for i, h in enumerate(rows):
        blk = np.zeros((h.shape[0], big_d + 1))
        blk[:, i * c : (i + 1) * c] = -h
        blk[:, -1] = h[:, n_loc]  # -H f + t H e_n <= 0
        a_ub.append(blk)
        b_ub.append(np.zeros(h.shape[0]))
    a_eq = np.zeros((r + 1, big_d + 1))
    a_eq[:r, :big_d] = gbar
    a_eq[r, n_index] = 1.0
    b_eq = np.zeros(r + 1)
    b_eq[r] = k
    cost = np.zeros(big_d + 1)
    cost[-1] = -1.0
    res = scipy.optimize.linprog(
        cost,
        A_ub=np.vstack(a_ub),
        b_ub=np.concatenate(b_ub),
        A_eq=a_eq,
        b_eq=b_eq,
        bounds=[(None, None)] * (big_d + 1),
        method="highs",
    )
    if res.status == 2:  # infeasible: no equilibrium with positive total normal force
        return -math.inf, np.full(big_d, np.nan)
    if res.status != 0:
        raise RuntimeError(f"closure LP failed: {res.message}")
    return float(res.x[-1]), res.x[:big_d]


def _rank(w: np.ndarray, tol: float) -> int:
    w = w.reshape(-1, w.shape[-1])
    s = np.linalg.svd(w, compute_uv=False)
    return int(np.sum(s > tol * s[0])) if s.size and s[0] > 0 else 0


def _char_length(contacts: Contacts) -> float:
    """Largest contact distance from the origin [m] (1 if all are at the origin): the length
    that nondimensionalises torques everywhere (:func:`robustgrasp._numerics.contact_length`)."""
    return float(contact_length(np.asarray(contacts.points, np.float64), np))


def _check_tol(tol):
    if tol is None:
        return feas_tol(np.float64)
    try:
        t = float(tol)
    except (TypeError, ValueError):
        raise ValueError(f"tol: expected a small positive number, got {tol!r}") from None
    if not (math.isfinite(t) and 0 < t < 1):
        raise ValueError(f"tol: expected a number in (0, 1), got {tol!r}")
    return t


def _check_contacts(contacts) -> Contacts:
    if not isinstance(contacts, Contacts):
        raise ValueError(
            f"contacts: expected a robustgrasp.Contacts, got {type(contacts).__name__}"
        )
    if contacts.points.ndim != 2:
        raise ValueError(
            f"contacts: one grasp expected (points (k, d)), got points {contacts.points.shape}"
        )
    return contacts


def force_closure(
    contacts: Contacts,
    *,
    cone: Literal["pyramid", "exact"] = "pyramid",
    facets: int = 8,
    tol: float | None = None,
    n_facets: int | None = None,
) -> ClosureResult:
    """Is the grasp force closure, and how deep inside the cones can an equilibrium preload sit?

    Exact (module docstring): closure <=> rank r and margin > tol. Lemma 5.1's premise is
    ``result.closed``; ``result.preload`` is a preload strictly inside the cones.

    Args:
        contacts: one grasp (planar or spatial, any model).
        cone: spatial friction model: "pyramid" (inscribed pyramid with ``facets`` edges,
            conservative) or "exact" (the Coulomb cone, by bracketing; ``"coulomb"`` is accepted
            as an older alias). Ignored for planar and frictionless contacts (exact).
        facets: pyramid edges p >= 3 (the starting p for "exact").
        tol: margin threshold and relative rank tolerance; default feas_tol(float64) = 1.5e-8.
        n_facets: older alias of ``facets``.

    Returns:
        :class:`ClosureResult`.

    Examples:
        >>> sq = [[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]      # four fingers on a cube
        >>> c = rg.Contacts.spatial(sq, -np.array(sq), mu=0.5)
        >>> rg.force_closure(c).closed, rg.force_closure(c.replace(mu=np.zeros(4))).closed
        (True, False)
        >>> r = rg.force_closure(c, cone="exact")
        >>> r.cone, r.status == "decided", r.margin <= r.margin_upper
        ('exact(8)', True, True)
    """
    contacts = _check_contacts(contacts)
    tol = _check_tol(tol)
    cone = _cone_arg(cone)
    n_facets = _facets(facets, n_facets)
    gbar = np.asarray(grasp_matrix(contacts), dtype=np.float64)
    # scale torques by a characteristic length so the rank test is unit-free
    ell = _char_length(contacts)
    r = contacts.wrench_dim
    w = contact_wrench_edges(contacts, n_facets, length_scale=ell)
    rank = _rank(w, tol)
    n_index = contacts.normal_index
    polyhedral = contacts.dim == 2 or contacts.model == "frictionless" or cone == "pyramid"
    if polyhedral:
        label = (
            "frictionless"
            if contacts.model == "frictionless"
            else "planar"
            if contacts.dim == 2
            else f"pyramid({_check_facets(n_facets)})"
        )
        t, f = _margin_lp(gbar, _cone_rows(contacts, n_facets, False), n_index)
        return ClosureResult(rank == r and t > tol, t, t, f, rank, label, ClosureStatus.DECIDED,
                             tol)
    p0 = _check_facets(n_facets)
    for p in (p0,) + tuple(q for q in _COULOMB_FACETS if q > p0):
        lo, f = _margin_lp(gbar, _cone_rows(contacts, p, False), n_index)
        hi, _ = _margin_lp(gbar, _cone_rows(contacts, p, True), n_index)
        if rank < r or lo > tol or hi <= tol:
            closed = rank == r and lo > tol
            return ClosureResult(closed, lo, hi, f, rank, f"exact({p})", ClosureStatus.DECIDED, tol)
    return ClosureResult(False, lo, hi, f, rank, f"exact({p})", ClosureStatus.UNDECIDED, tol)


def form_closure(contacts: Contacts, *, tol: float | None = None) -> ClosureResult:
    """First-order form closure: force closure with the contacts taken frictionless.

    pos{contact screws} = R^r (Mason): needs at least r + 1 contacts, 4 planar and 7 spatial;
    fewer always give ``closed=False``. Only points and normals of ``contacts`` are used (any
    model). The margin is the closure margin of the frictionless grasp: the largest normal force
    every contact can lose, per unit mean normal preload.

    Examples:
        >>> tri = np.array([[1.0, 0.0], [-0.5, 0.75 ** 0.5], [-0.5, -(0.75 ** 0.5)]])
        >>> c = rg.Contacts.planar(tri, -tri, mu=0.3)   # three fingers pointing at the centre
        >>> rg.form_closure(c).closed, rg.force_closure(c).closed   # frictionless: it spins
        (False, True)
    """
    contacts = _check_contacts(contacts)
    tol = _check_tol(tol)
    w = np.asarray(contact_screws(contacts), dtype=np.float64)  # (k, r)
    r, k = contacts.wrench_dim, contacts.k
    rank = _rank(w * _scale_rows(r, _char_length(contacts)), tol)
    t, f = _margin_lp(w.T, [np.array([[1.0]])] * k, np.arange(k))
    return ClosureResult(rank == r and t > tol, t, t, f, rank, "frictionless",
                         ClosureStatus.DECIDED, tol)


# ----------------------------------------------------------------------------- quality
def _hull_vertices(points: np.ndarray) -> np.ndarray:
    import scipy.spatial

    try:
        return points[scipy.spatial.ConvexHull(points).vertices]
    except scipy.spatial.QhullError:
        return points  # lower-dimensional: keep all (the caller checks the rank)


def wrench_set(
    contacts: Contacts, norm: str = "linf", n_facets: int = 8, length_scale: float = 1.0
) -> np.ndarray:
    """Points whose convex hull is the Ferrari-Canny wrench set, (N, r) numpy.

    With every contact's normal force at most 1 ("linf"): the Minkowski sum over contacts of
    conv({0} u {w_ij}); with the *sum* of normal forces at most 1 ("l1"): conv({0} u all w_ij).
    The Minkowski sum is accumulated contact by contact and reduced to hull vertices each time.
    """
    w = contact_wrench_edges(contacts, n_facets, length_scale)
    r = w.shape[-1]
    if norm == "l1":
        return np.vstack([np.zeros((1, r)), w.reshape(-1, r)])
    if norm != "linf":
        raise ValueError(f"norm: expected 'linf' or 'l1', got {norm!r}")
    acc = np.zeros((1, r))
    full = _rank(w, 1e-9) == r
    for wi in w:
        opts = np.vstack([np.zeros((1, r)), wi])
        if acc.shape[0] * opts.shape[0] > _MAX_MINKOWSKI:
            raise ValueError(
                f"norm: the L-inf Minkowski sum needs a hull of {acc.shape[0] * opts.shape[0]} "
                f"points in {r}-D (limit {_MAX_MINKOWSKI}); use norm='l1' or fewer n_facets"
            )
        acc = (acc[:, None, :] + opts[None, :, :]).reshape(-1, r)
        if full and _rank(acc, 1e-9) == r:
            acc = _hull_vertices(acc)
    return acc


def epsilon_metric(
    contacts: Contacts,
    norm: Literal["linf", "l1"] = "linf",
    facets: int = 8,
    length_scale: float = 1.0,
    *,
    n_facets: int | None = None,
) -> float:
    """Ferrari-Canny epsilon: radius of the largest origin-centred ball in the wrench set.

    The wrench set is that of :func:`wrench_set` (contact normal forces <= 1 each for "linf",
    in sum for "l1"; the origin belongs to it), so epsilon = min over the hull's facets of their
    distance to the origin, >= 0, and 0 iff the grasp is not force closure (for this cone model).
    Wrench coordinates (f [N], tau / length_scale [N]).

    Args:
        contacts: one grasp.
        norm: "linf" (GraspIt!'s Q_inf-style per-contact limit) or "l1" (the classic Q_1).
        facets: pyramid edges for spatial friction (inscribed, conservative).
        length_scale: characteristic length [m] dividing torques.
        n_facets: older alias of ``facets``.

    Returns:
        epsilon in newtons (for unit normal forces).

    Cost: exact facet enumeration (qhull). "l1" is cheap (a hull of k m + 1 points). "linf" is a
    Minkowski sum whose facet count explodes in 6-D: measured here, spatial k = 4 with p = 8
    takes ~15 s (4e5 facets), k = 5 with p = 4 ~6 s; inputs needing more than 10 000 hull
    points raise ValueError. Planar grasps are milliseconds either way.

    Examples:
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> round(rg.epsilon_metric(c, "l1"), 6)     # Q_1 of two opposed fingers, mu = 0.5
        0.333333
        >>> rg.epsilon_metric(c.replace(mu=np.zeros(2)), "l1")   # not force closure
        0.0
    """
    import scipy.spatial

    contacts = _check_contacts(contacts)
    pts = wrench_set(contacts, norm, _facets(facets, n_facets), length_scale)
    r = pts.shape[-1]
    if _rank(pts, 1e-9) < r:
        return 0.0
    try:
        hull = scipy.spatial.ConvexHull(pts)
    except scipy.spatial.QhullError:
        return 0.0
    return float(max(0.0, np.min(-hull.equations[:, -1])))


def task_wrench_quality(
    contacts: Contacts,
    wrenches: WrenchSet | WrenchesLike | None = None,
    norm: Literal["linf", "l1"] = "linf",
    facets: int = 8,
    *,
    wrench_vertices: WrenchesLike | None = None,
    n_facets: int | None = None,
) -> float:
    """Largest scale t such that every wrench of t W is resisted with bounded normal forces.

    W is a polytope of external wrenches (f, tau about the object origin). The contacts must
    supply -t w with forces in their friction cones and normal forces f_i^n <= 1 each ("linf")
    or sum_i f_i^n <= 1 ("l1"). The feasible set is convex and contains the origin, so checking
    the vertices is exact: t* = min_j max{t : t w_j resisted}, one LP per vertex. Spatial
    friction uses the inscribed pyramid (conservative: a lower bound).

    Args:
        contacts: one grasp.
        wrenches: W, a polytope :class:`robustgrasp.WrenchSet`, or its vertices as an (m, r)
            array (or one (r,) wrench). An ellipsoid has no vertices: ValueError.
        norm: "linf" (every normal force <= 1) or "l1" (their sum <= 1).
        facets: pyramid edges p >= 3 for spatial friction.
        wrench_vertices: older keyword for ``wrenches`` given as vertices.
        n_facets: older alias of ``facets``.

    Returns:
        t* >= 0 [unit normal force per unit of W]; 0 if some vertex direction cannot be resisted.

    Examples:
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> W = rg.WrenchSet.box([0.0, -1.0, 0.0], [0.0, 1.0, 0.0])   # +-1 N along y
        >>> rg.task_wrench_quality(c, W)   # each finger carries mu f_n = 0.5 N: t* = 2 mu
        1.0
    """
    import scipy.optimize

    contacts = _check_contacts(contacts)
    if norm not in ("linf", "l1"):
        raise ValueError(f"norm: expected 'linf' or 'l1', got {norm!r}")
    if wrench_vertices is not None:
        if wrenches is not None:
            raise ValueError("wrenches: given twice (wrenches and wrench_vertices)")
        wrenches = wrench_vertices
    if wrenches is None:
        raise ValueError("wrenches: missing; pass a WrenchSet or an (m, r) array of vertices")
    r = contacts.wrench_dim
    if isinstance(wrenches, WrenchSet):
        wrenches = np.asarray(wrenches.require_vertices(), np.float64)
    try:
        wv = np.asarray(wrenches, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"wrenches: expected a WrenchSet or an (m, {r}) array of vertices "
                         f"({e})") from None
    if wv.ndim == 1:
        wv = wv[None]
    if wv.ndim != 2 or wv.shape[1] != r:
        raise ValueError(f"wrenches: expected vertices of shape (m, {r}), got {wv.shape}")
    if not np.all(np.isfinite(wv)):
        raise ValueError("wrenches: contains NaN or inf")
    nz = np.linalg.norm(wv, axis=1) > 0
    if not np.any(nz):
        raise ValueError("wrenches: all wrenches are zero; the scale is unbounded")
    e = contact_wrench_edges(contacts, _facets(facets, n_facets))  # (k, m_e, r)
    k, me, _ = e.shape
    a_eq_w = e.reshape(-1, r).T  # (r, k me)
    if norm == "linf":
        a_ub = np.kron(np.eye(k), np.ones((1, me)))
        b_ub = np.ones(k)
    else:
        a_ub = np.ones((1, k * me))
        b_ub = np.ones(1)
    a_ub = np.hstack([a_ub, np.zeros((a_ub.shape[0], 1))])
    cost = np.zeros(k * me + 1)
    cost[-1] = -1.0
    best = math.inf
    for w in wv[nz]:
        # sum lambda_ij w_ij + t w = 0
        a_eq = np.hstack([a_eq_w, w[:, None]])
        res = scipy.optimize.linprog(
            cost,
            A_ub=a_ub,
            b_ub=b_ub,
            A_eq=a_eq,
            b_eq=np.zeros(r),
            bounds=[(0, None)] * (k * me) + [(0, None)],
            method="highs",
        )
        if res.status != 0:
            raise RuntimeError(f"task-wrench LP failed: {res.message}")
        best = min(best, float(res.x[-1]))
    return best
