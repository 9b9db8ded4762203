"""Reuleaux's method as a picture: feasible instantaneous rotation centres of a planar grasp."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._contacts import Contacts
from ..kinematics import reuleaux
from ._axes import check_axes

__all__ = ["reuleaux_grid", "plot_reuleaux"]


def reuleaux_grid(contacts: Contacts, xlim, ylim, resolution: int = 200):
    """Label a grid of candidate IRCs (vmap of :func:`robustgrasp.kinematics.reuleaux`).

    Args:
        contacts: k planar contacts (object frame).
        xlim, ylim: (min, max) of the grid [m].
        resolution: points per axis.

    Returns:
        (X, Y, label): (resolution, resolution) arrays; label +1 where only ccw rotation is
        feasible, -1 only cw, 2 both (on all contact lines), 0 none.

    Examples:
        Two fingers pinching along x: a rotation about any point off their common contact line
        (the x axis) pushes one finger in, about a point on it both senses are allowed:

        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> X, Y, label = rg.plot.reuleaux_grid(c, (-2, 2), (-2, 2), resolution=5)
        >>> label[2].tolist(), label[3].tolist()        # the rows y = 0 and y = 1
        ([2, 2, 2, 2, 2], [0, 0, 0, 0, 0])
    """
    if contacts.dim != 2:
        raise ValueError("contacts: the Reuleaux construction is planar (2-D contacts)")
    if int(resolution) < 2:
        raise ValueError(f"resolution: expected >= 2 points per axis, got {resolution}")
    xs = np.linspace(xlim[0], xlim[1], int(resolution))
    ys = np.linspace(ylim[0], ylim[1], int(resolution))
    X, Y = np.meshgrid(xs, ys)
    pts = jnp.asarray(np.stack([X.ravel(), Y.ravel()], -1), contacts.points.dtype)
    ccw, cw = jax.jit(jax.vmap(lambda c: reuleaux(c, contacts)))(pts)
    ccw, cw = np.asarray(ccw), np.asarray(cw)
    label = np.where(ccw & cw, 2, np.where(ccw, 1, np.where(cw, -1, 0)))
    return X, Y, label.reshape(X.shape)


def plot_reuleaux(
    contacts: Contacts,
    ax=None,
    xlim=None,
    ylim=None,
    resolution: int = 200,
    normal_length: float | None = None,
    alpha: float = 0.35,
):
    """Plot the feasible IRC regions of a planar grasp (Dellaert 1.3, Mason lecture 13).

    Shades where a ccw (+, to the left of every contact line) or cw (-, to the right) rotation
    centre is allowed by all contacts, draws each contact point, its inward normal and its
    contact line. matplotlib is imported here (the ``plot`` extra).

    Args:
        contacts: k planar contacts.
        ax: matplotlib Axes (a new figure if None).
        xlim, ylim: plot window [m]; default: the contacts' bounding box enlarged.
        resolution: grid points per axis.
        normal_length: arrow length [m] (default: 15 % of the window).
        alpha: shading opacity.

    Returns:
        The Axes.

    Examples:
        >>> c = rg.Contacts.planar([[1.0, 0.0], [-1.0, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], mu=0.5)
        >>> ax = rg.plot.plot_reuleaux(c, xlim=(-2, 2), ylim=(-2, 2), resolution=50)
        >>> ax.get_aspect()
        1.0
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    if contacts.dim != 2:
        raise ValueError("contacts: the Reuleaux construction is planar (2-D contacts)")
    check_axes(ax, False, "the Reuleaux construction")
    p = np.asarray(contacts.points)
    n = np.asarray(contacts.normals)
    lo, hi = p.min(0), p.max(0)
    span = max(float(np.max(hi - lo)), 1e-3)
    if xlim is None:
        xlim = (lo[0] - span, hi[0] + span)
    if ylim is None:
        ylim = (lo[1] - span, hi[1] + span)
    if ax is None:
        _, ax = plt.subplots()
    X, Y, label = reuleaux_grid(contacts, xlim, ylim, resolution)
    # masked grid: -1 (cw) blue, +1 (ccw) red; 0 and 2 (measure-zero) left blank / black
    data = np.ma.masked_where(label == 0, label.astype(float))
    cmap = ListedColormap(["tab:blue", "tab:red", "black"])
    ax.pcolormesh(X, Y, data, cmap=cmap, vmin=-1.5, vmax=2.5, alpha=alpha, shading="auto")
    L = 0.15 * max(xlim[1] - xlim[0], ylim[1] - ylim[0]) if normal_length is None else normal_length
    far = 4.0 * max(xlim[1] - xlim[0], ylim[1] - ylim[0])
    for pi, ni in zip(p, n):
        ax.plot(
            [pi[0] - far * ni[0], pi[0] + far * ni[0]],
            [pi[1] - far * ni[1], pi[1] + far * ni[1]],
            color="0.4",
            lw=0.8,
            ls="--",
        )
        ax.annotate("", xy=pi + L * ni, xytext=pi, arrowprops=dict(arrowstyle="->", color="k"))
        ax.plot(*pi, "ko", ms=4)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_title("Reuleaux: feasible IRCs (red +, ccw; blue -, cw)")
    return ax
