"""Solvers of the robust preload problem (:class:`robustgrasp._problem.PreloadProblem`).

Each solver is a small frozen dataclass of its settings with one method,
``solve(contacts, wrenches, problem) -> PreloadResult``, for one grasp (points (k, d)) or a batch
(a leading axis B: points (B, k, d)); pass one to :func:`robustgrasp.min_preload` as ``solver=``.

* :class:`Vertex`: enumerates the LP's candidate bases (m x m solves, m = D - r the null-space
  dimension) and keeps the least feasible one: exact, jit / vmap / grad-able; the batch form puts
  the batch axis last. Refuses problems with more than ``max_bases`` bases.
* :class:`InteriorPoint`: a dense primal-dual interior point (qpax) followed by an exact vertex
  polish at the active set; for LPs with too many bases to enumerate.
* :class:`CuttingPlanes`: exact Coulomb cones (spatial): LP rounds that add, per contact, the
  supporting plane of the cone at the worst bound force, until the worst violation is within the
  force tolerance. A batch of spatial point contacts uses the batch-last spatial kernel.
* :class:`DualSimplex`: the batch-last spatial kernel (spatial point contacts, k >= 3): dual
  simplex on the null-space coordinates with closed-form box / ellipsoid support functions
  (pyramid cones) and cutting planes on it (exact cones); float64.
* :class:`HiGHS`: scipy's HiGHS in float64 numpy (not jittable): the reference solve of the LP
  (planar cones, spatial pyramids).
* :class:`Auto`: one grasp: vertex enumeration up to 6000 bases, else the interior point, cutting
  planes for exact spatial cones; a batch: the spatial kernel for spatial point contacts in
  float64, otherwise batch-last vertex enumeration up to 4000 bases per grasp, else the interior
  point under ``jax.vmap``; soft fingers one grasp at a time under ``jax.vmap``.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._contacts import Contacts
from ._numerics import tolerances
from ._problem import PreloadProblem, highs_lp
from ._wrenches import WrenchSet

__all__ = ["Auto", "CuttingPlanes", "DualSimplex", "HiGHS", "InteriorPoint", "Vertex"]


def _single(contacts, wrenches, problem, method, cut_rounds=40, direction=None):
    from ._robust import min_preload as _one

    return _one(contacts, wrenches, problem.stiffness_ratio, problem.objective,
                problem.include_unloaded, problem.cone, problem.facets, direction=direction,
                method=method, cut_rounds=cut_rounds)


def _batch(contacts, wrenches, problem, method):
    from ._batched import min_preload_batch as _many

    res = _many(contacts, wrenches, problem.stiffness_ratio, problem.objective,
                problem.include_unloaded, problem.cone, problem.facets, method=method)
    if getattr(res, "tolerances", None) is None:
        res = dataclasses.replace(res, tolerances=tolerances(res.value.dtype,
                                                             contacts.precision))
    return res


def _is_batch(contacts) -> bool:
    return contacts.points.ndim == 3


class _Solver:
    """The dispatch every solver shares: one grasp -> :meth:`solve_one`, a batch (a leading
    axis) -> :meth:`solve_batch`. A subclass names its engine ``method`` (the one-grasp engine's
    and the batch-last kernel's LP method) or overrides the two methods."""

    method = "auto"

    def solve(self, contacts: Contacts, wrenches: WrenchSet, problem: PreloadProblem):
        """The :class:`robustgrasp.PreloadResult` of ``problem`` at these contacts."""
        if _is_batch(contacts):
            return self.solve_batch(contacts, wrenches, problem)
        return self.solve_one(contacts, wrenches, problem)

    def solve_one(self, contacts, wrenches, problem):
        return _single(contacts, wrenches, problem, self.method)

    def solve_batch(self, contacts, wrenches, problem):
        return _batch(contacts, wrenches, problem, self.method)


@dataclasses.dataclass(frozen=True)
class Vertex(_Solver):
    """Exact vertex enumeration of the preload LP (jit / vmap / grad-able).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> r = rg.min_preload(c, W, objective="sum", solver=rg.solvers.Vertex())
        >>> round(float(r.value), 2)
        8.85
    """

    method = "vertex"


@dataclasses.dataclass(frozen=True)
class InteriorPoint(_Solver):
    """Dense interior point (qpax) with an exact vertex polish, for LPs too large to enumerate.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> r = rg.min_preload(c, W, objective="sum", solver=rg.solvers.InteriorPoint())
        >>> round(float(r.value), 2)
        8.85
    """

    method = "ipm"


@dataclasses.dataclass(frozen=True)
class CuttingPlanes(_Solver):
    """Exact Coulomb cones by cutting planes (one supporting plane per contact and round).

    Attributes:
        rounds: the most rounds for one grasp (the loop stops as soon as the worst cone
            violation is within the force tolerance; NOT_CONVERGED otherwise). A batch of
            spatial point contacts uses the spatial kernel's own limit (24 rounds).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> T = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) / np.sqrt(3)
        >>> c = rg.Contacts.spatial(T, -T, mu=0.5)
        >>> W = rg.WrenchSet.box(-0.5 * np.ones(6), 0.5 * np.ones(6))
        >>> r = rg.min_preload(c, W, cone="exact", solver=rg.solvers.CuttingPlanes())
        >>> bool(r.feasible)
        True
    """

    rounds: int = 40

    def __post_init__(self):
        r = self.rounds
        if isinstance(r, (bool, np.bool_)) or not isinstance(r, (int, np.integer)) or r < 0:
            raise ValueError(f"rounds: expected an int >= 0, got {r!r}")

    def solve(self, contacts: Contacts, wrenches: WrenchSet, problem: PreloadProblem):
        if contacts.dim != 3 or problem.cone != "exact":
            raise ValueError("solver: CuttingPlanes solves exact spatial cones (cone='exact', "
                             "spatial contacts)")
        return super().solve(contacts, wrenches, problem)

    def solve_one(self, contacts, wrenches, problem):
        return _single(contacts, wrenches, problem, "auto", self.rounds)

    def solve_batch(self, contacts, wrenches, problem):
        if contacts.model == "point" and contacts.k >= 3:
            return _batch(contacts, wrenches, problem, "spatial")
        return jax.vmap(lambda c: self.solve_one(c, wrenches, problem))(contacts)


@dataclasses.dataclass(frozen=True)
class DualSimplex(_Solver):
    """The batch-last spatial kernel: spatial point contacts (k >= 3) in float64.

    Pyramid cones: one LP per grasp over the null-space coordinates (dual simplex, exact vertex
    polish); exact cones: cutting planes on it. One grasp is solved as a batch of one.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> T = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) / np.sqrt(3)
        >>> c = rg.Contacts.spatial(T, -T, mu=0.5)
        >>> W = rg.WrenchSet.box(-0.5 * np.ones(6), 0.5 * np.ones(6))
        >>> a = rg.min_preload(c, W, cone="pyramid", solver=rg.solvers.DualSimplex())
        >>> b = rg.min_preload(c, W, cone="pyramid", solver=rg.solvers.HiGHS())
        >>> bool(abs(float(a.value) - float(b.value)) < 1e-6 * float(b.value))
        True
    """

    method = "spatial"

    def solve(self, contacts: Contacts, wrenches: WrenchSet, problem: PreloadProblem):
        if contacts.dim != 3 or contacts.model != "point" or contacts.k < 3:
            raise ValueError("solver: DualSimplex needs spatial point contacts, k >= 3")
        return super().solve(contacts, wrenches, problem)

    def solve_one(self, contacts, wrenches, problem):  # a batch of one
        res = self.solve_batch(jax.tree.map(lambda x: x[None], contacts), wrenches, problem)
        return jax.tree.map(lambda x: x[0], res)


@dataclasses.dataclass(frozen=True)
class HiGHS(_Solver):
    """scipy's HiGHS on the float64 LP (planar cones, spatial pyramids); not jittable.

    Attributes:
        tol: HiGHS primal and dual feasibility tolerance (default: ``Tolerances.highs``,
            1e-10).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> r = rg.min_preload(c, W, objective="sum", solver=rg.solvers.HiGHS())
        >>> round(float(r.value), 2)
        8.85
    """

    tol: float | None = None

    def solve(self, contacts: Contacts, wrenches: WrenchSet, problem: PreloadProblem):
        if contacts.dim == 3 and problem.cone == "exact" and contacts.model != "frictionless":
            raise ValueError("solver: HiGHS solves LPs; exact spatial cones are an SOCP (use "
                             "cone='pyramid' or solver=CuttingPlanes())")
        return super().solve(contacts, wrenches, problem)

    def solve_one(self, contacts, wrenches, problem):
        tol = tolerances(np.float64).highs if self.tol is None else self.tol
        return _highs_one(contacts, wrenches, problem, tol)

    def solve_batch(self, contacts, wrenches, problem):  # one linprog per grasp
        outs = [self.solve_one(jax.tree.map(lambda x, i=i: x[i], contacts), wrenches, problem)
                for i in range(contacts.points.shape[0])]
        if not outs:
            return _batch(contacts, wrenches, problem, "auto")
        return jax.tree.map(lambda *xs: jnp.stack(xs), *outs)


@dataclasses.dataclass(frozen=True)
class Auto(_Solver):
    """Chooses a solver by problem size (see the module docstring of the solvers).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> a = np.deg2rad([90, 210, 330])
        >>> p = np.stack([np.cos(a), np.sin(a)], axis=1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> W = rg.WrenchSet.box([-1, -1, -0.2], [1, 1, 0.2])
        >>> round(float(rg.min_preload(c, W, objective="sum", solver=rg.solvers.Auto()).value), 2)
        8.85
    """

    def solve_batch(self, contacts, wrenches, problem):
        if contacts.model == "soft":  # one grasp at a time, under jax.vmap
            return jax.vmap(lambda c: self.solve_one(c, wrenches, problem))(contacts)
        if contacts.dim == 3 and problem.cone == "exact" and contacts.model != "frictionless":
            return CuttingPlanes().solve(contacts, wrenches, problem)
        return _batch(contacts, wrenches, problem, "auto")


def _highs_one(contacts, wrenches, problem, tol):
    """One grasp with HiGHS (:mod:`robustgrasp._highs`): a :class:`robustgrasp.PreloadResult`
    in float64."""
    from ._highs import linprog
    from ._numerics import as_array, default_float
    from ._robust import PreloadResult, PreloadStatus, _needs_normal_rows

    D = contacts.n_coords
    dt = default_float()  # float64 when jax_enable_x64 is on
    normal_rows = _needs_normal_rows(contacts)
    data = highs_lp(contacts, wrenches, problem, normal_rows)

    def result(status, f=None, value=math.inf, viol=math.inf, tol_n=math.nan):
        f = np.full(D, np.nan) if f is None else f
        return PreloadResult(
            forces=as_array(f, dt), value=as_array(value, dt),
            feasible=as_array(status == PreloadStatus.OPTIMAL, bool),
            status=as_array(int(status), np.int32), violation=as_array(viol, dt),
            tol_newton=as_array(tol_n, dt), safety_factor=as_array(1.0, dt),
            tolerances=tolerances(np.float64, contacts.precision))

    if data is None:
        return result(PreloadStatus.RANK_DEFICIENT)
    res = linprog(data["c"], A_ub=data["A_ub"], b_ub=data["b_ub"], A_eq=data["A_eq"],
                  b_eq=data["b_eq"], bounds=[(None, None)] * len(data["c"]),
                  primal_feasibility_tolerance=tol, dual_feasibility_tolerance=tol)
    tol_n = tolerances(np.float64).lp * data["load"]
    if res.status == 2:
        return result(PreloadStatus.INFEASIBLE, tol_n=tol_n)
    if res.status != 0:
        return result(PreloadStatus.NOT_CONVERGED, tol_n=tol_n)
    f = res.x[: data["D"]]
    viol = float(max(0.0, np.max(data["off"] - data["C"] @ f)))
    fn = f[data["ni"]]
    value = float(np.max(fn) if problem.objective == "max" else np.sum(fn))
    return result(PreloadStatus.OPTIMAL, f, value, viol, tol_n)


def highs_preload(contacts: Contacts, wrenches: WrenchSet, *, stiffness_ratio=math.inf,
                  objective="max", facets=8, include_unloaded=True):
    """Float64 HiGHS re-solve of one grasp's preload LP: (f0 (D,) numpy, value) or (None, inf).

    The replacement of the synthesis module's private re-solve (spatial cones as the inscribed
    ``facets``-pyramid). An axis-aligned box W (e.g. ``WrenchSet.box``) gets its row offsets
    from the box's support function (:func:`robustgrasp._problem.highs_lp`); any other W
    enumerates its vertices.
    """
    prob = PreloadProblem(stiffness_ratio, objective, "pyramid", facets, include_unloaded)
    r = _highs_one(contacts, wrenches, prob, tolerances(np.float64).highs)
    if not bool(r.feasible):
        return None, math.inf
    return np.asarray(r.forces), float(r.value)
