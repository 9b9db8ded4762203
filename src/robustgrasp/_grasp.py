"""The grasp matrix G-bar, its null space and the particular solution -G-bar^+ w.

G-bar maps contact-force coordinates to the object wrench (paper eq. (7); Dellaert's
G = [Ad^T B_i]).
Column order is the paper's: (f_1^t, f_1^n, f_2^t, f_2^n, ...) planar, (t1, t2, n[, tau]) per
contact spatial. Single grasp in, single result out: batch with ``jax.vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import lie
from ._contacts import Contacts

__all__ = [
    "grasp_matrix",
    "wrench_basis",
    "null_space",
    "particular_solution",
    "plucker_lines",
    "equilibrium_residual",
]


def wrench_basis(dim: int, model: str) -> np.ndarray:
    """Dellaert's B_i: contact-frame unit wrenches of one contact's coordinates.

    Planar (3, c): columns e_t, e_n (point) or e_n (frictionless). Spatial (6, c): forces along
    t1, t2, n and (soft finger) a torque about n.

    Examples:
        >>> rg.wrench_basis(2, "point").tolist()
        [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
        >>> rg.wrench_basis(3, "soft").shape
        (6, 4)
    """
    if dim == 2:
        cols = {"point": [0, 1], "frictionless": [1]}[model]
        return np.eye(3)[:, cols]
    cols = {"frictionless": [2], "point": [0, 1, 2], "soft": [0, 1, 2, 5]}[model]
    return np.eye(6)[:, cols]


def grasp_matrix(contacts: Contacts) -> jax.Array:
    """G-bar, shape (3, D) planar or (6, D) spatial, built as [Ad^T_{T_i^{-1}} B_i]_i.

    T_i = (R_i, p_i) is contact i's frame in the object frame (columns (t, n) or (t1, t2, n)).
    A force coordinate along direction d at p has column (d, p x d); a soft-finger torsion
    coordinate has column (0, n).

    Examples:
        The paper's Example 3: three contacts at 120 degrees on the unit circle, normals
        through the centre. Contact 0 at (0, 1) pushes along -y; its tangent is t = (-1, 0):

        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> G = rg.grasp_matrix(c)
        >>> G.shape
        (3, 6)
        >>> (np.round(np.asarray(G[:, :2]), 12) + 0.0).tolist()
        [[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]]

        A batch of grasps: ``jax.vmap(rg.grasp_matrix)`` over a batched Contacts.
    """
    if not isinstance(contacts, Contacts):
        raise ValueError(
            f"contacts: expected a robustgrasp.Contacts, got {type(contacts).__name__} (build one "
            "with Contacts.planar / Contacts.spatial)"
        )
    if contacts.points.ndim != 2:
        raise ValueError(
            f"contacts: grasp_matrix takes one grasp (points of shape (k, d)); got points of "
            f"shape {contacts.points.shape}: use jax.vmap(grasp_matrix) for a batch"
        )
    B = jnp.asarray(wrench_basis(contacts.dim, contacts.model), contacts.points.dtype)
    blocks = jax.vmap(lambda R, p: lie.wrench_map(R, p) @ B)(contacts.frames, contacts.points)
    # blocks: (k, r, c) -> (r, k*c) with contact-major column order
    k, r, c = blocks.shape
    return jnp.transpose(blocks, (1, 0, 2)).reshape(r, k * c)


def _as_array(x, name, dtype=None):
    try:
        return jnp.asarray(x, dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected an array of numbers ({e})") from None


def _as_gbar(Gbar):
    G = _as_array(Gbar, "Gbar")
    if G.ndim != 2:
        raise ValueError(f"Gbar: expected a 2-D (r, D) matrix, got shape {G.shape}")
    if not jnp.issubdtype(G.dtype, jnp.floating):
        G = G.astype(jnp.zeros(()).dtype)
    return G


def null_space(Gbar, rank=None) -> jax.Array:
    """An orthonormal basis E (D, D - r) of ker G-bar (via SVD), so U_w = {E nu - G^+ w}.

    Any basis parametrises U; the paper's Example 3 uses a non-orthonormal one. ``rank`` defaults
    to the number of rows of G-bar (full rank).

    Examples:
        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> G = rg.grasp_matrix(c)
        >>> E = rg.null_space(G)
        >>> E.shape, bool(jnp.allclose(G @ E, 0.0)), bool(jnp.allclose(E.T @ E, jnp.eye(3)))
        ((6, 3), True, True)
    """
    Gbar = _as_gbar(Gbar)
    r = Gbar.shape[0] if rank is None else rank
    _, _, Vt = jnp.linalg.svd(Gbar, full_matrices=True)
    return Vt[r:].T


def particular_solution(Gbar, w) -> jax.Array:
    """-G-bar^+ w = -G^T (G G^T)^{-1} w, the minimum-norm force change (Lemma 3.3: always in P_w).

    ``w`` may carry leading batch axes (..., r); the result is (..., D).

    Examples:
        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> G = rg.grasp_matrix(c)
        >>> w = jnp.array([1.0, 0.0, 0.2])
        >>> f = rg.particular_solution(G, w)
        >>> bool(jnp.allclose(G @ f, -w)), bool(jnp.allclose(f @ rg.null_space(G), 0.0))
        (True, True)
    """
    Gbar = _as_gbar(Gbar)
    w = _as_array(w, "w", Gbar.dtype)
    if w.shape[-1:] != (Gbar.shape[0],):
        raise ValueError(f"w: expected a trailing axis of size {Gbar.shape[0]}, got {w.shape}")
    y = jnp.linalg.solve(Gbar @ Gbar.T, jnp.moveaxis(w, -1, 0).reshape(Gbar.shape[0], -1))
    out = -(Gbar.T @ y)
    return jnp.moveaxis(out.reshape((Gbar.shape[1],) + w.shape[:-1]), 0, -1)


def plucker_lines(contacts: Contacts):
    """The contact lines (m, n) of Dellaert's note: m = p x n (scalar planar, 3-vector spatial).

    The twist constraint of contact i is (m_i, n_i)^T (omega, v) >= 0 in Dellaert's (omega, v)
    order, i.e. n_i . v + m_i . omega >= 0 in robustgrasp's (v, omega) order.

    Examples:
        Normals through the origin have zero moment m = p x n:

        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> m, n = rg.plucker_lines(c)
        >>> bool(jnp.allclose(m, 0.0)), n.shape
        (True, (3, 2))
    """
    p, n = contacts.points, contacts.normals
    m = lie.cross2(p, n) if contacts.dim == 2 else jnp.cross(p, n)
    return m, n


def equilibrium_residual(Gbar, forces) -> jax.Array:
    """||G-bar f|| / ||f||: zero for an equilibrium (internal) preload, f in ker G-bar.

    Examples:
        Equal squeezes along the three normals of Example 3 balance; a push on one does not:

        >>> ang = np.deg2rad([90.0, 210.0, 330.0])
        >>> p = np.stack([np.cos(ang), np.sin(ang)], 1)
        >>> c = rg.Contacts.planar(p, -p, mu=0.5)
        >>> G = rg.grasp_matrix(c)
        >>> f0 = jnp.array([0.0, 1.0, 0.0, 1.0, 0.0, 1.0])  # (f^t, f^n) per contact
        >>> float(rg.equilibrium_residual(G, f0)) < 1e-12
        True
        >>> round(float(rg.equilibrium_residual(G, jnp.array([0.0, 1.0, 0, 0, 0, 0]))), 6)
        1.0
    """
    Gbar = _as_gbar(Gbar)
    f = _as_array(forces, "forces", Gbar.dtype)
    if f.shape[-1:] != (Gbar.shape[1],):
        raise ValueError(f"forces: expected a trailing axis of size {Gbar.shape[1]}, got "
                         f"{f.shape}")
    nf = jnp.maximum(jnp.linalg.norm(f, axis=-1), jnp.finfo(f.dtype).tiny)
    return jnp.linalg.norm(f @ Gbar.T, axis=-1) / nf
