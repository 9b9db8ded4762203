"""Contact kinematics on SO(2), SO(3), SE(2), SE(3): constraints, contact modes, Reuleaux.

F. Dellaert's lecture note *Contacts* (listed in the references of the documentation's theory
page), section 1, in robustgrasp's conventions (``robustgrasp.lie``):
twists are ordered (v, omega), so the planar twist is xi = (v_x, v_y, omega) and the spatial one
xi = (v, omega); the rotation groups use omega alone (SO(2): a scalar, SO(3): a 3-vector). The
velocity of the material point p of the object is

    SO(2): omega J p    SO(3): omega x p    SE(2): v + omega J p    SE(3): v + omega x p,

computed through the hat maps, (hat(xi) [p; 1])[:d]. Contact i (point p_i, inward normal n_i,
object frame) allows the twist iff n_i . v_{p_i} >= 0 (eq. (1.1)), which is linear in xi:

    SO(2): m_i omega >= 0          SO(3): m_i . omega >= 0
    SE(2): n_i . v + m_i omega >= 0  SE(3): n_i . v + m_i . omega >= 0,   m_i = p_i x n_i,

i.e. (n_i, m_i) . xi >= 0: the contact screw (Plucker line (m, n) of the note, reordered) paired
with the twist. The twist cone of first-order analysis is T = supp(W), W = pos{(n_i, m_i)}
(Mason, lecture 13).

Contact modes of a twist (per contact): ``BREAKING`` (n . v_p > 0), ``ROLLING`` (v_p = 0),
``SLIDING`` (n . v_p = 0, v_p != 0; planar: ``SLIDING_RIGHT`` when the material point moves along
+t, t = (n_y, -n_x), which is to the right looking along the inward normal; ``SLIDING_LEFT``
along -t) and ``PENETRATING`` (n . v_p < 0: the twist violates this contact). "= 0" means
|.| <= feas_tol(dtype) * (|v| + |omega| |p|) (the velocity scale at that point).

Planar Reuleaux construction. A twist with omega != 0 is a rotation about its instantaneous
rotation centre (IRC) c, v + omega J c = 0. Then v_p = omega J (p - c), and contact i allows it
iff omega ((p_i - c) x n_i) >= 0, i.e. omega (m_i - c x n_i) >= 0: positive (ccw) IRCs lie to the
left of the directed contact line, negative (cw) ones to the right (Dellaert 1.3). Translations
(IRC at infinity) are not part of the construction.

The functions on arrays are pure ``jax.numpy``, one item unbatched: batch them with ``jax.vmap``.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from . import cones, lie
from ._contacts import Contacts
from ._numerics import feas_tol
from ._status import ContactMode

__all__ = [
    "GROUPS",
    "PENETRATING",
    "ROLLING",
    "BREAKING",
    "SLIDING",
    "SLIDING_LEFT",
    "SLIDING_RIGHT",
    "MODE_NAMES",
    "twist_dim",
    "point_velocity",
    "constraint_matrix",
    "contact_constraint",
    "classify",
    "twist_cone",
    "irc_twist",
    "irc_constraint",
    "reuleaux",
]

Group = Literal["SO2", "SO3", "SE2", "SE3"]
GROUPS = ("SO2", "SO3", "SE2", "SE3")

#: contact modes: members of :class:`robustgrasp.ContactMode` (ints, as :func:`classify` returns)
PENETRATING = ContactMode.PENETRATING
ROLLING = ContactMode.ROLLING
BREAKING = ContactMode.BREAKING
SLIDING = ContactMode.SLIDING
SLIDING_LEFT = ContactMode.SLIDING_LEFT
SLIDING_RIGHT = ContactMode.SLIDING_RIGHT
#: code -> readable name ("sliding left"); ``ContactMode.labels(codes)`` maps whole arrays
MODE_NAMES = {m: m.label.replace("_", " ") for m in ContactMode}


def _point_dim(group: str) -> int:
    if group not in GROUPS:
        raise ValueError(f"group: expected one of {GROUPS}, got {group!r}")
    return 2 if group in ("SO2", "SE2") else 3


def twist_dim(group: str) -> int:
    """Number of twist coordinates: SO(2) 1, SO(3) 3, SE(2) 3, SE(3) 6.

    Examples:
        >>> rg.kinematics.twist_dim("SE2"), rg.kinematics.twist_dim("SE3")
        (3, 6)
    """
    return {"SO2": 1, "SO3": 3, "SE2": 3, "SE3": 6}[_check_group(group)]


def _check_group(group: str) -> str:
    _point_dim(group)
    return group


def _default_group(contacts: Contacts, group: str | None) -> str:
    if not isinstance(contacts, Contacts):
        raise ValueError(f"contacts: expected a robustgrasp.Contacts, got "
                         f"{type(contacts).__name__}")
    if group is None:
        return "SE2" if contacts.dim == 2 else "SE3"
    if _point_dim(group) != contacts.dim:
        raise ValueError(
            f"group: {group} acts on {_point_dim(group)}-D points but the contacts are "
            f"{contacts.dim}-D"
        )
    return group


def _check_twist(xi, group: str):
    xi = jnp.asarray(xi)
    nd = twist_dim(group)
    if group == "SO2" and xi.shape == ():
        xi = xi[None]
    if xi.shape != (nd,):
        raise ValueError(
            f"xi: a {group} twist has shape ({nd},) (ordered (v, omega)), got {xi.shape}; "
            "batch with jax.vmap"
        )
    return xi


def point_velocity(xi, p, group: str = "SE2") -> jax.Array:
    """Velocity of the material point p under twist xi, through the group's hat map.

    Args:
        xi: twist: SO(2) (omega,) or scalar, SO(3) (3,) omega, SE(2) (v_x, v_y, omega),
            SE(3) (v, omega).
        p: (d,) point in the frame the twist is expressed in (the object frame).
        group: "SO2", "SO3", "SE2" or "SE3".

    Returns:
        (d,) velocity [m/s for xi in (m/s, rad/s)].

    Examples:
        A unit rotation rate (ccw) moves the point (1, 0) with velocity (0, 1):

        >>> v = rg.kinematics.point_velocity(jnp.array([0.0, 0.0, 1.0]), jnp.array([1.0, 0.0]))
        >>> (np.asarray(v) + 0.0).tolist()
        [0.0, 1.0]
    """
    xi = _check_twist(xi, group)
    p = jnp.asarray(p, xi.dtype)
    d = _point_dim(group)
    if p.shape != (d,):
        raise ValueError(f"p: expected shape ({d},) for {group}, got {p.shape}")
    if group == "SO2":
        return lie.so2_hat(xi[0]) @ p
    if group == "SO3":
        return lie.so3_hat(xi) @ p
    ph = jnp.concatenate([p, jnp.ones((1,), p.dtype)])
    hat = lie.se2_hat(xi) if group == "SE2" else lie.se3_hat(xi)
    return (hat @ ph)[:d]


def constraint_matrix(contacts: Contacts, group: str | None = None) -> jax.Array:
    """Rows (n_i, m_i) restricted to the group's twist coordinates: A xi >= 0 (module docstring).

    Returns:
        (k, twist_dim): SO(2) (m_i,), SO(3) m_i, SE(2) (n_i, m_i), SE(3) (n_i, m_i);
        m_i = p_i x n_i, moment about the object origin.

    Examples:
        >>> from robustgrasp import kinematics as kin
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> (np.asarray(kin.constraint_matrix(c)) + 0.0).tolist()   # rows (n_i, p_i x n_i)
        [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    """
    group = _default_group(contacts, group)
    p, n = contacts.points, contacts.normals
    m = lie.cross2(p, n)[..., None] if contacts.dim == 2 else jnp.cross(p, n)
    if group in ("SO2", "SO3"):
        return m
    return jnp.concatenate([n, m], axis=-1)


def contact_constraint(xi, contacts: Contacts, group: str | None = None) -> jax.Array:
    """n_i . v_{p_i}(xi) for each contact: >= 0 where the twist is allowed (eq. (1.1)).

    Computed from the point velocities (hat maps), equal to ``constraint_matrix @ xi``.

    Args:
        xi: one twist (see :func:`point_velocity`).
        contacts: k contacts (points, inward normals).
        group: default "SE2" for planar contacts, "SE3" for spatial.

    Returns:
        (k,) normal separation velocities.

    Examples:
        >>> from robustgrasp import kinematics as kin
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> xi = jnp.array([0.0, 1.0, 0.0])          # translate along +y, between the fingers
        >>> (np.asarray(kin.contact_constraint(xi, c)) + 0.0).tolist()
        [0.0, 0.0]
        >>> (np.asarray(kin.contact_constraint(jnp.array([1.0, 0.0, 0.0]), c)) + 0.0).tolist()
        [-1.0, 1.0]
    """
    group = _default_group(contacts, group)
    xi = _check_twist(xi, group)
    vel = jax.vmap(lambda p: point_velocity(xi, p, group))(contacts.points)
    return jnp.sum(vel * contacts.normals, axis=-1)


def classify(xi, contacts: Contacts, group: str | None = None, tol: float | None = None):
    """Contact mode of each contact under the twist xi (module docstring for the codes).

    Args:
        xi: one twist.
        contacts: k contacts.
        group: as in :func:`contact_constraint`.
        tol: relative tolerance; default feas_tol of xi's dtype.

    Returns:
        (k,) int32 codes of :class:`robustgrasp.ContactMode`: PENETRATING, ROLLING, BREAKING,
        SLIDING (spatial) or SLIDING_LEFT / SLIDING_RIGHT (planar); ``ContactMode.labels(codes)``
        names a whole batch. Jit/vmap-able (no gradient: piecewise constant).

    Examples:
        >>> from robustgrasp import kinematics as kin
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> [kin.MODE_NAMES[int(m)] for m in kin.classify(jnp.array([1.0, 0.0, 0.0]), c)]
        ['penetrating', 'breaking']
        >>> [kin.MODE_NAMES[int(m)] for m in kin.classify(jnp.array([0.0, 1.0, 0.0]), c)]
        ['sliding right', 'sliding left']
    """
    group = _default_group(contacts, group)
    xi = _check_twist(xi, group)
    tol = feas_tol(xi.dtype) if tol is None else tol
    vel = jax.vmap(lambda p: point_velocity(xi, p, group))(contacts.points)  # (k, d)
    vn = jnp.sum(vel * contacts.normals, axis=-1)
    if group in ("SO2", "SO3"):
        lin_speed = jnp.zeros((), xi.dtype)
        omega = xi
    else:
        d = contacts.dim
        lin_speed = jnp.linalg.norm(xi[:d])
        omega = xi[d:]
    scale = lin_speed + jnp.linalg.norm(omega) * jnp.linalg.norm(contacts.points, axis=-1)
    eps = tol * jnp.maximum(scale, jnp.finfo(xi.dtype).tiny)
    vt = vel - vn[:, None] * contacts.normals
    speed_t = jnp.linalg.norm(vt, axis=-1)
    if contacts.dim == 2:
        along_t = jnp.sum(vel * contacts.tangents, axis=-1)
        slide = jnp.where(along_t > 0, SLIDING_RIGHT, SLIDING_LEFT)
    else:
        slide = jnp.full(vn.shape, SLIDING)
    on_surface = jnp.where(speed_t <= eps, ROLLING, slide)
    mode = jnp.where(vn > eps, BREAKING, jnp.where(vn < -eps, PENETRATING, on_surface))
    return mode.astype(jnp.int32)


def twist_cone(contacts: Contacts, group: str | None = None) -> cones.Cone:
    """T = supp(W), the twists allowed to first order by all contacts (Mason, lecture 13).

    W = pos{(n_i, m_i)} (the frictionless contact wrenches, restricted to the group's
    coordinates); T = cap half((n_i, m_i)) in face form, exact. Analysis (numpy) object.

    Examples:
        >>> from robustgrasp import kinematics as kin
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> T = kin.twist_cone(c)                      # the twists both contacts allow
        >>> bool(T.contains(np.array([0.0, 1.0, 0.0]))), bool(T.contains(np.array([1.0, 0.0, 0.0])))
        (True, False)
    """
    a = np.asarray(constraint_matrix(contacts, group), dtype=np.float64)
    return cones.pos(a).polar()


# ----------------------------------------------------------------------------- Reuleaux
def irc_twist(c, omega) -> jax.Array:
    """The planar twist (v, omega) with instantaneous rotation centre c: v = -omega J c.

    Examples:
        >>> (np.asarray(rg.kinematics.irc_twist(jnp.array([1.0, 0.0]), 1.0)) + 0.0).tolist()
        [0.0, -1.0, 1.0]
    """
    c = jnp.asarray(c)
    omega = jnp.asarray(omega, c.dtype)
    v = -omega * jnp.array([-c[1], c[0]], c.dtype)
    return jnp.concatenate([v, omega[None]])


def irc_constraint(c, omega, contacts: Contacts) -> jax.Array:
    """omega ((p_i - c) x n_i) for each contact: >= 0 iff rotation about c allowed (smooth).

    Equal to ``contact_constraint(irc_twist(c, omega), contacts)``; written in closed form so the
    Reuleaux labels do not depend on building the twist.

    Args:
        c: (2,) IRC in the object frame. omega: signed angular velocity (+ ccw).
        contacts: k planar contacts.

    Returns:
        (k,).

    Examples:
        >>> from robustgrasp import kinematics as kin
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> (np.asarray(kin.irc_constraint(jnp.array([0.0, 1.0]), 1.0, c)) + 0.0).tolist()
        [-1.0, 1.0]
    """
    if contacts.dim != 2:
        raise ValueError("contacts: the Reuleaux construction is planar (2-D contacts)")
    c = jnp.asarray(c, contacts.points.dtype)
    if c.shape != (2,):
        raise ValueError(f"c: expected one point of shape (2,), got {c.shape}; use jax.vmap")
    return omega * lie.cross2(contacts.points - c[None, :], contacts.normals)


def reuleaux(c, contacts: Contacts, tol: float | None = None):
    """Which rotation senses about the IRC c are feasible (Reuleaux's method).

    Args:
        c: (2,) candidate IRC (vmap over a grid; :func:`robustgrasp.plot.plot_reuleaux` does).
        contacts: k planar contacts.
        tol: relative tolerance on the constraint (default feas_tol), scaled by the contact's
            distance |p_i - c| so points on a contact line count as feasible (sliding).

    Returns:
        (ccw_ok, cw_ok): booleans, rotation with omega = +1 (resp. -1) about c allowed by all
        contacts (every contact breaking, sliding or rolling). Both hold only on all the contact
        lines at once.

    Examples:
        >>> from robustgrasp import kinematics as kin
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> ccw, cw = kin.reuleaux(jnp.array([0.0, 1.0]), c)   # rotations about (0, 1)
        >>> bool(ccw), bool(cw)
        (False, False)
        >>> ccw, cw = kin.reuleaux(jnp.array([0.0, 0.0]), c)   # on both contact lines
        >>> bool(ccw), bool(cw)
        (True, True)
    """
    tol = feas_tol(contacts.points.dtype) if tol is None else tol
    g = irc_constraint(c, 1.0, contacts)
    scale = tol * jnp.linalg.norm(contacts.points - jnp.asarray(c)[None, :], axis=-1)
    return jnp.all(g >= -scale), jnp.all(-g >= -scale)
