"""The records of contact synthesis: the problem, its placement constraints, and the design.

:class:`GraspProblem` states *what* to design (object, number of contacts, wrench set, friction,
stiffness ratio, objective, contact model, cones, finger frames, placement constraints); it is
validated once, at construction, and every error names the argument. :func:`robustgrasp.synthesize`
solves it with a search strategy (:mod:`robustgrasp._search`) and returns a :class:`GraspDesign`.

``GraspDesign`` is a plain frozen result record, *not* a JAX pytree: it is produced on the host
after the float64 re-solve and the certificate, no computation maps or differentiates over it,
and as a pytree its certificate, message and wall time would sit in the tree's static metadata
(compared and hashed by every transformation that sees it). Its array members (``params``,
``contacts``, ``preload``) are ordinary arrays and pytrees and can be passed to jitted code.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ._status import DesignStatus
from ._wrenches import WrenchSet

__all__ = ["Constraints", "GraspProblem", "GraspDesign"]


@dataclasses.dataclass(frozen=True)
class Constraints:
    """Constraints on contact placement.

    Attributes:
        min_spacing: minimum distance between any two contacts [m]: along the boundary (arc
            length, the shorter way round) for planar shapes, Euclidean for spatial ones.
        regions: admissible boundary regions for all free contacts: planar, a sequence of
            parameter intervals ``(lo, hi)`` in s (``lo > hi`` wraps through s = 0); spatial, a
            sequence of parameter boxes ``((u1_lo, u1_hi), (u2_lo, u2_hi))``. None: everywhere.
        contact_regions: per-contact regions ``{index: regions}`` (override ``regions``).
        fixed: ``{index: parameter}`` contacts that do not move (s, or (u1, u2)).

    Examples:
        >>> import robustgrasp as rg
        >>> rg.Constraints(min_spacing=0.01, fixed={0: 0.25}).fixed_dict()
        {0: 0.25}
    """

    min_spacing: float = 0.0
    regions: Any = None
    contact_regions: Any = None
    fixed: Any = None

    def fixed_dict(self) -> dict:
        """The fixed contacts as a dict ``{index: parameter}``."""
        return dict(self.fixed or {})


_OBJECTIVES = ("max", "sum")
_MODELS = ("point", "frictionless")
_CONES = ("exact", "pyramid")


@dataclasses.dataclass(frozen=True, eq=False)
class GraspProblem:
    """A contact-synthesis problem: where k contacts should touch ``shape`` and how hard to
    preload them so that the grasp resists every wrench of ``wrenches`` (Lemma 5.1) with the
    least preload.

    Args:
        shape: a :mod:`robustgrasp.shapes` shape (planar or spatial).
        n_contacts: k, the number of contacts.
        wrenches: the wrench set W (:class:`robustgrasp.WrenchSet`, dimension 3 planar or 6
            spatial) [N, N m; torques about the object origin].
        mu: friction coefficient, a number or k numbers >= 0.
        stiffness_ratio: kappa >= 1, the largest ratio of two contact stiffnesses; ``math.inf``
            (arbitrary stiffnesses) is the paper's bound.
        objective: ``"max"`` (the largest normal preload) or ``"sum"`` (their sum) [N].
        model: contact model, ``"point"`` (Coulomb friction) or ``"frictionless"``.
        cone: spatial friction cones in the search and the final LP: ``"pyramid"`` (the
            inscribed ``facets``-pyramid, an LP; the design is conservative for the exact cone).
            The batched candidate scorer solves polyhedral cones only, so ``"exact"`` is refused
            for spatial point contacts; planar cones are exact either way.
        facets: pyramid facets (>= 3; facet normals at phi_j = 2 pi j / facets in the tangent
            plane, measured from the frame's t1).
        include_unloaded: also require the preload alone (W's zero wrench) inside the cones.
        frames: spatial finger frames, the axes (t1, t2, n) of each finger's compliance: the
            per-coordinate stiffness model makes the answer at finite and infinite kappa depend
            on them. None: the default rule of :meth:`robustgrasp.Contacts.spatial`; k angles
            [rad]: each default frame turned by that angle about its normal (t1 -> cos a t1 +
            sin a t2); ``"optimize"``: each contact's angle is a design variable (period pi: a
            frame turned by pi is the same finger). Planar frames are fixed by the normal.
        constraints: a :class:`Constraints` (spacing, regions, fixed contacts).

    Raises:
        ValueError: naming the argument that is invalid.

    Examples:
        >>> import robustgrasp as rg
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> p = rg.GraspProblem(rg.shapes.Ellipse(0.05, 0.025), 3, W, mu=0.5)
        >>> p.n_contacts, p.objective, p.stiffness_ratio
        (3, 'max', inf)
        >>> rg.GraspProblem(rg.shapes.Ellipse(0.05, 0.025), 3, W, mu=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: mu: friction coefficients must be finite and >= 0, got -1.0
    """

    shape: Any
    n_contacts: int
    wrenches: WrenchSet
    mu: Any = 0.5
    stiffness_ratio: float = math.inf
    objective: str = "max"
    model: str = "point"
    cone: str = "pyramid"
    facets: int = 8
    include_unloaded: bool = True
    frames: Any = None
    constraints: Constraints | None = None

    def __post_init__(self):
        def set_(name, value):  # frozen: the fields are normalised once, here
            object.__setattr__(self, name, value)

        if not hasattr(self.shape, "boundary") or not hasattr(self.shape, "param_dim"):
            raise ValueError(f"shape: expected a robustgrasp.shapes shape, got "
                             f"{type(self.shape).__name__}")
        k = self.n_contacts
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"n_contacts: expected a positive int, got {k!r}")
        set_("n_contacts", int(k))
        if not isinstance(self.wrenches, WrenchSet):
            raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got "
                             f"{type(self.wrenches).__name__}")
        r = 3 if self.shape.dim == 2 else 6
        if self.wrenches.dim != r:
            raise ValueError(f"wrenches: dimension {self.wrenches.dim}, but a "
                             f"{'planar' if r == 3 else 'spatial'} shape needs {r}")
        try:
            mu = np.broadcast_to(np.asarray(self.mu, np.float64), (k,)).copy()
        except (TypeError, ValueError):
            raise ValueError(f"mu: expected a number or {k} numbers >= 0, got {self.mu!r}"
                             ) from None
        if not np.all(np.isfinite(mu)) or np.any(mu < 0):
            raise ValueError(f"mu: friction coefficients must be finite and >= 0, got {self.mu}")
        mu.setflags(write=False)
        set_("mu", mu)
        try:
            kappa = float(self.stiffness_ratio)
        except (TypeError, ValueError):
            raise ValueError(f"stiffness_ratio: expected a number >= 1 or math.inf, got "
                             f"{self.stiffness_ratio!r}") from None
        if not kappa >= 1:
            raise ValueError(f"stiffness_ratio: expected a number >= 1 or math.inf, got "
                             f"{self.stiffness_ratio!r}")
        set_("stiffness_ratio", kappa)
        for name, allowed in (("objective", _OBJECTIVES), ("model", _MODELS),
                              ("cone", _CONES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}: expected one of {list(allowed)}, got "
                                 f"{getattr(self, name)!r}")
        if r == 6 and self.cone == "exact" and self.model != "frictionless":
            raise ValueError("cone: synthesis scores candidates with polyhedral cones; use "
                             "cone='pyramid' (the certificate then also holds for the exact cone)")
        f = self.facets
        if isinstance(f, (bool, np.bool_)) or not isinstance(f, (int, np.integer)) or f < 3:
            raise ValueError(f"facets: expected an int >= 3, got {f!r}")
        if not isinstance(self.include_unloaded, (bool, np.bool_)):
            raise ValueError(f"include_unloaded: expected True or False, got "
                             f"{self.include_unloaded!r}")
        set_("frames", self._check_frames(self.frames, r, k))
        cons = Constraints() if self.constraints is None else self.constraints
        if not isinstance(cons, Constraints):
            raise ValueError(f"constraints: expected a robustgrasp.Constraints, got "
                             f"{type(cons).__name__}")
        set_("constraints", cons)

    def _check_frames(self, frames, r, k):
        if frames is None:
            return None
        if r == 3:
            raise ValueError("frames: planar contact frames are fixed by the normal; pass None")
        if isinstance(frames, str):
            if frames != "optimize":
                raise ValueError(f"frames: expected None, 'optimize' or {k} angles [rad], got "
                                 f"{frames!r}")
            return frames
        try:
            a = np.asarray(frames, np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"frames: expected None, 'optimize' or {k} angles [rad], got "
                             f"{frames!r}") from None
        if a.shape != (k,) or not np.all(np.isfinite(a)):
            raise ValueError(f"frames: expected {k} finite angles [rad], got shape {a.shape}")
        a.setflags(write=False)
        return a

    @property
    def dim(self) -> int:
        """2 (planar) or 3 (spatial)."""
        return int(self.shape.dim)

    @property
    def optimize_frames(self) -> bool:
        """True when each contact's frame angle is a design variable."""
        return isinstance(self.frames, str)

    def replace(self, **changes) -> GraspProblem:
        """A copy with some fields replaced (validated again). A common friction coefficient
        follows a change of ``n_contacts``; per-contact ``mu`` and ``frames`` must be given anew.

        Examples:
            >>> import robustgrasp as rg
            >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
            >>> p = rg.GraspProblem(rg.shapes.Ellipse(0.05, 0.025), 3, W, mu=0.5)
            >>> p.replace(n_contacts=4).n_contacts
            4
        """
        if "n_contacts" in changes and "mu" not in changes and np.all(self.mu == self.mu[0]):
            changes["mu"] = float(self.mu[0])  # one friction coefficient for every contact
        return dataclasses.replace(self, **changes)

    def __repr__(self):
        mu = self.mu[0] if np.all(self.mu == self.mu[0]) else self.mu.tolist()
        return (f"GraspProblem({type(self.shape).__name__}, n_contacts={self.n_contacts}, "
                f"mu={mu}, stiffness_ratio={self.stiffness_ratio}, objective={self.objective!r}, "
                f"model={self.model!r}, cone={self.cone!r}, facets={self.facets})")


@dataclasses.dataclass(frozen=True, eq=False)
class GraspDesign:
    """A synthesised grasp: a plain frozen result record (not a pytree; see the module notes).

    Attributes:
        problem: the :class:`GraspProblem` solved.
        params: (k,) planar or (k, 2) spatial contact parameters (NaN when infeasible).
        frame_angles: (k,) spatial frame angles [rad] about each normal, from the default frame
            rule (0 unless ``problem.frames`` set them); None for planar problems.
        contacts: the :class:`robustgrasp.Contacts` at ``params`` with those frames (None when
            infeasible).
        preload: (D,) the minimal robust preload f0 [N], float64.
        value: the required preload: max (or sum) of the normal preloads [N]; inf if infeasible.
        margin: the float64 certificate's margin of ``preload``: the worst exact-cone slack
            over the bound and W, over the largest normal preload (>= 0: robust; the value
            :func:`robustgrasp.robust_margin` computes in the JAX dtype).
        status: a :class:`robustgrasp.DesignStatus`, str-valued (it compares equal to, and is
            written to JSON as, ``"certified"``: the float64 certificate holds,
            ``"uncertified"``: it failed, should not happen, or ``"infeasible"``: no feasible
            placement was found). A plain string given here is converted.
        message: a readable summary.
        certificate: the float64 :class:`robustgrasp.Certificate` (None when infeasible).
        search: the strategy used (:class:`robustgrasp.Hybrid`, ``CEM`` or ``Adam``).
        history: dict of numpy arrays: ``best`` (best value after each iteration / step),
            ``phase`` (0 sampling, 1 gradient), ``feasible_fraction``, ``evaluations``.
        evaluations: LP evaluations spent.
        time: wall time [s].
        margins: the design's :class:`robustgrasp.Margins` against the problem's W and mu when
            it was made with ``synthesize(..., margins=...)``; None otherwise.

    Examples:
        >>> import robustgrasp as rg
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> problem = rg.GraspProblem(rg.shapes.Ellipse(0.05, 0.025), 3, W, mu=0.5)
        >>> d = rg.synthesize(problem, search=rg.CEM(n_samples=256, n_iters=3))
        >>> d.certified, d.problem.n_contacts, d.preload.shape, d.shape is problem.shape
        (True, 3, (6,), True)
        >>> sorted(d.to_dict())[:3]
        ['certificate', 'cone', 'evaluations']
    """

    problem: GraspProblem
    params: Any
    frame_angles: Any
    contacts: Any
    preload: Any
    value: float
    margin: float
    status: DesignStatus
    message: str
    certificate: Any
    search: Any
    history: dict
    evaluations: int
    time: float
    margins: Any = None

    # the problem's fields, read through the design (plots, sim and the CLI use them)
    shape = property(lambda self: self.problem.shape, doc="The problem's shape.")
    wrenches = property(lambda self: self.problem.wrenches, doc="The problem's wrench set W.")
    mu = property(lambda self: self.problem.mu, doc="(k,) friction coefficients.")
    objective = property(lambda self: self.problem.objective, doc="``'max'`` or ``'sum'``.")
    model = property(lambda self: self.problem.model, doc="The contact model.")
    stiffness_ratio = property(lambda self: self.problem.stiffness_ratio,
                               doc="The stiffness ratio kappa.")

    def __post_init__(self):
        try:
            status = DesignStatus(self.status)
        except ValueError:
            raise ValueError(f"status: expected one of {[s.value for s in DesignStatus]}, got "
                             f"{self.status!r}") from None
        object.__setattr__(self, "status", status)

    @property
    def feasible(self) -> bool:
        """True unless no feasible placement was found."""
        return self.status != DesignStatus.INFEASIBLE

    @property
    def certified(self) -> bool:
        """True when the float64 certificate holds."""
        return self.status == DesignStatus.CERTIFIED

    def to_dict(self) -> dict:
        """JSON-ready summary (numbers as lists): the problem's options, the contacts with
        their frames (``tangents`` t1 and ``frames`` (k, d, d) columns (t[1, t2], n)), soft
        finger ``torsion``, the preload, the certificate and the history."""
        def tolist(x):
            return None if x is None else np.asarray(x, np.float64).tolist()

        p = self.problem
        d = dict(
            status=self.status.value, message=self.message,
            search=type(self.search).__name__.lower(),
            objective=p.objective, model=p.model, cone=p.cone, facets=p.facets,
            include_unloaded=bool(p.include_unloaded),
            stiffness_ratio=None if math.isinf(p.stiffness_ratio) else p.stiffness_ratio,
            n_contacts=p.n_contacts, params=tolist(self.params), value=float(self.value),
            margin=float(self.margin), mu=tolist(p.mu), frame_angles=tolist(self.frame_angles),
            time=self.time, evaluations=self.evaluations,
        )
        c = self.contacts
        if c is not None:
            d["points"] = tolist(c.points)
            d["normals"] = tolist(c.normals)
            d["frames"] = tolist(c.frames)
            if c.dim == 3:
                d["tangents"] = tolist(c.tangents)
                d["torsion"] = tolist(c.torsion)
            d["preload"] = tolist(self.preload)
        d["certificate"] = None if self.certificate is None else self.certificate.to_dict()
        d["history"] = {key: tolist(v) for key, v in (self.history or {}).items()}
        if self.margins is not None:
            d["margins"] = self.margins.to_dict()
        return d

    def __repr__(self):
        return (f"GraspDesign(status={self.status.value!r}, value={float(self.value):.6g}, "
                f"n_contacts={self.problem.n_contacts}, search={type(self.search).__name__})")
