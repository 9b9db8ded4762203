"""One status family: every outcome code of the library, with a readable message per member.

Every status is a member of a subclass of :class:`Status`, so a reader meets one vocabulary:

* :class:`PreloadStatus` (int): :func:`robustgrasp.min_preload` and the batched solvers. An int
  array under ``jax.jit`` / ``jax.vmap``; compare it with the members (``status ==
  PreloadStatus.OPTIMAL``) and turn a whole batch into text with ``PreloadStatus.messages``.
* :class:`SimOutcome` (int): a physics case of :func:`robustgrasp.sim.verify` held, slipped or
  broke (``robustgrasp.sim.HELD`` / ``SLIPPED`` / ``BROKE`` are its members).
* :class:`ContactMode` (int): :func:`robustgrasp.kinematics.classify`'s per-contact mode of a twist.
* :class:`ClosureStatus` (str): whether :func:`robustgrasp.force_closure` decided the answer.
* :class:`DesignStatus` (str): a :class:`robustgrasp.GraspDesign` is certified, uncertified or
  infeasible.

The int statuses are :class:`enum.IntEnum` s (they live in arrays: ints compare equal to their
members). The two statuses of one-off results that are written to JSON and data sets (closure,
design) are *str-valued* (``DesignStatus.CERTIFIED == "certified"``), so that records and
comparisons with the strings written before this family existed keep working.

Every member has ``.message`` (a sentence) and ``.label`` (the lower-case name); every class has
``messages(codes)`` and ``labels(codes)``, which map an array of codes of any shape (NumPy or a
concrete JAX array) to an array of strings of the same shape (a ``str`` for a scalar).
"""

from __future__ import annotations

import enum

import numpy as np

__all__ = [
    "Status",
    "IntStatus",
    "StrStatus",
    "PreloadStatus",
    "ClosureStatus",
    "DesignStatus",
    "SimOutcome",
    "ContactMode",
]


class Status:
    """The root of the status family: members carry a ``message``; classes map batches.

    Subclass :class:`IntStatus` (codes that live in arrays) or :class:`StrStatus` (codes written
    to records), and give each member a ``(value, message)`` pair.

    Examples:
        >>> s = rg.PreloadStatus.INFEASIBLE
        >>> isinstance(s, rg.Status), int(s), s.label
        (True, 1, 'infeasible')
        >>> s.message.split(":")[0]
        'infeasible'
        >>> rg.PreloadStatus.labels(np.array([[0, 1], [3, 0]])).tolist()
        [['optimal', 'infeasible'], ['rank_deficient', 'optimal']]
    """

    __slots__ = ()

    @property
    def message(self) -> str:
        """A readable sentence for this status."""
        return self._message  # set by the members' __new__

    @property
    def label(self) -> str:
        """The lower-case member name (``"rank_deficient"``), for tables and data sets."""
        return self.name.lower()

    @classmethod
    def _lookup(cls, codes, attr: str, arg: str):
        try:
            arr = np.asarray(codes)
        except Exception as e:  # noqa: BLE001 -- e.g. a tracer: say what is needed
            raise ValueError(f"{arg}: expected concrete status codes of {cls.__name__}, got "
                             f"{type(codes).__name__} ({e})") from None
        table = {m.value: getattr(m, attr) for m in cls}
        flat = arr.reshape(-1).tolist()
        try:
            out = [table[cls._coerce(c)] for c in flat]
        except (KeyError, TypeError, ValueError):
            bad = sorted({str(c) for c in flat if cls._coerce_or_none(c) not in table})
            raise ValueError(f"{arg}: not codes of {cls.__name__} ({', '.join(bad)}); expected "
                             f"one of {sorted(table)}") from None
        if arr.ndim == 0:
            return out[0]
        return np.asarray(out, dtype=object).reshape(arr.shape).astype(str)

    @classmethod
    def _coerce_or_none(cls, c):
        try:
            return cls._coerce(c)
        except (TypeError, ValueError):
            return None

    @classmethod
    def messages(cls, codes):
        """The message of every code: an array of str of ``codes``' shape (str for a scalar).

        Args:
            codes: status codes of this class, any shape (NumPy, a concrete JAX array, a
                list, one member or one code).

        Raises:
            ValueError: a code that is not a member of this class, or a traced array.
        """
        return cls._lookup(codes, "message", "codes")

    @classmethod
    def labels(cls, codes):
        """The label (lower-case name) of every code, like :meth:`messages`."""
        return cls._lookup(codes, "label", "codes")


class IntStatus(Status, enum.IntEnum):
    """Integer statuses (members are ints; arrays of them come out of jitted code).

    Examples:
        >>> [m.split(":")[0] for m in rg.SimOutcome.messages([0, 2])]
        ['held', 'broke']
    """

    def __new__(cls, value, message=""):
        obj = int.__new__(cls, value)
        obj._value_ = value
        obj._message = message
        return obj

    @classmethod
    def _coerce(cls, c):
        if isinstance(c, float) and not c.is_integer():
            raise ValueError(c)
        return int(c)


class StrStatus(Status, str, enum.Enum):
    """String statuses: members equal (and print as) their lower-case value (``"certified"``).

    Examples:
        >>> rg.DesignStatus("certified") is rg.DesignStatus.CERTIFIED
        True
        >>> rg.ClosureStatus.UNDECIDED == "undecided"
        True
    """

    def __new__(cls, value, message=""):
        obj = str.__new__(cls, value)
        obj._value_ = value
        obj._message = message
        return obj

    @classmethod
    def _coerce(cls, c):
        return str(c)

    def __str__(self):
        return self.value

    def __repr__(self):
        # prints as the string it equals: results printed before this family existed read the same
        return repr(self.value)

    def __format__(self, spec):
        return format(self.value, spec)


class PreloadStatus(IntStatus):
    """Outcome of :func:`robustgrasp.min_preload` (an int array under jit/vmap).

    Examples:
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.02], [1.0, 1.0, 0.02])
        >>> c = shapes.Ellipse(0.05, 0.025).contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> r = rg.min_preload(c, W)
        >>> rg.PreloadStatus(int(r.status)).name, r.status == rg.PreloadStatus.OPTIMAL
        ('OPTIMAL', Array(True, dtype=bool))
    """

    OPTIMAL = 0, "optimal: exact minimum, certified by primal and dual feasibility"
    INFEASIBLE = 1, (
        "infeasible: no equilibrium preload keeps f0 + P_w inside the friction cones for all w in "
        "W (the grasp is not force closure for these loads, e.g. mu = 0 with tangential load)"
    )
    NOT_CONVERGED = 2, (
        "not converged: the solver did not certify optimality (or, for exact spatial cones, the "
        "cutting planes did not reach the tolerance within cut_rounds)"
    )
    RANK_DEFICIENT = 3, (
        "rank deficient: G-bar does not have full rank, the contacts cannot resist every wrench"
    )
    TOO_LARGE = 4, (
        "too large: no preload meets the cones to the force tolerance (tol_newton); points that "
        "meet them only relative to their own size exist, so any robust preload would be "
        "astronomically large against the load (the grasp is at the edge of force closure, "
        "e.g. a contact with mu = 0 under a tangential load), and it cannot be certified"
    )
    UNRESOLVED = 5, (
        "unresolved: at this precision a support of G-bar is near-singular (Hadamard ratio "
        "between the precision's eps and its singular-support threshold), so float32 cannot tell "
        "it from an exactly singular one, whose huge bound vertices float64 would keep; the "
        "float32 answer would not certify in float64: solve in float64 (jax_enable_x64, "
        "float64 contacts) or use a finite stiffness_ratio"
    )


class SimOutcome(IntStatus):
    """Outcome of one physics case of :func:`robustgrasp.sim.verify`.

    Examples:
        >>> rg.sim.HELD is rg.SimOutcome.HELD, rg.sim.BROKE == 2
        (True, True)
    """

    HELD = 0, "held: no slip, every contact stayed closed"
    SLIPPED = 1, "slipped: a contact's material points slid (or spun) beyond the slip tolerance"
    BROKE = 2, "broke: a contact opened (lost its normal force)"


class ContactMode(IntStatus):
    """Contact mode of one contact under a twist (:func:`robustgrasp.kinematics.classify`).

    Examples:
        >>> rg.kinematics.BREAKING is rg.ContactMode.BREAKING, rg.ContactMode(3).label
        (True, 'sliding_left')
    """

    PENETRATING = -1, "penetrating: n . v_p < 0, the twist violates this contact"
    ROLLING = 0, "rolling: the contact point does not move (v_p = 0)"
    BREAKING = 1, "breaking: n . v_p > 0, the contact opens"
    SLIDING = 2, "sliding: n . v_p = 0 and v_p != 0 (spatial)"
    SLIDING_LEFT = 3, "sliding left: the material point moves along -t (planar)"
    SLIDING_RIGHT = 4, "sliding right: the material point moves along +t (planar)"


class ClosureStatus(StrStatus):
    """Whether :func:`robustgrasp.force_closure` decided closure (str-valued).

    Examples:
        >>> c = rg.Contacts.planar([[1.0, 0], [-1, 0], [0, 1], [0, -1]],
        ...                        [[-1.0, 0], [1, 0], [0, -1], [0, 1]], mu=0.3)
        >>> r = rg.force_closure(c)
        >>> r.status, type(r.status).__name__, r.status is rg.ClosureStatus.DECIDED
        ('decided', 'ClosureStatus', True)
    """

    DECIDED = "decided", "decided: the margin's sign is known (closed or not closed)"
    UNDECIDED = "undecided", (
        "undecided: the exact-cone margin's bracket straddles 0 at the largest pyramid tried; "
        "closed is reported False"
    )


class DesignStatus(StrStatus):
    """Status of a :class:`robustgrasp.GraspDesign` (str-valued, as written to JSON).

    Examples:
        >>> rg.DesignStatus.CERTIFIED == "certified", rg.DesignStatus.INFEASIBLE.message[:10]
        (True, 'infeasible')
    """

    CERTIFIED = "certified", "certified: the float64 certificate holds for the design's preload"
    UNCERTIFIED = "uncertified", (
        "uncertified: the float64 certificate failed for the design's preload (should not happen)"
    )
    INFEASIBLE = "infeasible", "infeasible: no sampled or refined placement resists W"
