"""Pictures of a design-space sweep: heat maps and line plots with the best design per slice."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_sweep", "sweep"]


def _labels(ds, d):
    vals = np.asarray(ds[d].values) if d in ds.coords else np.arange(ds.sizes[d])
    out = []
    for v in vals:
        out.append(f"{v:g}" if isinstance(v, (float, np.floating, int, np.integer)) else str(v))
    return out


def _axis_title(ds, d):
    units = ds[d].attrs.get("units", "") if d in ds.coords else ""
    name = {"mu": "μ", "stiffness_ratio": "κ", "n_contacts": "k"}.get(d, d)
    return f"{name} [{units}]" if units else name


def plot_sweep(ds, x, y=None, var="required_preload", kind=None, ax=None, log=None,
               cmap="viridis", best=True):
    """Required preload (or another variable) over one or two swept axes of a sweep Dataset.

    Every other swept axis is reduced to its best design: at each (x, y) the least ``var``
    among the certified (synthesize) or feasible (preload) cells, by
    :func:`robustgrasp.sweep.best`. Cells with no such design are left blank (grey).

    Args:
        ds: a Dataset from :func:`robustgrasp.sweep.run` or :func:`robustgrasp.sweep.load`.
        x: the axis along the horizontal.
        y: a second axis: the heat map's vertical (``kind="heatmap"``, the default with y), or
            one line per value (``kind="line"``).
        var: the variable to show (default the required preload [N]).
        kind: ``"heatmap"`` or ``"line"`` (default: heatmap with y, line without).
        ax: matplotlib Axes (default a new figure).
        log: logarithmic colour / y scale (default: when the values span more than 20x).
        cmap: colour map of the heat map.
        best: mark the best design of each slice: the best y for every x (heat map: stars
            joined by a line), the best x of every line (line plot: a star).

    Returns:
        The matplotlib Axes. ``ax.sweep_values`` is the (y, x) or (x,) array drawn (NaN where
        blank), ``ax.sweep_best`` the index of the best y per x / best x per line.

    Examples:
        The least preload of four fixed three-finger grasps over a friction axis (a tiny sweep):

        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> batch = jax.vmap(ell.contacts)(jax.random.uniform(jax.random.PRNGKey(0), (4, 3)))
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(wrenches=W, mu=[0.5, 1.0, 2.0])
        >>> ds = rg.sweep.run(space, rg.sweep.Preload(batch))
        >>> ax = rg.plot.sweep(ds, x="mu")
        >>> ax.sweep_values.shape
        (3,)
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize

    from ..sweep import best as best_of

    if var not in ds:
        raise ValueError(f"var: no variable {var!r} in the sweep")
    grid = list(ds[var].dims)
    for name, d in (("x", x), ("y", y)):
        if d is not None and d not in grid:
            raise ValueError(f"{name}: {d!r} is not a swept axis of {var} (axes {grid})")
    if y is not None and y == x:
        raise ValueError("y: must differ from x")
    kind = kind or ("heatmap" if y is not None else "line")
    if kind not in ("heatmap", "line"):
        raise ValueError(f"kind: expected 'heatmap' or 'line', got {kind!r}")
    if kind == "heatmap" and y is None:
        raise ValueError("y: a heat map needs a second axis")
    keep = [d for d in (y, x) if d is not None]
    over = [d for d in grid if d not in keep]
    if over:
        b = best_of(ds, over, var)
        found = b["found"].transpose(*keep).values
        vals = b[var].transpose(*keep).values.astype(float)
    else:
        ok = ds["certified"] if "certified" in ds else ds["feasible"]
        okv = (ok & ds["done"]).transpose(*keep).values
        vals = ds[var].transpose(*keep).values.astype(float)
        found = okv & np.isfinite(vals)
    vals = np.where(found, vals, np.nan)
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.2))
    fin = vals[np.isfinite(vals)]
    if log is None:
        log = fin.size > 0 and fin.min() > 0 and fin.max() / fin.min() > 20
    units = ds[var].attrs.get("units", "")
    vlabel = f"{var.replace('_', ' ')}" + (f" [{units}]" if units else "")
    if over:
        vlabel += f", best over {', '.join(over)}"
    xl = _labels(ds, x)
    ax.set_xlabel(_axis_title(ds, x))
    if kind == "heatmap":
        norm = (LogNorm(fin.min(), fin.max()) if log and fin.size else
                Normalize(*(fin.min(), fin.max()) if fin.size else (0, 1)))
        ny, nx = vals.shape
        ax.set_facecolor("0.85")
        mesh = ax.pcolormesh(np.arange(nx + 1) - 0.5, np.arange(ny + 1) - 0.5,
                             np.ma.masked_invalid(vals), cmap=cmap, norm=norm, shading="flat")
        ax.figure.colorbar(mesh, ax=ax, label=vlabel)
        ax.set_xticks(range(nx), xl)
        ax.set_yticks(range(ny), _labels(ds, y))
        ax.set_ylabel(_axis_title(ds, y))
        col = np.where(np.isfinite(vals), vals, np.inf)
        best_y = np.where(np.isfinite(vals).any(0), col.argmin(0), -1)
        if best:
            xs = np.flatnonzero(best_y >= 0)
            ax.plot(xs, best_y[xs], "w-", lw=1, alpha=0.8)
            ax.plot(xs, best_y[xs], "*", ms=12, mfc="w", mec="k",
                    label=f"least {var.replace('_', ' ')} per {x}")
            if xs.size:
                ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
        ax.sweep_best = best_y
    else:
        V = vals[None] if y is None else vals
        names = [None] if y is None else _labels(ds, y)
        best_x = []
        for row, name in zip(V, names):
            ok = np.isfinite(row)
            lbl = None if name is None else f"{_axis_title(ds, y)} = {name}"
            (line,) = ax.plot(np.arange(row.size), row, "o-", label=lbl)
            bx = int(np.where(ok, row, np.inf).argmin()) if ok.any() else -1
            best_x.append(bx)
            if best and bx >= 0:
                ax.plot([bx], [row[bx]], "*", ms=14, color=line.get_color(), mec="k")
        ax.set_xticks(range(len(xl)), xl)
        ax.set_ylabel(vlabel)
        if log:
            ax.set_yscale("log")
        if y is not None:
            ax.legend(fontsize=8)
        ax.sweep_best = np.array(best_x)
    ax.sweep_values = vals
    return ax


sweep = plot_sweep
