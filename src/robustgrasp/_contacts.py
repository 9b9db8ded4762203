"""Contacts: points, inward normals, contact frames and friction, as a pytree.

A :class:`Contacts` holds k contacts of one model. Array fields are pytree leaves (so a batch of
grasps is a ``Contacts`` with leading axes, built with ``jax.vmap``); the contact model is static
metadata, as MJX's dataclasses do it.

Frames (docs: conventions):

* planar: tangent t = (n_y, -n_x), so that n = J t; the frame matrix is R = [t, n];
* spatial: R = [t1, t2, n], right-handed, with t1 the projection onto the tangent plane of the
  world axis least aligned with n (e_x, e_y or e_z, the first on ties) and t2 = n x t1. Pass
  ``tangents=`` to choose t1 yourself. The per-coordinate stiffness model of the bound depends on
  this frame (docs: theory-f8), so the rule is fixed and part of the result.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from ._numerics import default_float, is_traced, lower_precision, safe_normalize
from ._typing import Frames, Normals, PerContact, PerContactLike, Points, PointsLike

__all__ = ["Contacts", "PLANAR_MODELS", "SPATIAL_MODELS"]

#: coordinates per contact, in order, for each model
PLANAR_MODELS = {"frictionless": ("n",), "point": ("t", "n")}
SPATIAL_MODELS = {
    "frictionless": ("n",),
    "point": ("t1", "t2", "n"),
    "soft": ("t1", "t2", "n", "tau"),
}


@dataclasses.dataclass(frozen=True)
class Contacts:
    """k contacts on one object, all of one contact model.

    Attributes:
        points: (k, d) contact points in the object frame [m], d = 2 (planar) or 3 (spatial).
        normals: (k, d) unit normals pointing *into* the object.
        frames: (k, d, d) rotation matrices whose columns are the contact frame (t, n) planar or
            (t1, t2, n) spatial, expressed in the object frame.
        mu: (k,) Coulomb friction coefficients (>= 0).
        torsion: (k,) soft-finger torsion coefficients gamma [m] (|tau_n| <= gamma f_n); zeros for
            other models.
        model: "frictionless", "point" or (spatial only) "soft". Static.
        precision: "float64" or "float32": the precision the geometry was *given* in (the lower
            of the input arrays' and JAX's default dtype; float32 arrays passed in x64 mode give
            "float32"). Static. It sets the singular-support tolerance (a support that is
            exactly singular for the intended geometry is only known to be singular to the
            input's precision): :func:`robustgrasp.singular_tol` of this dtype.
        mu_may_be_zero: True when some friction coefficient may be 0. Static, decided once at
            construction: from ``mu``'s values when they are concrete (``any(mu <= 0)``), True
            when ``mu`` is traced (``jax.jit`` / ``jax.vmap`` over friction) unless the caller
            passes ``mu_may_be_zero=False`` to the constructor, a promise that every mu > 0.
            The preload LP reads it: with mu > 0 the two Coulomb rows imply f^n >= 0 and the
            explicit normal rows are dropped (a smaller LP: C(2k, k) instead of C(3k, k) bases
            for vertex enumeration), so the LP's size is a static property of the contacts, the
            same inside and outside a trace. :meth:`replace` recomputes it when ``mu`` changes;
            ``jax.tree`` operations that change the mu leaf keep the flag.

    Value checks (finite points and normals, nonzero normals, mu >= 0) run on every argument
    that is concrete when the constructor runs; under ``jax.jit`` / ``jax.vmap`` the traced
    arguments cannot be checked, and a NaN point or a negative mu then reaches the solvers,
    which report a non-optimal status (never a certified number). Build contacts outside the
    trace, or pass mu as a number, to keep the checks.

    Examples:
        >>> p = jnp.array([[[1.0, 0.0], [-1.0, 0.0]], [[0.0, 1.0], [0.0, -1.0]]])  # 2 grasps
        >>> batch = jax.vmap(lambda q: rg.Contacts.planar(q, -q, mu=0.5))(p)
        >>> batch.points.shape, batch.n_contacts, batch.mu_may_be_zero
        ((2, 2, 2), 2, False)
        >>> def n_rows(c):                     # a Python branch on it: fine under jit
        ...     return (3 if c.mu_may_be_zero else 2) * c.n_contacts
        >>> jax.jit(lambda c: jnp.zeros(n_rows(c)))(batch).shape
        (4,)
        >>> seen = []                          # a traced mu may be zero
        >>> _ = jax.vmap(lambda m: seen.append(
        ...     rg.Contacts.planar(p[0], -p[0], mu=m).mu_may_be_zero) or m)(jnp.array([0.5, 0.0]))
        >>> seen
        [True]
    """

    points: Points
    normals: Normals
    frames: Frames
    mu: PerContact
    torsion: PerContact
    model: str = dataclasses.field(default="point", metadata=dict(static=True))
    precision: str = dataclasses.field(default="float64", metadata=dict(static=True))
    mu_may_be_zero: bool | None = dataclasses.field(default=None, metadata=dict(static=True))

    def __post_init__(self):
        flag = self.mu_may_be_zero
        if flag is None:  # direct construction: decide from mu (unflattening passes the bool)
            object.__setattr__(self, "mu_may_be_zero", _mu_may_be_zero(self.mu))
        elif not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"mu_may_be_zero: expected True, False or None, got {flag!r}")
        else:
            object.__setattr__(self, "mu_may_be_zero", bool(flag))

    # ---------------------------------------------------------------- constructors
    @classmethod
    def planar(
        cls,
        points: PointsLike,
        normals: PointsLike,
        mu: PerContactLike = 0.5,
        model: Literal["point", "frictionless"] = "point",
        check_rank: bool = True,
        *,
        mu_may_be_zero: bool | None = None,
    ) -> Contacts:
        """Planar contacts.

        Args:
            points: (k, 2) contact points in the object frame.
            normals: (k, 2) normals pointing into the object (normalised here; must be nonzero).
            mu: friction coefficient, scalar or (k,), >= 0. Ignored by ``"frictionless"``.
            model: ``"point"`` (point contact with friction, coordinates (t, n)) or
                ``"frictionless"`` (n only).
            check_rank: refuse contact sets with fewer force coordinates than the wrench
                dimension (a grasp matrix that cannot have full rank). Pass False for kinematic
                uses of a single contact; the bound engine still refuses such a G-bar.
            mu_may_be_zero: None (decide from ``mu``: its values when concrete, True when
                traced), or an explicit bool (False promises mu > 0 for a traced ``mu``; a
                concrete mu with a zero then raises). See the class attributes.

        Examples:
            >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-2.0, 0.0], [1.0, 0.0]], mu=0.5)
            >>> c.n_contacts, c.coords, c.normals[0].tolist(), c.frames.shape   # normalised
            (2, ('t', 'n'), [-1.0, 0.0], (2, 2, 2))
            >>> c.normal_index.tolist(), c.mu_may_be_zero
            ([1, 3], False)
        """
        if model not in PLANAR_MODELS:
            raise ValueError(
                f"model: unknown planar contact model {model!r}; expected one of "
                f"{sorted(PLANAR_MODELS)}"
            )
        points, normals, mu, prec = _check_geometry(points, normals, mu, dim=2)
        t = jnp.stack([normals[:, 1], -normals[:, 0]], axis=-1)
        frames = jnp.stack([t, normals], axis=-1)
        torsion = jnp.zeros_like(mu)
        c = cls(points, normals, frames, mu, torsion, model, prec,
                _check_flag(mu_may_be_zero, mu))
        if check_rank:
            _check_rank_count(c)
        return c

    @classmethod
    def spatial(
        cls,
        points: PointsLike,
        normals: PointsLike,
        mu: PerContactLike = 0.5,
        model: Literal["point", "soft", "frictionless"] = "point",
        torsion: PerContactLike = 0.0,
        tangents: PointsLike | None = None,
        check_rank: bool = True,
        *,
        mu_may_be_zero: bool | None = None,
    ) -> Contacts:
        """Spatial contacts.

        Args:
            points: (k, 3) contact points in the object frame.
            normals: (k, 3) normals pointing into the object (normalised here).
            mu: friction coefficient, scalar or (k,), >= 0.
            model: ``"frictionless"`` (f_n), ``"point"`` (f_t1, f_t2, f_n) or ``"soft"``
                (f_t1, f_t2, f_n, tau_n), Dellaert's B_i.
            torsion: soft-finger coefficient gamma [m], scalar or (k,), >= 0: |tau_n| <= gamma f_n.
            tangents: optional (k, 3) reference directions for t1 (projected onto the tangent
                plane); default: the frame rule in the module docstring.
            check_rank: as for :meth:`planar`.
            mu_may_be_zero: as for :meth:`planar`.

        Examples:
            >>> c = rg.Contacts.spatial([[0.0, 0.0, 1.0]], [[0.0, 0.0, -1.0]], mu=0.5,
            ...                         model="soft", torsion=0.01, check_rank=False)
            >>> c.coords, c.n_coords
            (('t1', 't2', 'n', 'tau'), 4)
            >>> c.frames[0].T.tolist()      # rows t1, t2, n: t1 from e_x, the least aligned axis
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
        """
        if model not in SPATIAL_MODELS:
            raise ValueError(
                f"model: unknown spatial contact model {model!r}; expected one of "
                f"{sorted(SPATIAL_MODELS)}"
            )
        points, normals, mu, prec = _check_geometry(points, normals, mu, dim=3)
        k = points.shape[0]
        torsion = _as_float_array(torsion, "torsion", points.dtype)
        if torsion.ndim > 1 or (torsion.ndim == 1 and torsion.shape[0] != k):
            raise ValueError(f"torsion: expected a scalar or shape ({k},), got {torsion.shape}")
        torsion = jnp.broadcast_to(torsion, (k,))
        if not is_traced(torsion) and (
            not np.all(np.isfinite(np.asarray(torsion))) or np.any(np.asarray(torsion) < 0)
        ):
            raise ValueError("torsion: soft-finger coefficients must be finite and >= 0")
        if tangents is None:
            # world axis least aligned with n (first on ties): piecewise constant, documented
            axis = jnp.argmin(jnp.abs(normals) + jnp.array([[0.0, 1e-9, 2e-9]]), axis=-1)
            ref = jax.nn.one_hot(axis, 3, dtype=points.dtype)
        else:
            ref = jnp.asarray(tangents, points.dtype)
            if ref.shape != (k, 3):
                raise ValueError(f"tangents: expected shape ({k}, 3), got {ref.shape}")
            if not is_traced(ref) and not np.all(np.isfinite(np.asarray(ref))):
                raise ValueError("tangents: contain NaN or inf")
            ref = safe_normalize(ref)
        t1 = ref - jnp.sum(ref * normals, -1, keepdims=True) * normals
        n1 = jnp.linalg.norm(t1, axis=-1, keepdims=True)
        if tangents is not None and not is_traced(n1) and np.any(np.asarray(n1) < 1e-6):
            raise ValueError("tangents: a reference direction is parallel to its normal")
        t1 = t1 / n1
        t2 = jnp.cross(normals, t1)
        frames = jnp.stack([t1, t2, normals], axis=-1)
        c = cls(points, normals, frames, mu, torsion, model, prec,
                _check_flag(mu_may_be_zero, mu))
        if check_rank:
            _check_rank_count(c)
        return c

    # ---------------------------------------------------------------- derived, static
    @property
    def dim(self) -> int:
        """2 (planar) or 3 (spatial)."""
        return self.points.shape[-1]

    @property
    def n_contacts(self) -> int:
        """k, the number of contacts."""
        return self.points.shape[-2]

    @property
    def k(self) -> int:
        """Alias of :attr:`n_contacts` (the paper's k)."""
        return self.points.shape[-2]

    @property
    def wrench_dim(self) -> int:
        """r: 3 planar, 6 spatial."""
        return 3 if self.dim == 2 else 6

    @property
    def coords(self) -> tuple[str, ...]:
        """Names of the force coordinates of one contact, in order."""
        return (PLANAR_MODELS if self.dim == 2 else SPATIAL_MODELS)[self.model]

    @property
    def n_coords(self) -> int:
        """D, the number of contact-force coordinates (columns of G-bar)."""
        return self.k * len(self.coords)

    @property
    def normal_index(self) -> np.ndarray:
        """(k,) positions of the normal coordinates f_i^n in the force vector."""
        c = len(self.coords)
        return np.arange(self.k) * c + self.coords.index("n")

    @property
    def tangent_index(self) -> np.ndarray:
        """(k, n_t) positions of the tangential coordinates (n_t = 0, 1 or 2)."""
        c = len(self.coords)
        cols = [j for j, name in enumerate(self.coords) if name.startswith("t") and name != "tau"]
        return np.arange(self.k)[:, None] * c + np.array(cols, dtype=int)[None, :]

    @property
    def torsion_index(self) -> np.ndarray:
        """(k, 0 or 1) positions of the soft-finger torsion coordinates."""
        c = len(self.coords)
        cols = [j for j, name in enumerate(self.coords) if name == "tau"]
        return np.arange(self.k)[:, None] * c + np.array(cols, dtype=int)[None, :]

    @property
    def tangents(self) -> Normals:
        """(k, d) first tangent t (planar) or t1 (spatial)."""
        return self.frames[..., :, 0]

    def replace(self, **changes) -> Contacts:
        """A copy with some fields replaced (frames are *not* recomputed: use the constructors).

        A new ``mu`` re-decides :attr:`mu_may_be_zero` (unless it is given too).
        """
        if "mu" in changes:
            changes.setdefault("mu_may_be_zero", None)
        return dataclasses.replace(self, **changes)


jax.tree_util.register_dataclass(
    Contacts,
    data_fields=["points", "normals", "frames", "mu", "torsion"],
    meta_fields=["model", "precision", "mu_may_be_zero"],
)


def _mu_may_be_zero(mu) -> bool:
    """True unless mu is concrete and every entry is > 0."""
    if is_traced(mu):
        return True
    try:
        m = np.asarray(mu)
    except Exception:  # noqa: BLE001 -- a placeholder leaf (tree utilities): be safe
        return True
    if not np.issubdtype(m.dtype, np.number):
        return True
    return bool(np.any(~(m > 0)))


def _check_flag(flag, mu) -> bool:
    if flag is None:
        return _mu_may_be_zero(mu)
    if not isinstance(flag, (bool, np.bool_)):
        raise ValueError(f"mu_may_be_zero: expected True, False or None, got {flag!r}")
    if not flag and not is_traced(mu) and _mu_may_be_zero(mu):
        raise ValueError("mu_may_be_zero: False, but some friction coefficient mu is 0")
    return bool(flag)


def _input_dtype(x):
    """The floating dtype an argument was given in (Python numbers and lists: float64)."""
    d = getattr(x, "dtype", None)
    if d is None:
        try:
            d = np.asarray(x).dtype
        except Exception:  # noqa: BLE001 -- ragged input: the shape check reports it
            return np.dtype(np.float64)
    d = np.dtype(d)
    return d if np.issubdtype(d, np.floating) else np.dtype(np.float64)


def _as_float_array(x, name, dtype):
    try:
        return jnp.asarray(x, dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected an array of numbers, got {type(x).__name__} ({e})"
                         ) from None


def _check_geometry(points, normals, mu, dim):
    dtype = default_float()
    prec = lower_precision(_input_dtype(points), _input_dtype(normals), dtype)
    points = _as_float_array(points, "points", dtype)
    normals = _as_float_array(normals, "normals", dtype)
    if points.ndim != 2 or points.shape[-1] != dim:
        raise ValueError(f"points: expected shape (k, {dim}), got {points.shape}")
    if normals.shape != points.shape:
        raise ValueError(f"normals: expected shape {points.shape} like points, got {normals.shape}")
    k = points.shape[0]
    if k == 0:
        raise ValueError("points: need at least one contact")
    # A mu given as numbers stays a numpy array (a constant even under jit / vmap): the robust LP
    # decides from it, statically, whether explicit f^n >= 0 rows are needed (mu = 0).
    if is_traced(mu):
        mu = jnp.asarray(mu, dtype)
    else:
        try:
            mu = np.asarray(mu, np.dtype(dtype))
        except (TypeError, ValueError) as e:
            raise ValueError(f"mu: expected a number or an array of numbers, got {mu!r} ({e})"
                             ) from None
    if mu.ndim > 1 or (mu.ndim == 1 and mu.shape[0] != k):
        raise ValueError(f"mu: expected a scalar or shape ({k},), got {mu.shape}")
    mu = jnp.broadcast_to(mu, (k,)) if is_traced(mu) else np.broadcast_to(mu, (k,)).copy()
    # every argument that is concrete is checked, even when another one is traced
    if not is_traced(points) and not np.all(np.isfinite(np.asarray(points))):
        raise ValueError("points: contain NaN or inf")
    if not is_traced(normals):
        n = np.asarray(normals)
        if not np.all(np.isfinite(n)):
            raise ValueError("normals: contain NaN or inf")
        if np.any(np.max(np.abs(n), axis=-1) == 0):
            raise ValueError("normals: a normal is zero; normals must be nonzero (unit) vectors")
    if not is_traced(mu):
        m = np.asarray(mu)
        if not np.all(np.isfinite(m)):
            raise ValueError("mu: contains NaN or inf")
        if np.any(m < 0):
            raise ValueError(f"mu: friction coefficients must be >= 0, got {m.min()}")
    # normalised without squaring the raw entries: normals of length 1e160 (or 1e-160) keep
    # their direction instead of overflowing (underflowing) to a zero vector
    normals = safe_normalize(normals)
    return points, normals, mu, prec.name


def _check_rank_count(c: Contacts):
    if c.n_coords < c.wrench_dim:
        raise ValueError(
            f"points: {c.k} {c.model!r} contact(s) give {c.n_coords} force coordinates, fewer "
            f"than the wrench-space dimension {c.wrench_dim}; the grasp matrix cannot have full "
            "rank (need at least "
            f"{-(-c.wrench_dim // len(c.coords))} contacts)"
        )
