"""Friction-cone rows and edges: the one definition every part of the library uses.

A contact's friction cone FC_i is written as linear rows H_i (in the contact's own force
coordinates, ``Contacts.coords``) with FC_i = {f_i : H_i f_i >= 0}:

* planar point contact (t, n): the Coulomb cone |f_t| <= mu f_n exactly, rows
  (-1, mu) and (1, mu);
* spatial point contact (t1, t2, n), ``cone="pyramid"``: the *inscribed* p-facet pyramid (p =
  ``facets``), outward facet normals at phi_j = 2 pi j / p (j = 0 .. p-1) in the (t1, t2) plane,
  row j: cos(phi_j) f_t1 + sin(phi_j) f_t2 <= mu cos(pi / p) f_n, i.e.
  (-cos phi_j, -sin phi_j, mu cos(pi / p)). Its edges lie on the Coulomb cone at
  theta_j = 2 pi (j + 1/2) / p: (mu cos theta_j, mu sin theta_j, 1) (:func:`cone_edges`). The
  inscribed pyramid is inside the Coulomb cone, so what it certifies is real (conservative).
  ``outer=True`` gives the circumscribed pyramid (offset mu instead of mu cos(pi / p)), which
  contains the Coulomb cone: the two bracket it;
* ``cone="exact"`` for spatial contacts: no linear friction rows (the Coulomb cone is handled
  exactly by the caller, e.g. with cutting planes); the normal row is always kept;
* soft finger (t1, t2, n, tau): additionally the torsion limit |tau| <= gamma f_n, rows
  (0, 0, gamma, -1) and (0, 0, gamma, 1);
* frictionless (n): the normal row f_n >= 0 only;
* the normal row e_n (f_n >= 0) on request: implied by the friction rows when mu > 0 (their sum
  is 2 mu f_n planar), needed when some mu may be 0.

Every function has a numpy form (``xp=np``, float64, for the float64 re-checks and scipy
references) and a jnp form (``xp=jnp``, the default, traceable: mu may be a tracer) computed by
the same code, so the two agree to the last bit of their dtype.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

__all__ = ["facet_angles", "edge_angles", "local_rows", "cone_rows", "cone_edges"]


def _check_facets(facets, name="facets") -> int:
    if isinstance(facets, (bool, np.bool_)) or not isinstance(facets, (int, np.integer)) \
            or facets < 3:
        raise ValueError(f"{name}: expected an int >= 3, got {facets!r}")
    return int(facets)


def facet_angles(facets: int) -> tuple[float, ...]:
    """phi_j = 2 pi j / p, j = 0 .. p-1: the angles of the pyramid's outward facet normals.

    Examples:
        >>> from robustgrasp._friction import facet_angles
        >>> [round(a, 4) for a in facet_angles(4)]
        [0.0, 1.5708, 3.1416, 4.7124]
    """
    p = _check_facets(facets)
    return tuple(2 * math.pi * j / p for j in range(p))


def edge_angles(facets: int) -> tuple[float, ...]:
    """theta_j = 2 pi (j + 1/2) / p: the angles of the inscribed pyramid's edges (between facets
    j and j + 1), which lie on the Coulomb cone.

    Examples:
        >>> from robustgrasp._friction import edge_angles
        >>> [round(a, 4) for a in edge_angles(4)]
        [0.7854, 2.3562, 3.927, 5.4978]
    """
    p = _check_facets(facets)
    return tuple(2 * math.pi * (j + 0.5) / p for j in range(p))


def _as(xp, x, like):
    return xp.asarray(x, dtype=like.dtype)


def local_rows(dim: int, model: str, mu, torsion=None, *, cone: str = "pyramid", facets: int = 8,
               normal: str | None = None, outer: bool = False, xp=jnp):
    """Rows H (k, h, c) of every contact's cone in its own coordinates: FC_i = {H_i f_i >= 0}.

    Args:
        dim: 2 (planar) or 3 (spatial).
        model: ``"point"``, ``"soft"`` (spatial) or ``"frictionless"``.
        mu: (k,) friction coefficients (an array of the working dtype; traced allowed with jnp).
        torsion: (k,) soft-finger coefficients gamma [m] (soft fingers only).
        cone: spatial point friction: ``"pyramid"`` (facet rows) or ``"exact"`` (no facet rows).
        facets: pyramid facets p >= 3.
        normal: where the normal row e_n goes: ``None`` (no normal row), ``"first"`` or
            ``"last"`` (frictionless contacts always have exactly the one normal row).
        outer: circumscribed pyramid (offset mu) instead of the inscribed one (mu cos(pi / p)).
        xp: ``jax.numpy`` (default) or ``numpy``.

    Returns:
        (k, h, c) rows; per contact, in order: [normal if "first"], friction rows (planar:
        (-1, mu), (1, mu); pyramid: facet j at phi_j), torsion rows (-1, +1 on tau), [normal if
        "last"].

    Examples:
        >>> import numpy as np
        >>> from robustgrasp._friction import local_rows
        >>> local_rows(2, "point", np.array([0.5]), normal="first", xp=np)[0]
        array([[ 0. ,  1. ],
               [-1. ,  0.5],
               [ 1. ,  0.5]])
    """
    if normal not in (None, "first", "last"):
        raise ValueError(f"normal: expected None, 'first' or 'last', got {normal!r}")
    if cone not in ("pyramid", "exact"):
        raise ValueError(f"cone: expected 'pyramid' or 'exact', got {cone!r}")
    mu = xp.asarray(mu)
    if not xp.issubdtype(mu.dtype, xp.floating):
        mu = xp.asarray(mu, dtype=float)
    k = mu.shape[0]
    zero = xp.zeros((k,), mu.dtype)
    one = xp.ones((k,), mu.dtype)
    if model == "frictionless":
        return xp.ones((k, 1, 1), mu.dtype)
    if dim == 2:
        # coordinates (t, n)
        rows = [xp.stack([-one, mu], -1), xp.stack([one, mu], -1)]
        en = xp.stack([zero, one], -1)
    else:
        soft = model == "soft"
        rows = []
        if cone == "pyramid":
            p = _check_facets(facets)
            off = mu if outer else mu * math.cos(math.pi / p)
            for phi in facet_angles(p):
                r = [_as(xp, -math.cos(phi), mu) * one, _as(xp, -math.sin(phi), mu) * one, off]
                rows.append(xp.stack(r + ([zero] if soft else []), -1))
        if soft:
            g = xp.asarray(torsion, dtype=mu.dtype)
            rows.append(xp.stack([zero, zero, g, -one], -1))
            rows.append(xp.stack([zero, zero, g, one], -1))
        en = xp.stack([zero, zero, one] + ([zero] if soft else []), -1)
    if normal == "first":
        rows = [en] + rows
    elif normal == "last":
        rows = rows + [en]
    return xp.stack(rows, axis=1)


def _needs_normal(contacts, cone, include_normal):
    return include_normal or (contacts.dim == 3 and cone == "exact")


def cone_rows(contacts, cone: str = "pyramid", facets: int = 8, include_normal: bool = False,
              xp=jnp):
    """Rows C (L, D) over the whole force vector with C f >= 0 iff every f_i is in its cone.

    The library's cone rows for the robust preload LP, its certificate and its references:
    per contact (contact-major order) the rows of :func:`local_rows` with the normal row last,
    placed at the contact's coordinates. Planar cones are always exact (``cone`` is ignored);
    for spatial contacts ``cone="exact"`` leaves out the facet rows and always keeps the normal
    row. Rows are *not* normalised (the preload LP scales them to unit norm itself).

    Args:
        contacts: a :class:`robustgrasp.Contacts` of one grasp.
        cone: ``"pyramid"`` or ``"exact"`` (spatial point and soft contacts).
        facets: pyramid facets p >= 3.
        include_normal: add the normal row f_n >= 0 (implied by the friction rows when mu > 0).
        xp: ``jax.numpy`` (default; mu may be traced) or ``numpy`` (float64).

    Returns:
        ``(C (L, D), owner (L,))``: C in the contacts' dtype (float64 for numpy), ``owner`` a
        numpy int array, the contact of each row.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> from robustgrasp._friction import cone_rows
        >>> c = rg.Contacts.planar([[1.0, 0], [-1, 0]], [[-1.0, 0], [1, 0]], mu=0.5)
        >>> C, owner = cone_rows(c, xp=np)
        >>> C
        array([[-1. ,  0.5,  0. ,  0. ],
               [ 1. ,  0.5,  0. ,  0. ],
               [ 0. ,  0. , -1. ,  0.5],
               [ 0. ,  0. ,  1. ,  0.5]])
        >>> owner.tolist()
        [0, 0, 1, 1]
    """
    if xp is np:
        mu = np.asarray(contacts.mu, np.float64)
        tors = np.asarray(contacts.torsion, np.float64)
    else:
        mu = jnp.asarray(contacts.mu, contacts.points.dtype)
        tors = jnp.asarray(contacts.torsion, contacts.points.dtype)
    normal = "last" if _needs_normal(contacts, cone, include_normal) else None
    H = local_rows(contacts.dim, contacts.model, mu, tors, cone=cone, facets=facets,
                   normal=normal, xp=xp)  # (k, h, c)
    k, h, c = H.shape
    mask = np.eye(k, dtype=bool)[:, None, :, None]
    C = xp.where(mask, H[:, :, None, :], xp.zeros((), H.dtype))  # (k, h, k, c)
    return C.reshape(k * h, k * c), np.repeat(np.arange(k), h)


def cone_edges(contacts, facets: int = 8):
    """Edges (rays) of each contact's polyhedral cone at unit normal force, numpy float64.

    Planar point (t, n): (-mu, 1), (mu, 1) (exact); frictionless: (1,); spatial point
    (t1, t2, n): the inscribed ``facets``-pyramid's edges (mu cos theta_j, mu sin theta_j, 1),
    theta_j = 2 pi (j + 1/2) / p (:func:`edge_angles`), on the Coulomb cone; soft finger: each
    pyramid edge with tau = +gamma (the first p edges) and -gamma (the next p).

    Returns:
        (k, m, c) numpy array, m edges per contact in the contact's own coordinates.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> from robustgrasp._friction import cone_edges
        >>> c = rg.Contacts.planar([[1.0, 0], [-1, 0]], [[-1.0, 0], [1, 0]], mu=0.5)
        >>> cone_edges(c)[0]
        array([[-0.5,  1. ],
               [ 0.5,  1. ]])
    """
    mu = np.asarray(contacts.mu, dtype=np.float64)
    k = contacts.k
    if contacts.model == "frictionless":
        return np.ones((k, 1, 1))
    if contacts.dim == 2:
        return np.stack([np.stack([-mu, np.ones(k)], -1), np.stack([mu, np.ones(k)], -1)], axis=1)
    th = np.array(edge_angles(facets))
    d = np.stack([np.cos(th), np.sin(th)], -1)  # (p, 2)
    p = len(th)
    e = np.concatenate([mu[:, None, None] * d[None], np.ones((k, p, 1))], axis=-1)
    if contacts.model == "soft":
        g = np.asarray(contacts.torsion, dtype=np.float64)[:, None, None]
        e = np.concatenate([np.concatenate([e, g * np.ones((k, p, 1))], -1),
                            np.concatenate([e, -g * np.ones((k, p, 1))], -1)], axis=1)
    return e
