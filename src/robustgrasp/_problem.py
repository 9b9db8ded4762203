"""The robust preload problem: one record of what is solved, validated in one place.

The problem (Lemma 5.1 made exact): given contacts with inward normals and friction
coefficients, a convex wrench set W, a stiffness ratio kappa (math.inf: the paper's bound), an
objective over the normal preloads and a friction-cone model,

    min objective(f0)  s.t.  G-bar f0 = 0,  f0 + b in FC  for every bound point b at every w in W.

Writing each cone as rows C_l f >= 0 (planar Coulomb cones exactly; spatial cones by the
inscribed ``facets``-pyramid, facet normals at phi_j = 2 pi j / p,
cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi / p) f_n, or exactly by cutting planes), every
row becomes the robust row C_l f0 >= c_l with c_l = max_n h_W(-A_n^T C_l^T), A_n the bound maps
(basic solutions -G_S^{-1} at kappa = inf, the 2^D - 1 stiffness corners at finite kappa).

:class:`PreloadProblem` holds the options; the solvers of :mod:`robustgrasp._solvers` solve it
(one grasp or a leading batch axis). :func:`highs_lp` is the float64 numpy form of the LP data
(rows, offsets, equality, objective) used by the HiGHS solver.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._bound import _check_ratio
from ._contacts import Contacts
from ._wrenches import WrenchSet

__all__ = ["PreloadProblem"]


def _check_bool(x, name):
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    raise ValueError(f"{name}: expected True or False, got {x!r}")


@dataclasses.dataclass(frozen=True)
class PreloadProblem:
    """The options of one robust-preload problem (static, hashable), validated on construction.

    Attributes:
        stiffness_ratio: kappa >= 1 (math.inf: the paper's bound).
        objective: ``"max"`` (largest normal preload) or ``"sum"`` of the normal preloads [N].
        cone: spatial cones ``"exact"`` (Coulomb, an SOCP) or ``"pyramid"`` (inscribed
            ``facets``-pyramid, an LP, conservative); planar cones are always exact.
        facets: pyramid facets p >= 3.
        include_unloaded: also require the preload alone (w = 0) in the cones.

    Examples:
        >>> import robustgrasp as rg
        >>> from robustgrasp._problem import PreloadProblem
        >>> PreloadProblem(stiffness_ratio=10.0).objective
        'max'
    """

    stiffness_ratio: float = math.inf
    objective: str = "max"
    cone: str = "exact"
    facets: int = 8
    include_unloaded: bool = True

    def __post_init__(self):
        if self.objective not in ("sum", "max"):
            raise ValueError(f"objective: expected 'sum' or 'max', got {self.objective!r}")
        if self.cone not in ("exact", "pyramid"):
            raise ValueError(f"cone: expected 'exact' or 'pyramid', got {self.cone!r}")
        f = self.facets
        if isinstance(f, (bool, np.bool_)) or not isinstance(f, (int, np.integer)) or f < 3:
            raise ValueError(f"facets: expected an int >= 3, got {f!r}")
        object.__setattr__(self, "facets", int(f))
        object.__setattr__(self, "stiffness_ratio", _check_ratio(self.stiffness_ratio))
        object.__setattr__(self, "include_unloaded",
                           _check_bool(self.include_unloaded, "include_unloaded"))


def check_inputs(contacts, wrenches):
    """(batched: bool) after checking ``contacts`` and ``wrenches`` fit each other."""
    if not isinstance(contacts, Contacts):
        raise ValueError(f"contacts: expected a robustgrasp.Contacts, got "
                         f"{type(contacts).__name__}")
    if not isinstance(wrenches, WrenchSet):
        raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got "
                         f"{type(wrenches).__name__}")
    nd = contacts.points.ndim
    if nd not in (2, 3):
        raise ValueError(f"contacts: expected points (k, d) or a batch (B, k, d), got shape "
                         f"{contacts.points.shape}")
    if wrenches.dim != contacts.wrench_dim:
        raise ValueError(f"wrenches: dimension {wrenches.dim} does not match the contacts' "
                         f"wrench dimension {contacts.wrench_dim}")
    return nd == 3


def highs_lp(contacts: Contacts, wrenches: WrenchSet, problem: PreloadProblem, normal_rows):
    """The preload LP in float64 numpy for scipy's ``linprog`` (pyramid rows for spatial cones).

    Returns None when G-bar has no full-rank support, else a dict with ``c`` (objective),
    ``A_ub``, ``b_ub``, ``A_eq``, ``b_eq`` over the variables (f0 (D,)[, t]), the unit cone rows
    ``C`` (L, D) and offsets ``off`` (L,) [N], the load scale ``load`` [N] (max |Delta f| over
    the bound points) and the normal indices ``ni``.
    """
    from ._certify import numpy_bound_maps, numpy_grasp_matrix
    from ._friction import cone_rows
    from ._numerics import contact_length, lower_precision, singular_tol

    G = numpy_grasp_matrix(contacts)
    r, D = G.shape
    # singular supports judged on the nondimensional G-bar at the input's precision
    Lc = float(contact_length(np.asarray(contacts.points, np.float64), np))
    stol = singular_tol(lower_precision(contacts.precision, contacts.points.dtype))
    A, _, _ = numpy_bound_maps(G, problem.stiffness_ratio, stol, Lc)
    if A.shape[0] == 0:
        return None
    C, _ = cone_rows(contacts, "pyramid", problem.facets, normal_rows, xp=np)
    nrm = np.linalg.norm(C, axis=1, keepdims=True)
    C = C / np.where(nrm > 0, nrm, 1.0)
    if wrenches.is_polytope:
        V = np.asarray(wrenches.vertices, np.float64)
        pts = np.einsum("ndr,jr->njd", A, V).reshape(-1, D)
        off = np.max(-(pts @ C.T), axis=0)
        load = float(np.max(np.abs(pts))) if pts.size else 0.0
    else:
        cen = np.asarray(wrenches.center, np.float64)
        Lm = np.asarray(wrenches.shape, np.float64)
        dirs = -np.einsum("ndr,ld->nlr", A, C)
        off = np.max(dirs @ cen + np.linalg.norm(dirs @ Lm, axis=-1), axis=0)
        load = float(np.max(np.abs(A @ cen) + np.linalg.norm(A @ Lm, axis=-1)))
    if problem.include_unloaded:
        off = np.maximum(off, 0.0)
    ni = np.asarray(contacts.normal_index)
    k = contacts.k
    L = C.shape[0]
    if problem.objective == "max":
        c = np.zeros(D + 1)
        c[D] = 1.0
        A_ub = np.zeros((L + k, D + 1))
        A_ub[:L, :D] = -C
        A_ub[L + np.arange(k), ni] = 1.0
        A_ub[L:, D] = -1.0
        b_ub = np.concatenate([-off, np.zeros(k)])
        A_eq = np.concatenate([G, np.zeros((r, 1))], axis=1)
    else:
        c = np.zeros(D)
        c[ni] = 1.0
        A_ub, b_ub, A_eq = -C, -off, G
    return dict(c=c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(r), C=C, off=off,
                load=load if load > 0 else 1.0, ni=ni, D=D)
