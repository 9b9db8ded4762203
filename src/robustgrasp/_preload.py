"""The minimal robust preload of one grasp or a batch: :func:`min_preload`.

One entry point: it validates the options once (:class:`robustgrasp._problem.PreloadProblem`)
and hands the problem to a solver object (:mod:`robustgrasp._solvers`, default ``Auto()``).
"""

from __future__ import annotations

import math

import jax
import numpy as np

from ._numerics import is_traced
from ._problem import PreloadProblem, check_inputs
from ._solvers import Auto, DualSimplex, InteriorPoint, Vertex

__all__ = ["min_preload", "min_preload_batch"]

_METHODS = {"vertex": Vertex(), "ipm": InteriorPoint(), "auto": Auto()}


def min_preload(
    contacts,
    wrenches,
    *,
    stiffness_ratio=math.inf,
    objective="max",
    include_unloaded=True,
    cone="exact",
    facets=8,
    direction=None,
    solver=None,
    throw=False,
    method=None,
    cut_rounds=40,
):
    """The exact minimal robust preload: min objective(f0) s.t. G-bar f0 = 0 and f0 + b in FC
    for every bound point b at every wrench of W (Lemma 5.1 made exact).

    Args:
        contacts: one grasp (points (k, d)) or a batch with one leading axis (points (B, k, d),
            as ``jax.vmap`` of a constructor returns). Under ``jax.vmap`` of this function each
            call sees one grasp.
        wrenches: the wrench set W [N, N m; torques about the object origin], dimension 3
            planar / 6 spatial.
        stiffness_ratio: kappa >= 1 (math.inf: the paper's bound); finite kappa uses the
            2^D - 1 stiffness corners and never needs more preload than kappa = inf.
        objective: ``"max"`` (the largest normal preload, the default, as in synthesis) or
            ``"sum"`` (their sum) [N]. Ignored with ``direction``.
        include_unloaded: also require f0 alone (w = 0) in the cones.
        cone: spatial only: ``"exact"`` Coulomb cones (SOCP, cutting planes) or ``"pyramid"``
            (inscribed ``facets``-pyramid, an LP, conservative); planar cones are exact.
        facets: pyramid facets p >= 3; facet normals at phi_j = 2 pi j / p,
            cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi / p) f_n.
        direction: optional (D,) equilibrium direction d: the least scale lambda with
            lambda d robust (one grasp, planar cones or pyramids).
        solver: a solver object of :mod:`robustgrasp.solvers` (default ``Auto()``):
            ``Vertex()``, ``InteriorPoint()``, ``CuttingPlanes()``, ``DualSimplex()``,
            ``HiGHS()``.
        throw: raise ``RuntimeError`` with the status message when a grasp is not OPTIMAL
            (concrete results only: not under ``jax.jit`` / ``jax.vmap``).
        method: the older spelling of ``solver``: ``"auto"``, ``"vertex"`` or ``"ipm"``.
        cut_rounds: most cutting-plane rounds of one grasp with exact spatial cones.

    Returns:
        :class:`robustgrasp.PreloadResult` (leading axis B for a batch). Where no preload exists
        ``feasible`` is False, ``value`` +inf, ``forces`` NaN and ``status`` says why.

    Raises:
        ValueError: for bad arguments (naming the argument).
        RuntimeError: with ``throw=True``, when a grasp is not OPTIMAL.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> r = rg.min_preload(c, W, objective="sum")
        >>> round(float(r.value), 2), rg.PreloadStatus(int(r.status)).name
        (8.85, 'OPTIMAL')
    """
    batched = check_inputs(contacts, wrenches)
    problem = PreloadProblem(stiffness_ratio, objective, cone, facets, include_unloaded)
    if method is not None:
        if solver is not None:
            raise ValueError("method: give solver= or method=, not both")
        if method not in _METHODS:
            raise ValueError(f"method: expected 'auto', 'vertex' or 'ipm', got {method!r}")
        solver = _METHODS[method]
    solver = Auto() if solver is None else solver
    if not hasattr(solver, "solve"):
        raise ValueError(f"solver: expected a solver object of robustgrasp.solvers, got "
                         f"{solver!r}")
    if not isinstance(throw, (bool, np.bool_)):
        raise ValueError(f"throw: expected True or False, got {throw!r}")
    if direction is not None or cut_rounds != 40:
        if batched:
            raise ValueError("direction: a direction / cut_rounds applies to one grasp "
                             "(use jax.vmap)")
        from ._solvers import _single

        name = {Vertex: "vertex", InteriorPoint: "ipm"}.get(type(solver), "auto")
        res = _single(contacts, wrenches, problem, name, cut_rounds, direction)
    else:
        res = solver.solve(contacts, wrenches, problem)
    if throw:
        _raise_if_not_optimal(res)
    return res


def _raise_if_not_optimal(res):
    from ._robust import _REASONS, PreloadStatus

    if is_traced(res.status):
        raise ValueError("throw: needs concrete results (not under jax.jit / jax.vmap); check "
                         "result.status instead")
    st = np.atleast_1d(np.asarray(jax.device_get(res.status)))
    bad = np.flatnonzero(st != PreloadStatus.OPTIMAL)
    if bad.size:
        i = int(bad[0])
        where = f"grasp {i}: " if np.ndim(res.status) else ""
        raise RuntimeError(f"min_preload: {where}{_REASONS[PreloadStatus(int(st[i]))]}")


def min_preload_batch(contacts, wrenches, stiffness_ratio=math.inf, objective="max",
                      include_unloaded=True, cone="exact", facets=8, method="auto"):
    """:func:`min_preload` of a batch (a thin alias kept for older code, same defaults).

    Examples:
        >>> import jax, numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> cs = jax.vmap(lambda q: rg.Contacts.planar(q, -q, mu=0.5))(np.stack([p, 2 * p]))
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> rg.min_preload_batch(cs, W, objective="sum").value.shape
        (2,)
    """
    if not check_inputs(contacts, wrenches):
        raise ValueError(f"contacts: expected one leading batch axis (points (B, k, d)), got "
                         f"points of shape {contacts.points.shape}; for one grasp use "
                         "robustgrasp.min_preload")
    kw = dict(solver=DualSimplex()) if method == "spatial" else dict(method=method)
    return min_preload(contacts, wrenches, stiffness_ratio=stiffness_ratio, objective=objective,
                       include_unloaded=include_unloaded, cone=cone, facets=facets, **kw)
