"""Lie-group helpers for SO(2), SE(2), SO(3), SE(3): hat, vee, Adjoint, wrench maps.

Conventions (Dellaert's contacts note, with the coordinate order chosen so that wrenches and
twists pair by a plain dot product — power = w . xi):

* twists are ordered (v, omega): SE(2) xi = (v_x, v_y, omega), SE(3) xi = (v, omega);
* wrenches are ordered (f, tau): planar (f_x, f_y, tau), spatial (f, tau), torque about the origin
  of the frame they are expressed in;
* a pose T = (R, p) maps frame-c coordinates to frame-o coordinates: x_o = R x_c + p.

Everything is pure ``jax.numpy`` on a single item; batch with ``jax.vmap``.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = [
    "J2",
    "rot2",
    "so2_hat",
    "so2_vee",
    "so3_hat",
    "so3_vee",
    "se2_hat",
    "se2_vee",
    "se3_hat",
    "se3_vee",
    "se2_adjoint",
    "se3_adjoint",
    "wrench_map",
    "cross2",
]

#: The planar quarter turn J = [[0, -1], [1, 0]]: n = J t.
J2 = ((0.0, -1.0), (1.0, 0.0))


def rot2(theta):
    """Planar rotation matrix R(theta), shape (2, 2).

    Examples:
        >>> R = rg.lie.rot2(math.pi / 2)   # a quarter turn maps x to y
        >>> (np.round(np.asarray(R @ jnp.array([1.0, 0.0])), 12) + 0.0).tolist()
        [0.0, 1.0]
    """
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.array([[c, -s], [s, c]])


def cross2(a, b):
    """Planar cross product a x b = a_x b_y - a_y b_x (a scalar), broadcasting over leading axes.

    Examples:
        >>> float(rg.lie.cross2(jnp.array([1.0, 0.0]), jnp.array([0.0, 2.0])))
        2.0
    """
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def so2_hat(omega):
    """so(2) hat: omega -> [[0, -omega], [omega, 0]].

    Examples:
        >>> np.asarray(rg.lie.so2_hat(3.0)).tolist()
        [[0.0, -3.0], [3.0, 0.0]]
    """
    omega = jnp.asarray(omega)
    z = jnp.zeros_like(omega)
    return jnp.array([[z, -omega], [omega, z]])


def so2_vee(Omega):
    """Inverse of :func:`so2_hat`.

    Examples:
        >>> float(rg.lie.so2_vee(rg.lie.so2_hat(3.0)))
        3.0
    """
    return Omega[1, 0]


def so3_hat(omega):
    """so(3) hat: the skew matrix with hat(a) @ b = a x b.

    Examples:
        >>> a, b = jnp.array([1.0, 2.0, 3.0]), jnp.array([-1.0, 0.5, 2.0])
        >>> bool(np.allclose(rg.lie.so3_hat(a) @ b, np.cross(a, b)))
        True
    """
    wx, wy, wz = omega[0], omega[1], omega[2]
    z = jnp.zeros_like(wx)
    return jnp.array([[z, -wz, wy], [wz, z, -wx], [-wy, wx, z]])


def so3_vee(Omega):
    """Inverse of :func:`so3_hat`.

    Examples:
        >>> np.asarray(rg.lie.so3_vee(rg.lie.so3_hat(jnp.array([1.0, 2.0, 3.0])))).tolist()
        [1.0, 2.0, 3.0]
    """
    return jnp.array([Omega[2, 1], Omega[0, 2], Omega[1, 0]])


def se2_hat(xi):
    """se(2) hat of xi = (v_x, v_y, omega): [[hat(omega), v], [0, 0]], shape (3, 3).

    Examples:
        >>> np.asarray(rg.lie.se2_hat(jnp.array([1.0, 2.0, 0.5]))).tolist()
        [[0.0, -0.5, 1.0], [0.5, 0.0, 2.0], [0.0, 0.0, 0.0]]
    """
    top = jnp.concatenate([so2_hat(xi[2]), xi[:2, None]], axis=1)
    return jnp.concatenate([top, jnp.zeros((1, 3), top.dtype)], axis=0)


def se2_vee(X):
    """Inverse of :func:`se2_hat`.

    Examples:
        >>> np.asarray(rg.lie.se2_vee(rg.lie.se2_hat(jnp.array([1.0, 2.0, 0.5])))).tolist()
        [1.0, 2.0, 0.5]
    """
    return jnp.array([X[0, 2], X[1, 2], X[1, 0]])


def se3_hat(xi):
    """se(3) hat of xi = (v, omega): [[hat(omega), v], [0, 0]], shape (4, 4).

    Examples:
        >>> X = rg.lie.se3_hat(jnp.array([1.0, 2.0, 3.0, 0.0, 0.0, 1.0]))   # v, then omega = z
        >>> X.shape, np.asarray(X[:3, 3]).tolist(), np.asarray(X[1, 0]).item()
        ((4, 4), [1.0, 2.0, 3.0], 1.0)
    """
    top = jnp.concatenate([so3_hat(xi[3:]), xi[:3, None]], axis=1)
    return jnp.concatenate([top, jnp.zeros((1, 4), top.dtype)], axis=0)


def se3_vee(X):
    """Inverse of :func:`se3_hat`.

    Examples:
        >>> xi = jnp.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
        >>> bool(np.allclose(rg.lie.se3_vee(rg.lie.se3_hat(xi)), xi))
        True
    """
    return jnp.concatenate([X[:3, 3], so3_vee(X[:3, :3])])


def se2_adjoint(R, p):
    """Adjoint of T = (R, p) in SE(2) acting on twists (v, omega): [[R, -J p], [0, 1]].

    Examples:
        A unit rotation rate about the origin of frame c (at p = (1, 0) in frame o), expressed in
        frame o: the same omega, and the point at o's origin moves with omega x (0 - p) = (0, -1):

        >>> Ad = rg.lie.se2_adjoint(jnp.eye(2), jnp.array([1.0, 0.0]))
        >>> (np.asarray(Ad @ jnp.array([0.0, 0.0, 1.0])) + 0.0).tolist()
        [0.0, -1.0, 1.0]
    """
    col = jnp.array([p[1], -p[0]])
    top = jnp.concatenate([R, col[:, None]], axis=1)
    bottom = jnp.array([[0.0, 0.0, 1.0]], dtype=top.dtype)
    return jnp.concatenate([top, bottom], axis=0)


def se3_adjoint(R, p):
    """Adjoint of T = (R, p) in SE(3) acting on twists (v, omega): [[R, hat(p) R], [0, R]].

    Examples:
        >>> R, p = jnp.eye(3), jnp.array([1.0, 0.0, 0.0])
        >>> Ad = rg.lie.se3_adjoint(R, p)
        >>> (np.asarray(Ad @ jnp.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])) + 0.0).tolist()
        [0.0, -1.0, 0.0, 0.0, 0.0, 1.0]
    """
    top = jnp.concatenate([R, so3_hat(p) @ R], axis=1)
    bottom = jnp.concatenate([jnp.zeros_like(R), R], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def wrench_map(R, p):
    """Ad^T of T^{-1}: maps a wrench in frame c (pose T = (R, p) in frame o) to frame o.

    This is the matrix of Dellaert's grasp map, G_i = Ad^T_{T_oc^{-1}} B_i: planar (3, 3) when R is
    2x2, spatial (6, 6) when R is 3x3. For a force f_c at the origin of frame c it gives
    (R f_c, p x R f_c).

    Examples:
        A unit force along x at p = (0, 1) in a frame aligned with the object's: the force and its
        torque p x f = -1 about the object origin:

        >>> M = rg.lie.wrench_map(jnp.eye(2), jnp.array([0.0, 1.0]))
        >>> (np.asarray(M @ jnp.array([1.0, 0.0, 0.0])) + 0.0).tolist()
        [1.0, 0.0, -1.0]
    """
    if R.shape == (2, 2):
        # T^{-1} = (R^T, -R^T p) and Ad^T of it, written out.
        Rinv = R.T
        return se2_adjoint(Rinv, -Rinv @ p).T
    if R.shape == (3, 3):
        Rinv = R.T
        return se3_adjoint(Rinv, -Rinv @ p).T
    raise ValueError(f"R: expected shape (2, 2) or (3, 3), got {R.shape}")
