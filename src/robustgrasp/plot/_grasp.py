"""Grasp figures: the object, contacts, friction cones, preload forces and worst-case forces.

matplotlib is imported inside the functions, so ``import robustgrasp.plot`` costs nothing.
Forces are drawn as the force the finger applies *to the object* at the contact point (pointing
into the object for a normal push), scaled so that the largest drawn force is ``force_length`` of
the object's size.
"""

from __future__ import annotations

import math

import numpy as np

from ._axes import check_axes

__all__ = ["plot_grasp", "plot_history", "worst_case_forces"]


def _unpack(grasp):
    from .._synthesis import GraspDesign

    if isinstance(grasp, GraspDesign):
        if grasp.contacts is None:
            raise ValueError("design: an infeasible design has no contacts to draw")
        return (grasp.shape, grasp.contacts, np.asarray(grasp.preload, np.float64),
                grasp.wrenches, grasp.stiffness_ratio)
    try:
        shape, contacts, preload = grasp
    except (TypeError, ValueError) as e:
        raise ValueError(
            "design: expected a GraspDesign or a (shape, contacts, preload) tuple"
        ) from e
    f0 = None if preload is None else np.asarray(preload, np.float64)
    return shape, contacts, f0, None, math.inf


def worst_case_forces(contacts, preload, wrenches, stiffness_ratio=math.inf):
    """Per contact, the bound force f0 + b (b over all bound points at all wrench vertices) that
    uses the most friction: the largest ||f^t|| - mu f^n (the bound is linear in the wrench,
    so a vertex of W attains it).

    Returns:
        (k, c) contact-frame force coordinates of the worst force at each contact [N].

    Examples:
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.0, 1 / 3, 2 / 3]), mu=0.8)
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> f0 = np.asarray(rg.min_preload(c, W).forces)          # the exact minimal robust preload
        >>> F = rg.plot.worst_case_forces(c, f0, W)                # (k, 2): (f^t, f^n) per contact
        >>> F.shape, bool(np.all(np.abs(F[:, 0]) <= 0.8 * F[:, 1] + 1e-9))   # inside the cones
        ((3, 2), True)
    """
    from .._certify import numpy_bound_maps, numpy_grasp_matrix

    G = numpy_grasp_matrix(contacts)
    A, _, _ = numpy_bound_maps(G, stiffness_ratio)
    V = np.asarray(wrenches.require_vertices(), np.float64)
    f0 = np.asarray(preload, np.float64)
    pts = f0 + np.einsum("ndr,jr->njd", A, V).reshape(-1, G.shape[1])
    pts = np.concatenate([pts, f0[None]])
    ni, ti = contacts.normal_index, contacts.tangent_index
    mu = np.asarray(contacts.mu, np.float64)
    ft = np.linalg.norm(pts[:, ti], axis=-1) if ti.shape[1] else np.zeros((pts.shape[0], len(ni)))
    use = ft - mu * pts[:, ni]
    worst = np.argmax(use, axis=0)
    c = len(contacts.coords)
    return np.stack([pts[worst[i], i * c:(i + 1) * c] for i in range(contacts.k)])


def _to_object(contacts, coords):
    """(k, c) contact-frame coordinates -> (k, d) force vectors in the object frame."""
    F = np.asarray(contacts.frames, np.float64)
    names = contacts.coords
    out = np.zeros((contacts.k, contacts.dim))
    for j, name in enumerate(names):
        if name == "tau":
            continue
        col = {"t": 0, "t1": 0, "t2": 1, "n": contacts.dim - 1}[name]
        out += coords[:, j, None] * F[:, :, col]
    return out


def _surface_grid(shape, n_lon=32, n_lat=17):
    """(n_lat, n_lon + 1, 3) points of a spatial shape on a (longitude, colatitude) grid."""
    import jax

    u1 = np.linspace(0.0, 1.0, n_lon + 1)
    u2 = np.linspace(0.0, 1.0, n_lat)
    U = np.stack(np.meshgrid(u1, u2), -1).reshape(-1, 2)
    pts, _ = jax.vmap(shape.boundary)(U)
    return np.asarray(pts, np.float64).reshape(n_lat, n_lon + 1, 3)


def _cone_lines(p, n, t1, mu, length, n_gen=8):
    """Generator segments and the rim circle of the cone of pushing forces at p, drawn outside
    the object (along -n): half-angle atan(mu)."""
    t2 = np.cross(n, t1)
    h = length / math.sqrt(1.0 + mu * mu)  # slant length = length
    ang = np.linspace(0, 2 * np.pi, 41)
    rim = p - h * n + (h * mu) * (np.cos(ang)[:, None] * t1 + np.sin(ang)[:, None] * t2)
    gens = [np.stack([p, rim[i]]) for i in range(0, 40, 40 // n_gen)]
    return gens, rim


_LABELS = {"preload": "preload f0", "worst": "worst case f0 + b"}


def _drawn_forces(contacts, f0, W, kappa, show_worst):
    """{"preload": (k, d), ["worst": (k, d)]} object-frame forces to draw [N]."""
    forces = {}
    if f0 is not None:
        c = len(contacts.coords)
        forces["preload"] = _to_object(contacts, f0.reshape(contacts.k, c))
        if show_worst and W is not None and W.is_polytope:
            forces["worst"] = _to_object(contacts, worst_case_forces(contacts, f0, W, kappa))
    return forces


def _force_scale(forces, force_length, size):
    """Arrow length per newton: the largest drawn force is ``force_length`` x size long."""
    fmax = max([np.max(np.linalg.norm(v, axis=-1)) for v in forces.values()] + [1e-300])
    return force_length * size / fmax


# ------------------------------------------------------------------------------ planar layers
def _planar_object(ax, outline):
    """The filled outline and the object origin."""
    closed = np.concatenate([outline, outline[:1]])
    ax.fill(closed[:, 0], closed[:, 1], color="0.9", zorder=0)
    ax.plot(closed[:, 0], closed[:, 1], color="0.3", lw=1.2)
    ax.plot([0], [0], "+", color="0.5")


def _planar_cones(ax, P, N, mu, size):
    """Each friction cone as its two edges, drawn outside the object (behind the contact)."""
    T = np.stack([N[:, 1], -N[:, 0]], -1)
    L = 0.35 * size
    for i in range(len(P)):
        for sgn in (-1, 1):
            e = N[i] + sgn * mu[i] * T[i]
            e = e / np.linalg.norm(e)
            ax.plot([P[i, 0], P[i, 0] - L * e[0]], [P[i, 1], P[i, 1] - L * e[1]],
                    color="tab:green", lw=0.8, alpha=0.8)


def _planar_forces(ax, P, forces, scale):
    """Preload and worst-case forces as arrows ending at the contacts, one legend entry each."""
    for name, style in (("preload", dict(color="tab:blue", lw=2.0)),
                        ("worst", dict(color="tab:red", lw=1.2, ls="--"))):
        if name not in forces:
            continue
        Fv = forces[name] * scale
        for i in range(len(P)):
            ax.annotate("", xy=P[i], xytext=P[i] - Fv[i],
                        arrowprops=dict(arrowstyle="->", **style))
        ax.plot([], [], label=_LABELS[name], **style)


def _planar_contacts(ax, P, N, size):
    """The contact points and their indices (just inside the object)."""
    ax.plot(P[:, 0], P[:, 1], "o", color="k", ms=5, label="contacts")
    for i in range(len(P)):
        ax.annotate(str(i), P[i] + 0.04 * size * (-N[i]), ha="center", va="center",
                    fontsize=9)


def _planar_frame(ax, outline, size):
    """Equal aspect, limits padded by 0.55 size around the outline, axis labels."""
    ax.set_aspect("equal")
    pad = 0.55 * size
    ax.set_xlim(outline[:, 0].min() - pad, outline[:, 0].max() + pad)
    ax.set_ylim(outline[:, 1].min() - pad, outline[:, 1].max() + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _draw_planar(ax, outline, P, N, mu, size, forces, scale, friction):
    _planar_object(ax, outline)
    if friction:
        _planar_cones(ax, P, N, mu, size)
    _planar_forces(ax, P, forces, scale)
    _planar_contacts(ax, P, N, size)
    _planar_frame(ax, outline, size)


# ----------------------------------------------------------------------------- spatial layers
def _spatial_object(ax, shape):
    """The surface as a wireframe on a longitude x colatitude grid."""
    grid = _surface_grid(shape)
    ax.plot_wireframe(grid[..., 0], grid[..., 1], grid[..., 2], color="0.55", lw=0.4,
                      alpha=0.6)


def _spatial_cones(ax, P, N, frames, mu, size):
    """Each friction cone as 8 generators and a rim of slant length 0.3 size."""
    for i in range(len(P)):
        gens, rim = _cone_lines(P[i], N[i], frames[i][:, 0], mu[i], 0.3 * size)
        for g in gens:
            ax.plot(g[:, 0], g[:, 1], g[:, 2], color="tab:green", lw=0.7, alpha=0.8)
        ax.plot(rim[:, 0], rim[:, 1], rim[:, 2], color="tab:green", lw=0.7, alpha=0.8,
                label="friction cones" if i == 0 else None)


def _spatial_forces(ax, P, forces, scale):
    """Preload and worst-case forces as 3-D arrows ending at the contacts."""
    for name, style in (("preload", dict(color="tab:blue", lw=2.0)),
                        ("worst", dict(color="tab:red", lw=1.3))):
        if name not in forces:
            continue
        Fv = forces[name] * scale
        S0 = P - Fv
        ax.quiver(S0[:, 0], S0[:, 1], S0[:, 2], Fv[:, 0], Fv[:, 1], Fv[:, 2],
                  arrow_length_ratio=0.2, label=_LABELS[name], **style)


def _spatial_contacts(ax, P, N, size):
    """The contact points and their indices (inside the object)."""
    ax.scatter(P[:, 0], P[:, 1], P[:, 2], color="k", s=25, depthshade=False,
               label="contacts")
    for i in range(len(P)):
        q = P[i] - 0.08 * size * N[i]
        ax.text(q[0], q[1], q[2], str(i), fontsize=9)


def _spatial_frame(ax, outline, size):
    """A cube around the outline padded by 0.45 size, unit box aspect, axis labels."""
    lo, hi = outline.min(0), outline.max(0)
    mid, half = (lo + hi) / 2, 0.5 * float(np.max(hi - lo)) + 0.45 * size
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _draw_spatial(ax, shape, contacts, outline, P, N, mu, size, forces, scale, friction):
    _spatial_object(ax, shape)
    if friction:
        _spatial_cones(ax, P, N, np.asarray(contacts.frames, np.float64), mu, size)
    _spatial_forces(ax, P, forces, scale)
    _spatial_contacts(ax, P, N, size)
    _spatial_frame(ax, outline, size)


def _default_title(grasp, shape, contacts):
    """A summary of a GraspDesign (shape, k, kappa, required preload, status); None otherwise."""
    from .._synthesis import GraspDesign

    if not isinstance(grasp, GraspDesign):
        return None
    kap = "inf" if math.isinf(grasp.stiffness_ratio) else f"{grasp.stiffness_ratio:g}"
    return (f"{type(shape).__name__}, k = {contacts.k}, kappa = {kap}: required "
            f"preload {float(grasp.value):.4g} N ({grasp.status})")


def plot_grasp(grasp, ax=None, wrenches=None, stiffness_ratio=None, show_cones=True,
               show_worst=True, force_length=0.6, title=None):
    """Draw a grasp: object, contacts, friction cones, preloads, worst-case forces.

    Planar designs are drawn on 2-D axes (outline, cones as two edges); spatial ones on 3-D
    axes: the object surface as a wireframe (``shape.boundary`` on a longitude x colatitude
    grid), the contact points with their indices, each friction cone as a wire cone of
    half-angle atan(mu) outside the object, and the forces as arrows ending at the contacts.

    Args:
        grasp: a :class:`robustgrasp.GraspDesign`, or a tuple ``(shape, contacts, preload)``
            (preload (D,) or None).
        ax: matplotlib axes: 2-D for a planar design, 3-D (``projection="3d"``) for a spatial
            one; created when None. A wrong one is a ``ValueError`` before any computation.
        wrenches: W for the worst-case forces (default: the design's).
        stiffness_ratio: kappa for the worst-case forces (default: the design's).
        show_cones, show_worst: draw the friction cones / the worst-case forces f0 + b.
        force_length: length of the largest drawn force, as a fraction of the object's size.
        title: axes title (default: a summary of the design).

    Returns:
        The axes.

    Examples:
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.0, 1 / 3, 2 / 3]), mu=0.8)
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> f0 = np.asarray(rg.min_preload(c, W).forces)          # the exact minimal robust preload
        >>> ax = rg.plot.plot_grasp((ell, c, f0), wrenches=W)
        >>> ax.get_aspect()
        1.0
    """
    shape, contacts, f0, W, kappa = _unpack(grasp)
    dim = contacts.dim
    check_axes(ax, dim == 3, f"a {'spatial' if dim == 3 else 'planar'} grasp")
    import matplotlib.pyplot as plt

    W = wrenches if wrenches is not None else W
    kappa = stiffness_ratio if stiffness_ratio is not None else kappa
    if ax is None:
        fig = plt.figure(figsize=(6, 5))
        ax = fig.add_subplot(111, projection="3d" if dim == 3 else None)
    P = np.asarray(contacts.points, np.float64)
    N = np.asarray(contacts.normals, np.float64)
    mu = np.asarray(contacts.mu, np.float64)
    outline = np.asarray(shape.sample_boundary(400 if dim == 2 else 600), np.float64)
    size = float(np.max(np.ptp(outline, axis=0)))
    forces = _drawn_forces(contacts, f0, W, kappa, show_worst)
    scale = _force_scale(forces, force_length, size)
    friction = show_cones and contacts.model != "frictionless"
    if dim == 2:
        _draw_planar(ax, outline, P, N, mu, size, forces, scale, friction)
    else:
        _draw_spatial(ax, shape, contacts, outline, P, N, mu, size, forces, scale, friction)
    ax.legend(loc="upper right", fontsize=8)
    if title is None:
        title = _default_title(grasp, shape, contacts)
    if title:
        ax.set_title(title, fontsize=10)
    return ax


def plot_history(design, ax=None):
    """Best required preload [N] against the optimisation iteration (sampling, then gradient).

    Returns:
        The axes.

    Examples:
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> design = rg.synthesize(ell, 3, W, mu=0.8, search=rg.CEM(n_samples=64, n_iters=2))
        >>> ax = rg.plot.plot_history(design)
        >>> ax.get_ylabel()
        'best required preload [N]'
    """
    check_axes(ax, False, "the optimisation history")
    import matplotlib.pyplot as plt

    h = design.history or {}
    best = np.asarray(h.get("best", []), np.float64)
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    if best.size == 0:
        ax.set_title("no history")
        return ax
    phase = np.asarray(h.get("phase", np.zeros(best.size)), int)
    it = np.arange(best.size)
    for ph, color, label in ((0, "tab:orange", "sampling (CEM)"), (1, "tab:blue", "gradient")):
        sel = phase == ph
        if np.any(sel):
            ax.plot(it[sel], np.where(np.isfinite(best[sel]), best[sel], np.nan), ".-",
                    color=color, label=label, ms=3)
    ax.set_xlabel("iteration")
    ax.set_ylabel("best required preload [N]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax
