"""Pictures of P_w in null-space coordinates, as the paper's Figs. 5, 8 and 9.

matplotlib is imported inside the function, so ``import robustgrasp.plot`` costs nothing.
"""

from __future__ import annotations

import numpy as np

from ._axes import check_axes

__all__ = ["plot_pieces"]


def _order_polygon(V: np.ndarray) -> np.ndarray:
    """Vertices of a convex planar polygon (n, 2) in counter-clockwise order."""
    c = V.mean(axis=0)
    return V[np.argsort(np.arctan2(V[:, 1] - c[1], V[:, 0] - c[0]))]


def _hull_faces(V: np.ndarray) -> list[np.ndarray]:
    """Faces of the convex hull of V (n, 3) as ordered polygons (coplanar triangles merged)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(V)
    faces, seen = [], []
    scale = np.abs(V).max() + 1e-300
    for eq in hull.equations:
        if any(np.allclose(eq, s, atol=1e-9 * scale) for s in seen):
            continue
        seen.append(eq)
        on = np.abs(V @ eq[:3] + eq[3]) <= 1e-9 * scale
        F = V[on]
        # order around the face centroid in the face's own 2-D frame
        n = eq[:3]
        a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        c = F.mean(axis=0)
        ang = np.arctan2((F - c) @ b, (F - c) @ a)
        faces.append(F[np.argsort(ang)])
    return faces


def plot_pieces(pieces, ax=None, colors=None, alpha: float = 0.35, labels: bool = False):
    """Draw the convex pieces of P_w in nu-coordinates (Delta f = E nu + x0).

    m = dim ker G-bar = 1: segments on the nu axis (paper Fig. 5), offset vertically per piece so
    that touching segments stay visible; m = 2: filled polygons; m = 3: polytopes drawn with
    mplot3d's ``Poly3DCollection`` (paper Figs. 8-9). Lower-dimensional pieces are drawn as
    segments or points.

    Args:
        pieces: a :class:`robustgrasp.Pieces` from :func:`robustgrasp.bound_pieces`, or a
            sequence of its :class:`robustgrasp.Piece` objects.
        ax: a matplotlib Axes (``projection="3d"`` for m = 3); created if None.
        colors: optional list of colours, one per piece (cycled).
        alpha: face transparency.
        labels: annotate each piece with its sign vector Z.

    Returns:
        The Axes.

    Examples:
        Example 1 of the paper: two fingers on an ellipse pushed against them; P is one segment.

        >>> c = rg.Contacts.planar([[0.9, -0.45], [0.9, 0.45]], [[-1, 1], [-1, -1]], mu=2.0)
        >>> pieces = rg.bound_pieces(rg.grasp_matrix(c), np.array([1.0, 0.0, 0.0]))
        >>> ax = rg.plot.plot_pieces(pieces)
        >>> len(pieces), ax.get_xlabel().endswith("nu_1$")
        (1, True)
    """
    import matplotlib.pyplot as plt

    plist = list(pieces)
    if not plist:
        raise ValueError("pieces: nothing to draw (no pieces)")
    m = plist[0].vertices_nu.shape[1]
    if m not in (1, 2, 3):
        raise ValueError(f"pieces: can draw null spaces of dimension 1, 2 or 3, got {m}")
    check_axes(ax, m == 3, f"pieces in a {m}-dimensional null space")
    if colors is None:
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    if ax is None:
        fig = plt.figure()
        ax = fig.add_subplot(projection="3d") if m == 3 else fig.add_subplot()

    def zlabel(p):
        return "".join("+" if z > 0 else ("-" if z < 0 else "0") for z in p.Z)

    for i, p in enumerate(plist):
        col = colors[i % len(colors)]
        V = p.vertices_nu
        if m == 1:
            y = 0.05 * i
            lo, hi = V[:, 0].min(), V[:, 0].max()
            ax.plot([lo, hi], [y, y], "-o", color=col, lw=3)
            if labels:
                ax.annotate(zlabel(p), ((lo + hi) / 2, y), textcoords="offset points",
                            xytext=(0, 4), ha="center", fontsize=7)
        elif m == 2:
            if p.dim == 2:
                P = _order_polygon(V)
                ax.fill(P[:, 0], P[:, 1], color=col, alpha=alpha)
                ax.plot(*np.vstack([P, P[:1]]).T, color=col)
            else:
                ax.plot(V[:, 0], V[:, 1], "-o", color=col)
            if labels:
                ax.annotate(zlabel(p), V.mean(0), ha="center", fontsize=7)
        else:
            from mpl_toolkits.mplot3d.art3d import Poly3DCollection

            if p.dim == 3:
                faces = _hull_faces(V)
                ax.add_collection3d(
                    Poly3DCollection(faces, facecolor=col, edgecolor="k", alpha=alpha, lw=0.5)
                )
            else:
                ax.plot(V[:, 0], V[:, 1], V[:, 2], "-o", color=col)
            if labels:
                c = V.mean(0)
                ax.text(c[0], c[1], c[2], zlabel(p), fontsize=7)
    allV = np.concatenate([p.vertices_nu for p in plist])
    lo, hi = allV.min(0), allV.max(0)
    pad = 0.05 * max(float((hi - lo).max()), 1e-12)
    ax.set_xlabel(r"$\nu_1$")
    if m == 1:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_yticks([])
    elif m == 2:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_ylabel(r"$\nu_2$")
        ax.set_aspect("equal", adjustable="datalim")
    else:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_zlim(lo[2] - pad, hi[2] + pad)
        ax.set_ylabel(r"$\nu_2$")
        ax.set_zlabel(r"$\nu_3$")
    return ax
