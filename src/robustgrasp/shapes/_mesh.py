"""Triangle meshes as shapes: a closed surface from an STL / OBJ / PLY file or from arrays.

Geometry and frame
    ``vertices`` (V, 3) [m] and ``faces`` (F, 3) vertex indices describe one closed, oriented,
    manifold surface. Every length is in metres in the *object frame*, whose origin is the point
    about which torques are taken (the wrench set W, contact torques p x f). Which point that is
    is chosen explicitly at construction (``origin="file"``: the file's own origin; ``"centroid"``:
    the area-weighted centroid of the surface; ``"com"``: the centre of mass of the solid at
    uniform density; or a point given in file units) and printed by ``repr`` and
    :meth:`Mesh.summary`. The faces are stored counter-clockwise seen from outside (outward
    right-hand normals, the STL convention); contact normals are the opposite, pointing *into*
    the object as everywhere in robustgrasp.

Checks (``ValueError`` naming the argument)
    finite vertices, integer faces in range, no face with a repeated vertex or with area below
    1e-14 L^2 (L the bounding-box diagonal), watertight (every edge shared by exactly two faces),
    no non-manifold edge (three or more faces), consistent winding (each edge traversed once in
    each direction), one connected surface, volume above 1e-12 L^3. An inside-out surface (every
    face wound clockwise) is turned around. Self-intersections and non-manifold vertices (two
    sheets touching at a point) are not detected.

Contact surface and parametrisation
    Contacts lie on *contact triangles*: the mesh faces, minus what ``margin`` or
    :meth:`Mesh.region` removes (both clip triangles to convex polygons and re-triangulate
    them). The normal of a contact is the flat normal of its face -- exact for polyhedral parts;
    no smoothed normals are used. The parameter u = (u1, u2) in [0, 1)^2 is an *atlas*: the
    unit square is cut into rows (u2 intervals), each row into cells (u1 intervals), one cell per
    contact triangle, every cell's area equal to its triangle's share of the contact area. The
    triangles are ordered along a Morton (Z-order) curve of their centroids and cut into about
    sqrt(T) rows of equal area, so cells are roughly square and neighbouring cells along u1 are
    usually neighbouring triangles. Inside a cell, local coordinates (a, b) in [0, 1]^2 map onto
    the triangle A B C by two affine pieces that meet on the diagonal a = b (the square's lower
    half onto A B M, the upper half onto A M C, M the midpoint of B C):

        p = A + beta (B - A) + gamma (C - A),
        (beta, gamma) = (a - b/2, b/2) if a >= b else (a/2, b - a/2).

    Both halves have area 1/2 and map onto halves of equal area, so a uniform u is *exactly*
    area-uniform on the contact surface (:meth:`Mesh.random_params`), and the map is continuous
    and piecewise affine inside a cell: gradients with respect to u are finite and constant on
    each half (no NaN anywhere; derivatives are one-sided on the diagonal and at the cell's
    sides). Across a cell's side the parameter moves to another triangle (along u1 the next one
    on the Morton curve, along u2 one in the next row), generally not the neighbour across the
    edge: the map jumps there. Gradient steps therefore move a contact *within* its face;
    sampling (CEM) moves it between faces. ``wrap`` takes u1 modulo 1 and reflects u2 at 0 and 1
    (period 2), which keeps the point continuous in u2 at the square's top and bottom.

Edges and vertices (their normal is not defined)
    With ``margin = 0`` a contact may lie on an edge or a vertex of its (closed) triangle and then
    takes its triangle's normal, i.e. the normal of the face whose cell holds the parameter
    (a one-sided rule, as for a sharp :class:`Box`). With ``margin = m > 0`` every contact keeps
    at least ``m`` from the boundary of its *facet* (the maximal connected set of coplanar faces:
    normals within ``coplanar_tol``). On a convex facet each contact triangle is clipped by the
    half-planes at distance m inside the facet's boundary edges (exact); on a non-convex facet
    (an L-shaped side, a face with a pocket) the m-neighbourhood of every boundary edge is cut
    out (a rectangle along the edge and an octagon around each end, which removes at most 8 %
    of m more near vertices). Edges between coplanar faces are not sharp and are not avoided.

Regions
    :meth:`Mesh.region` restricts the contact surface (faces, facets, an axis-aligned box, a
    normal direction), returning a Mesh of the same object, so ``synthesize`` needs nothing new.
    :meth:`Mesh.with_regions` lays several regions of one object side by side in u1 and returns
    the parameter boxes to use as per-contact ``Constraints(contact_regions=...)``.

Performance
    Construction is numpy / scipy array code (no Python loop over faces): 1e5 faces take well
    under a second. A boundary evaluation is three fixed-length bisections (blocks, rows, cells)
    and a few gathers: O(log T), jit / vmap / grad-able, the tables being pytree leaves.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from .._numerics import default_float
from ._common import _static, leaf, real, shape_class
from ._spatial import _Spatial

__all__ = ["Mesh"]

UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254}
_DEGENERATE_AREA = 1e-14  # x L^2
_ZERO_VOLUME = 1e-12  # x L^3


# ------------------------------------------------------------------------------- geometry
class MeshGeometry:
    """The validated closed surface of a :class:`Mesh` (numpy, float64, metres, object frame).

    Static data of the pytree (nothing here is traced). Two geometries are equal when their
    vertices, faces and frame are identical (compared by a SHA-1 digest), so meshes of the same
    object share compiled code.

    Attributes:
        vertices: (V, 3) vertex positions [m].
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
        face_normals: (F, 3) outward unit normals.
        face_areas: (F,) face areas [m^2].
        facets: (F,) facet label of each face (coplanar connected faces share a label).
        area: total surface area [m^2].
        volume: enclosed volume [m^3].
        centroid: (3,) area-weighted surface centroid [m], object frame.
        center_of_mass: (3,) centre of mass of the solid at uniform density [m], object frame.
        is_convex: convex at every edge (to 1e-6 of the size) with sphere topology.
        units: the file units.
        origin: how the frame origin was chosen.
        origin_offset: (3,) the object-frame origin in the file's frame [m] (file coordinates
            times the unit scale).
        source: the file path, or None.
        coplanar_tol: angle below which adjacent faces count as coplanar [rad].

    Examples:
        >>> V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.02
        >>> F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        ...               [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        >>> geo = shapes.Mesh(V, F, origin="com").geometry
        >>> round(float(geo.area) * 1e4, 9), int(geo.facets.max()) + 1   # [cm^2], 6 flat facets
        (24.0, 6)
        >>> (np.round(geo.origin_offset, 12) + 0.0).tolist()   # the COM, file frame [m]
        [0.01, 0.01, 0.01]
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)
        h = hashlib.sha1()
        for a in (self.vertices, self.faces, self.origin_offset):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(repr((self.coplanar_tol, self.units, self.origin)).encode())
        self.digest = h.hexdigest()

    def __eq__(self, other):
        return isinstance(other, MeshGeometry) and other.digest == self.digest

    def __hash__(self):
        return hash(self.digest)

    def __repr__(self):
        return f"MeshGeometry(faces={len(self.faces)}, vertices={len(self.vertices)})"


def _as_points(vertices):
    try:
        V = np.asarray(vertices, np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError("vertices: expected a real (V, 3) array") from err
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] < 4:
        raise ValueError(f"vertices: expected shape (V, 3) with V >= 4, got {V.shape}")
    if not np.all(np.isfinite(V)):
        raise ValueError("vertices: must be finite")
    return V


def _as_faces(faces, n_vertices):
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] < 4:
        raise ValueError(f"faces: expected shape (F, 3) with F >= 4, got {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if not (np.issubdtype(F.dtype, np.floating) and np.all(F == np.round(F))):
            raise ValueError(f"faces: expected integer vertex indices, got dtype {F.dtype}")
    F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= n_vertices:
        raise ValueError(f"faces: vertex indices must be in [0, {n_vertices}), got "
                         f"[{F.min()}, {F.max()}]")
    return F


def _edge_topology(F, n_vertices):
    """Check watertight / manifold / consistent winding; return (edge faces (E, 2), edge verts).

    Every undirected edge of a valid surface is used by exactly two faces, once in each
    direction; the returned arrays list, per edge, its two faces and its two vertices.
    """
    nf = len(F)
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    face_of = np.repeat(np.arange(nf), 3)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * n_vertices + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    uniq, start, count = np.unique(ks, return_index=True, return_counts=True)
    if np.any(count == 1):
        i = order[start[np.argmax(count == 1)]]
        n = int(np.sum(count == 1))
        raise ValueError(f"faces: the mesh is not watertight: {n} edges belong to one face only "
                         f"(e.g. edge ({a[i]}, {b[i]}) of face {face_of[i]})")
    if np.any(count > 2):
        j = int(np.argmax(count > 2))
        i = order[start[j]]
        raise ValueError(f"faces: non-manifold edge ({a[i]}, {b[i]}) shared by {count[j]} faces "
                         f"(and {int(np.sum(count > 2)) - 1} more such edges)")
    first, second = order[start], order[start + 1]
    same = a[first] == a[second]  # both faces traverse the edge in the same direction
    if np.any(same):
        j = int(np.argmax(same))
        raise ValueError(
            f"faces: inconsistent winding: faces {face_of[first[j]]} and {face_of[second[j]]} "
            f"traverse edge ({a[first[j]]}, {b[first[j]]}) in the same direction "
            f"({int(np.sum(same))} such edges); orient the faces consistently (Mesh.from_file "
            "and Mesh.from_trimesh do this with repair=True)")
    del uniq
    edge_faces = np.stack([face_of[first], face_of[second]], axis=1)
    edge_verts = np.stack([a[first], b[first]], axis=1)
    return edge_faces, edge_verts


def _components(pairs, n):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)


def _geometry(vertices, faces, units, origin, coplanar_tol, source=None) -> MeshGeometry:
    scale = units
    if isinstance(units, str):
        if units not in UNITS:
            raise ValueError(f"units: expected one of {sorted(UNITS)} or a positive factor to "
                             f"metres, got {units!r}")
        scale = UNITS[units]
    scale = real(scale, "units")
    if scale <= 0:
        raise ValueError(f"units: the factor to metres must be > 0, got {scale}")
    V = _as_points(vertices) * scale
    F = _as_faces(faces, len(V))
    # drop unreferenced vertices (they carry no surface)
    used = np.zeros(len(V), bool)
    used[F.reshape(-1)] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        V, F = V[used], remap[F]
    L = float(np.linalg.norm(np.ptp(V, axis=0)))
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if np.any(rep):
        raise ValueError(f"faces: {int(rep.sum())} degenerate faces repeat a vertex (e.g. face "
                         f"{int(np.argmax(rep))}: {F[np.argmax(rep)].tolist()})")
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(B - A, C - A)
    dbl = np.linalg.norm(cr, axis=1)
    tiny = dbl <= 2 * _DEGENERATE_AREA * L * L
    if np.any(tiny):
        i = int(np.argmax(tiny))
        raise ValueError(f"faces: {int(tiny.sum())} degenerate faces of (near) zero area, e.g. "
                         f"face {i} (area {dbl[i] / 2:.3g} m^2; the mesh size is {L:.3g} m)")
    edge_faces, edge_verts = _edge_topology(F, len(V))
    n_comp, _ = _components(edge_faces, len(F))
    if n_comp > 1:
        raise ValueError(f"faces: the mesh has {n_comp} separate closed surfaces; robustgrasp "
                         "needs one object (split it, e.g. trimesh's mesh.split(), and pick one)")
    vol6 = float(np.sum(np.einsum("ij,ij->i", A, np.cross(B, C))))
    if abs(vol6) / 6 <= _ZERO_VOLUME * L**3:
        raise ValueError(f"vertices: the closed surface encloses (near) zero volume "
                         f"({vol6 / 6:.3g} m^3; size {L:.3g} m)")
    if vol6 < 0:  # inside out: every face is clockwise seen from outside
        F = F[:, [0, 2, 1]]
        B, C = C, B
        cr = -cr
        edge_verts = edge_verts[:, ::-1]
    volume = abs(vol6) / 6
    areas = dbl / 2
    area = float(areas.sum())
    centroid = (areas[:, None] * (A + B + C) / 3).sum(0) / area
    tet = np.einsum("ij,ij->i", A, np.cross(B, C)) / 6 * (1 if vol6 > 0 else -1)
    com = (tet[:, None] * (A + B + C) / 4).sum(0) / volume
    # the object frame
    if isinstance(origin, str):
        if origin not in ("file", "centroid", "com"):
            raise ValueError(f"origin: expected 'file', 'centroid', 'com' or a point (3,) in file "
                             f"units, got {origin!r}")
        offset = {"file": np.zeros(3), "centroid": centroid, "com": com}[origin]
        origin_name = origin
    else:
        try:
            o = np.asarray(origin, np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"origin: expected 'file', 'centroid', 'com' or a point (3,), got "
                             f"{origin!r}") from err
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ValueError(f"origin: a point must be finite with shape (3,), got {o}")
        offset = o * scale
        origin_name = "point"
    offset = np.asarray(offset, np.float64)
    V = V - offset
    normals = cr / dbl[:, None]  # outward
    tol = real(coplanar_tol, "coplanar_tol")
    if not 0 <= tol < 0.5:
        raise ValueError(f"coplanar_tol: expected an angle in [0, 0.5) rad, got {tol}")
    dots = np.einsum("ij,ij->i", normals[edge_faces[:, 0]], normals[edge_faces[:, 1]])
    flat = dots >= np.cos(tol)
    _, facets = _components(edge_faces[flat], len(F))
    is_convex = _locally_convex(V, F, edge_faces, normals, L)
    return MeshGeometry(
        vertices=V, faces=F, face_normals=normals, face_areas=areas, facets=facets,
        n_facets=int(facets.max()) + 1, edge_faces=edge_faces, edge_verts=edge_verts,
        sharp=~flat, area=area, volume=volume, centroid=centroid - offset,
        center_of_mass=com - offset, is_convex=is_convex, units=units, scale=scale,
        origin=origin_name, origin_offset=offset, source=source, coplanar_tol=tol, size=L)


def _locally_convex(V, F, edge_faces, normals, L):
    """Whether the closed surface bounds a convex solid.

    A connected closed surface of sphere topology (Euler characteristic 2) that is convex at
    every edge (the far vertex of each face lies on or inside the plane of its neighbour
    across the edge, to 1e-6 L: files store ~7 digits) bounds a convex body (a locally convex
    closed surface is convex). O(edges), unlike a convex hull of the vertices.
    """
    n_edges = len(edge_faces)
    if len(V) - n_edges + len(F) != 2:
        return False
    fa, fb = edge_faces[:, 0], edge_faces[:, 1]
    # the vertex of face b not on the shared edge: the one not in face a
    Fb = F[fb]
    in_a = (Fb[:, :, None] == F[fa][:, None, :]).any(axis=2)
    w = V[Fb[np.arange(n_edges), np.argmin(in_a, axis=1)]]
    dist = np.einsum("ij,ij->i", normals[fa], w - V[F[fa, 0]])
    return bool(np.all(dist <= 1e-6 * L))


# ------------------------------------------------------------------------ clipping (numpy)
def _clip_polygons(P, count, normal, offset):
    """Clip convex planar polygons by half-spaces ``normal . x >= offset`` (Sutherland-Hodgman).

    Args:
        P: (N, m, 3) polygon vertices (the first count[i] are used), count (N,).
        normal: (N, K, 3), offset (N, K): K half-spaces per polygon (pad with normal 0,
            offset -1: always satisfied).

    Returns:
        (P (N, m + K, 3), count (N,)).
    """
    N, m, _ = P.shape
    K = normal.shape[1]
    idx = np.arange(m + K)
    P = np.concatenate([P, np.zeros((N, K, 3))], axis=1)
    for k in range(K):
        size = P.shape[1]
        d = np.einsum("nmd,nd->nm", P, normal[:, k]) - offset[:, k, None]
        valid = idx[None, :size] < count[:, None]
        nxt = np.where(idx[None, :size] + 1 < count[:, None], idx[None, :size] + 1, 0)
        Pn = np.take_along_axis(P, nxt[..., None], axis=1)
        dn = np.take_along_axis(d, nxt, axis=1)
        ins, ins_n = d >= 0, dn >= 0
        keep = valid & ins
        cross = valid & (ins != ins_n)
        den = np.where(cross, d - dn, 1.0)
        X = P + (d / den)[..., None] * (Pn - P)
        n_out = keep.astype(int) + cross.astype(int)
        pos = np.cumsum(n_out, axis=1) - n_out  # first output slot of each input vertex
        out = np.zeros_like(P)
        rows = np.broadcast_to(np.arange(N)[:, None], (N, size))
        out[rows[keep], pos[keep]] = P[keep]
        slot = pos + keep.astype(int)
        out[rows[cross], slot[cross]] = X[cross]
        P, count = out, n_out.sum(axis=1)
    return P, count


def _fan(P, count, parent, min_area):
    """Fan-triangulate clipped convex polygons; drop pieces of area <= min_area (per polygon)."""
    tris, par = [], []
    for i in range(1, P.shape[1] - 1):
        sel = count > i + 1
        if not np.any(sel):
            break
        t = np.stack([P[sel, 0], P[sel, i], P[sel, i + 1]], axis=1)
        tris.append(t)
        par.append(parent[sel])
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros(0, np.int64)
    T, par = np.concatenate(tris), np.concatenate(par)
    a = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    ok = a > min_area[par] if np.ndim(min_area) else a > min_area
    return T[ok], par[ok]


def _half_edges(geo: MeshGeometry):
    """Facet boundary half-edges: facet (H,), P0, P1 (H, 3), inward in-plane unit t (H, 3)."""
    e = np.nonzero(geo.sharp)[0]
    if len(e) == 0:
        z = np.zeros((0, 3))
        return np.zeros(0, np.int64), z, z, z
    V, F = geo.vertices, geo.faces
    P0, P1 = V[geo.edge_verts[e, 0]], V[geo.edge_verts[e, 1]]
    d = P1 - P0
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    fac, Q0, Q1, T = [], [], [], []
    for side in (0, 1):
        f = geo.edge_faces[e, side]
        t = np.cross(geo.face_normals[f], d)
        centre = V[F[f]].mean(axis=1)
        t = t * np.sign(np.einsum("ij,ij->i", t, centre - P0))[:, None]
        fac.append(geo.facets[f])
        Q0.append(P0)
        Q1.append(P1)
        T.append(t / np.linalg.norm(t, axis=1, keepdims=True))
    return (np.concatenate(fac), np.concatenate(Q0), np.concatenate(Q1), np.concatenate(T))


def _near_half_edges(tri, facet, geo: MeshGeometry, margin):
    """Pairs (triangle j, facet boundary half-edge h) that may come within ``margin``.

    For triangle j (in facet f) the candidates are the boundary half-edges of f whose segment
    is within margin + R_j of the triangle's centroid (R_j: the largest centroid-vertex
    distance), a superset of those that come within margin of the triangle. Vectorised ragged
    expansion over (triangle, half-edge of its facet), in chunks.

    Returns:
        (j (P,), P0 (P, 3), P1 (P, 3), t_in (P, 3)).
    """
    T = len(tri)
    hf, P0, P1, tin = _half_edges(geo)
    if len(hf) == 0 or margin <= 0 or T == 0:
        z = np.zeros((0, 3))
        return np.zeros(0, np.int64), z, z, z
    c = tri.mean(axis=1)
    R = np.linalg.norm(tri - c[:, None], axis=2).max(axis=1)
    order = np.argsort(hf, kind="stable")
    start = np.searchsorted(hf[order], np.arange(geo.n_facets), side="left")
    stop = np.searchsorted(hf[order], np.arange(geo.n_facets), side="right")
    n_e = (stop - start)[facet]
    cum = np.concatenate([[0], np.cumsum(n_e)])
    out = []
    t0 = 0
    while t0 < T:
        t1 = min(max(int(np.searchsorted(cum, cum[t0] + 2_000_000, side="right")) - 1, t0 + 1), T)
        jj = np.repeat(np.arange(t0, t1), n_e[t0:t1])
        if len(jj):
            local = np.arange(len(jj)) - np.repeat(cum[t0:t1] - cum[t0], n_e[t0:t1])
            h = order[start[facet[jj]] + local]
            a, ab = P0[h], P1[h] - P0[h]
            s = np.clip(np.einsum("ij,ij->i", c[jj] - a, ab) / np.einsum("ij,ij->i", ab, ab),
                        0, 1)
            dist = np.linalg.norm(c[jj] - (a + s[:, None] * ab), axis=1)
            near = dist <= margin + R[jj] * (1 + 1e-9)
            out.append((jj[near], h[near]))
        t0 = t1
    jt = np.concatenate([o[0] for o in out])
    ht = np.concatenate([o[1] for o in out])
    return jt, P0[ht], P1[ht], tin[ht]


def _convex_facets(geo: MeshGeometry):
    """(n_facets,) whether each facet is a convex polygon (one triangle, or area = hull area)."""
    from scipy.spatial import ConvexHull

    counts = np.bincount(geo.facets, minlength=geo.n_facets)
    convex = counts == 1
    V, F = geo.vertices, geo.faces
    for f in np.flatnonzero(counts > 1):  # facets of several triangles (few, on CAD parts)
        faces = np.flatnonzero(geo.facets == f)
        n = geo.face_normals[faces[0]]
        e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        pts = V[np.unique(F[faces])]
        q = np.c_[pts @ e1, pts @ e2]
        area = geo.face_areas[faces].sum()
        convex[f] = ConvexHull(q).volume <= area * (1 + 1e-9)
    return convex


def _apply_margin(tri, parent, geo: MeshGeometry, margin):
    """Contact triangles >= margin from their facet's boundary (sharp) edges and vertices.

    Convex facets: each triangle is clipped by the half-planes at distance margin inside every
    nearby boundary edge (exact: inside a convex polygon, the points within margin of an
    edge's line are within margin of the boundary). Non-convex facets: from each triangle the
    capsule-covering set of every nearby boundary edge is subtracted -- the rectangle
    |t| <= margin along the segment, and an octagon circumscribing the disk of radius margin at
    each of its ends -- as disjoint convex pieces (conservative by at most the octagon's
    corners, 8 % of margin, near vertices).
    """
    jt, P0, P1, tin = _near_half_edges(tri, geo.facets[parent], geo, margin)
    if len(jt) == 0:
        return tri, parent
    convex = _convex_facets(geo)[geo.facets[parent]]
    sel = convex[jt]
    # convex facets: padded half-planes per triangle, vectorised Sutherland-Hodgman
    T = len(tri)
    jc, nc = jt[sel], tin[sel]
    oc = np.einsum("ij,ij->i", nc, P0[sel]) + margin
    counts = np.bincount(jc, minlength=T)
    K = int(counts.max()) if len(jc) else 0
    order = np.argsort(jc, kind="stable")
    slot = np.arange(len(jc)) - np.repeat(np.cumsum(counts) - counts, counts)
    normal = np.zeros((T, K, 3))
    offset = np.full((T, K), -1.0)
    normal[jc[order], slot] = nc[order]
    offset[jc[order], slot] = oc[order]
    plain = ~convex
    out_t, out_p = [], []
    ct, cp = _clip(tri[~plain], parent[~plain], normal[~plain], offset[~plain], geo)
    out_t.append(ct)
    out_p.append(cp)
    # non-convex facets: subtract covering sets, piece by piece (these triangles are few)
    for j in np.flatnonzero(plain):
        mine = np.flatnonzero(jt == j)
        pieces = tri[j][None]
        for h in mine:
            for Q in _capsule_cover(P0[h], P1[h], tin[h], geo.face_normals[parent[j]], margin):
                pieces = _subtract(pieces, Q)
                if len(pieces) == 0:
                    break
        if len(pieces):
            out_t.append(pieces)
            out_p.append(np.full(len(pieces), parent[j]))
    return np.concatenate(out_t), np.concatenate(out_p)


def _capsule_cover(a, b, t, n, margin):
    """Convex sets {x : A x <= c} covering the points of the plane within margin of [a, b]."""
    d = b - a
    L = np.linalg.norm(d)
    d = d / L
    rect = (np.stack([-d, d, t, -t]),
            np.array([-d @ a, d @ b, t @ a + margin, -t @ a + margin]))
    out = [rect]
    ang = np.arange(8) * np.pi / 4
    dirs = np.cos(ang)[:, None] * d + np.sin(ang)[:, None] * t
    for v in (a, b):
        out.append((dirs, dirs @ v + margin))
    del n
    return out


def _subtract(pieces, Q):
    """Convex polygons (n, 3, 3) triangles minus the convex set Q = {x : A x <= c}, as
    triangles: T minus Q is the disjoint union over i of T with A_j x <= c_j (j < i) and
    A_i x >= c_i."""
    A, c = Q
    q = len(c)
    res = []
    for i in range(q):
        nrm = np.concatenate([-A[:i], A[i:i + 1]])
        off = np.concatenate([-c[:i], c[i:i + 1]])
        n = len(pieces)
        P, cnt = _clip_polygons(pieces, np.full(n, 3), np.broadcast_to(nrm, (n,) + nrm.shape),
                                np.broadcast_to(off, (n,) + off.shape))
        area = 0.5 * np.linalg.norm(np.cross(pieces[:, 1] - pieces[:, 0],
                                             pieces[:, 2] - pieces[:, 0]), axis=1)
        t, _ = _fan(P, cnt, np.arange(n), 1e-12 * area)
        res.append(t)
    return np.concatenate(res) if res else np.zeros((0, 3, 3))


def _clip(tri, parent, normal, offset, geo):
    """Clip triangles (T, 3, 3) by per-triangle half-spaces; re-triangulate; drop empty ones."""
    if normal.shape[1] == 0:
        return tri, parent
    need = np.any(np.abs(normal).sum(axis=2) > 0, axis=1)  # padding: normal 0, offset -1
    keep_t, keep_p = tri[~need], parent[~need]
    if np.any(need):
        P, cnt = _clip_polygons(tri[need], np.full(int(need.sum()), 3), normal[need],
                                offset[need])
        min_area = 1e-12 * geo.face_areas[parent[need]]
        Tc, pc = _fan(P, cnt, np.arange(int(need.sum())), min_area)
        keep_t = np.concatenate([keep_t, Tc])
        keep_p = np.concatenate([keep_p, parent[need][pc]])
    return keep_t, keep_p


# --------------------------------------------------------------------------- the atlas
def _morton(c):
    """Morton (Z-order) codes of points (n, 3): 10 bits per axis of the bounding box."""
    lo, span = c.min(0), np.maximum(np.ptp(c, axis=0), 1e-300)
    q = np.clip(((c - lo) / span * 1023).astype(np.int64), 0, 1023)

    def spread(x):
        x = (x | (x << 16)) & 0x030000FF
        x = (x | (x << 8)) & 0x0300F00F
        x = (x | (x << 4)) & 0x030C30C3
        x = (x | (x << 2)) & 0x09249249
        return x

    return spread(q[:, 0]) | (spread(q[:, 1]) << 1) | (spread(q[:, 2]) << 2)


def _block_atlas(tri, parent):
    """One block's atlas: order, rows and cells of the triangles (T, 3, 3) of one region.

    Returns dict of numpy arrays: tri, parent (in atlas order), tri_lo, tri_w (T,) within the
    row; row_lo, row_h (R,) within the block; row_start (R + 1,) triangle index ranges; area.
    """
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    order = np.argsort(_morton(tri.mean(axis=1)), kind="stable")
    tri, parent, areas = tri[order], parent[order], areas[order]
    T = len(tri)
    total = float(areas.sum())
    n_rows = max(1, int(round(math.sqrt(T))))
    cum = np.cumsum(areas)
    cuts = np.searchsorted(cum, total * np.arange(1, n_rows) / n_rows, side="left") + 1
    bounds = np.unique(np.concatenate([[0], np.clip(cuts, 1, T), [T]]))
    row_area = np.add.reduceat(areas, bounds[:-1])
    row_h = row_area / total
    row_lo = np.concatenate([[0.0], np.cumsum(row_h)[:-1]])
    row_of = np.repeat(np.arange(len(row_area)), np.diff(bounds))
    tri_w = areas / row_area[row_of]
    within = np.cumsum(tri_w) - tri_w
    tri_lo = within - (np.cumsum(tri_w) - tri_w)[bounds[:-1]][row_of]
    return dict(tri=tri, parent=parent, tri_lo=tri_lo, tri_w=tri_w, row_lo=row_lo,
                row_h=row_h, row_start=bounds, area=total)


def _steps(n):
    """Bisection steps to locate an index among n sorted entries."""
    return max(1, int(math.ceil(math.log2(max(n, 1)))) + 1)


def _atlas_fields(blocks, geo: MeshGeometry):
    """Pytree fields of a Mesh from block atlases laid side by side in u1 (widths ~ area)."""
    areas = np.array([b["area"] for b in blocks])
    block_w = areas / areas.sum()
    block_lo = np.concatenate([[0.0], np.cumsum(block_w)[:-1]])
    row_off = np.concatenate([[0], np.cumsum([len(b["row_h"]) for b in blocks])])
    tri_off = np.concatenate([[0], np.cumsum([len(b["tri"]) for b in blocks])])
    tri = np.concatenate([b["tri"] for b in blocks])
    parent = np.concatenate([b["parent"] for b in blocks])
    row_start = np.concatenate([b["row_start"][:-1] + o for b, o in zip(blocks, tri_off)]
                               + [[tri_off[-1]]])
    A, E1, E2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n_in = -geo.face_normals[parent]
    max_rows = max(len(b["row_h"]) for b in blocks)
    max_cells = int(np.max(np.diff(row_start)))
    return dict(
        _a=leaf(A), _e1=leaf(E1), _e2=leaf(E2), _normal=leaf(n_in),
        _face=jnp.asarray(parent, jnp.int32),
        _tri_lo=leaf(np.concatenate([b["tri_lo"] for b in blocks])),
        _tri_w=leaf(np.concatenate([b["tri_w"] for b in blocks])),
        _row_lo=leaf(np.concatenate([b["row_lo"] for b in blocks])),
        _row_h=leaf(np.concatenate([b["row_h"] for b in blocks])),
        _row_start=jnp.asarray(row_start, jnp.int32),
        _block_lo=leaf(block_lo), _block_w=leaf(block_w),
        _block_row=jnp.asarray(row_off, jnp.int32),
        _steps=(_steps(len(blocks)), _steps(max_rows), _steps(max_cells)),
        contact_area=float(areas.sum()),
    )


def _bisect(values, x, lo, hi, steps):
    """Largest index i in [lo, hi) with values[i] <= x (lo if none), in ``steps`` halvings."""
    for _ in range(steps):
        mid = (lo + hi) // 2
        go = (values[mid] <= x) & (hi - lo > 1)
        lo, hi = jnp.where(go, mid, lo), jnp.where(go | (hi - lo <= 1), hi, mid)
    return lo


def _cell_map(a, b):
    """(beta, gamma): the two-piece affine map of the unit square onto a triangle."""
    lower = a >= b
    beta = jnp.where(lower, a - 0.5 * b, 0.5 * a)
    gamma = jnp.where(lower, 0.5 * b, b - 0.5 * a)
    return beta, gamma


# ------------------------------------------------------------------------------ the shape
@shape_class
class Mesh(_Spatial):
    """A closed triangle mesh as a shape (``dim = 3``, ``param_dim = 2``); see the module text.

    ``Mesh(vertices, faces, units="m", origin="file", margin=0.0, coplanar_tol=1e-5)``;
    files and trimesh objects: :meth:`from_file`, :meth:`from_trimesh`.

    Args:
        vertices: (V, 3) vertex coordinates in ``units``.
        faces: (F, 3) vertex indices, consistently wound (either orientation: an inside-out
            surface is turned around).
        units: ``"m"``, ``"mm"``, ``"cm"``, ``"in"`` or a positive factor to metres.
        origin: the object-frame origin, about which torques are taken: ``"file"`` (the
            coordinates' own origin), ``"centroid"`` (area-weighted surface centroid),
            ``"com"`` (centre of mass of the solid, uniform density) or a point (3,) in
            ``units``.
        margin: [m] >= 0; contacts keep at least this distance from every sharp edge and vertex
            of their facet (0: contacts may lie on edges and take their face's normal).
        coplanar_tol: [rad] adjacent faces whose normals differ by at most this are one facet.

    Attributes:
        geometry: the :class:`MeshGeometry` (static); ``vertices``, ``faces``, ``area``,
            ``volume``, ``center_of_mass`` ... are shortcuts to it.
        margin: the edge margin [m] (static). contact_area: [m^2] area of the contact surface.
        is_convex: whether the solid is convex (static).
        region_name: a description of the contact region (static).

    Examples:
        A 2 cm cube from its 8 vertices and 12 triangles, torques about its centre of mass:

        >>> V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.02
        >>> F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        ...               [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        >>> cube = shapes.Mesh(V, F, origin="com")
        >>> cube.n_triangles, cube.is_convex, round(float(cube.volume) * 1e6, 9)   # [cm^3]
        (12, True, 8.0)
        >>> p, n = cube.boundary(jnp.array([0.3, 0.6]))
        >>> bool(np.isclose(np.abs(p).max(), 0.01)), bool(np.isclose(np.linalg.norm(n), 1))
        (True, True)
        >>> c = cube.contacts(cube.random_params(jax.random.PRNGKey(0), 4), mu=0.5)
        >>> c.k, c.dim
        (4, 3)
    """

    _a: jax.Array = dataclasses.field(repr=False)
    _e1: jax.Array = dataclasses.field(repr=False)
    _e2: jax.Array = dataclasses.field(repr=False)
    _normal: jax.Array = dataclasses.field(repr=False)
    _face: jax.Array = dataclasses.field(repr=False)
    _tri_lo: jax.Array = dataclasses.field(repr=False)
    _tri_w: jax.Array = dataclasses.field(repr=False)
    _row_lo: jax.Array = dataclasses.field(repr=False)
    _row_h: jax.Array = dataclasses.field(repr=False)
    _row_start: jax.Array = dataclasses.field(repr=False)
    _block_lo: jax.Array = dataclasses.field(repr=False)
    _block_w: jax.Array = dataclasses.field(repr=False)
    _block_row: jax.Array = dataclasses.field(repr=False)
    geometry: MeshGeometry = dataclasses.field(metadata=_static)
    margin: float = dataclasses.field(metadata=_static)
    contact_area: float = dataclasses.field(metadata=_static)
    region_name: str = dataclasses.field(metadata=_static)
    is_convex: bool = dataclasses.field(metadata=_static)
    _steps: tuple = dataclasses.field(metadata=_static, repr=False)

    @staticmethod
    def _fields(vertices, faces, units="m", origin="file", margin=0.0, coplanar_tol=1e-5,
                _source=None):
        geo = _geometry(vertices, faces, units, origin, coplanar_tol, _source)
        m = real(margin, "margin")
        if m < 0:
            raise ValueError(f"margin: must be >= 0 [m], got {m}")
        V, F = geo.vertices, geo.faces
        tri = V[F]
        parent = np.arange(len(F))
        tri, parent = _apply_margin(tri, parent, geo, m)
        if len(tri) == 0:
            raise ValueError(f"margin: {m} m leaves no contact area (the mesh is {geo.size:.3g} m "
                             "across)")
        fields = _atlas_fields([_block_atlas(tri, parent)], geo)
        return dict(fields, geometry=geo, margin=m, region_name="all faces" if m == 0 else
                    f"all faces, {m:.3g} m from facet edges", is_convex=geo.is_convex)

    @classmethod
    def _from_triangles(cls, geo, blocks, margin, region):
        # computed from a validated geometry: the raw (pytree) constructor
        return cls._raw(**_atlas_fields(blocks, geo), geometry=geo, margin=margin,
                        region_name=region, is_convex=geo.is_convex)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_trimesh(cls, mesh, units="m", origin="file", margin=0.0, coplanar_tol=1e-5,
                     repair=True, _source=None) -> Mesh:
        """A Mesh from a ``trimesh.Trimesh``.

        Args:
            mesh: the trimesh object (not modified).
            repair: merge vertices at equal positions (also across texture seams), drop faces
                of zero area and, if the winding is inconsistent, orient the faces consistently
                (trimesh.repair.fix_winding); the checks still refuse a mesh that is then not
                watertight or not manifold (no hole is filled).
            units, origin, margin, coplanar_tol: as :class:`Mesh`.
        """
        try:
            import trimesh
        except ImportError as err:  # pragma: no cover - extra missing
            raise ImportError("Mesh.from_trimesh needs trimesh: pip install "
                              "'robustgrasp[mesh]'") from err
        if isinstance(mesh, trimesh.Scene):
            mesh = mesh.dump(concatenate=True)
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
        if repair:
            mesh = mesh.copy()
            # texture / normal seams split vertices in OBJ files: merge by position only
            mesh.merge_vertices(merge_tex=True, merge_norm=True)
            f = mesh.faces
            ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
            size = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
            ok &= np.asarray(mesh.area_faces) > _DEGENERATE_AREA * size * size
            if not ok.all():
                mesh.update_faces(ok)
                mesh.remove_unreferenced_vertices()
        args = (units, origin, margin, coplanar_tol, _source)
        try:
            return cls(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces), *args)
        except ValueError as err:
            if not (repair and "inconsistent winding" in str(err)):
                raise
        trimesh.repair.fix_winding(mesh)
        return cls(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces), *args)

    @classmethod
    def from_file(cls, path, units="m", origin="file", margin=0.0, coplanar_tol=1e-5,
                  repair=True) -> Mesh:
        """A Mesh from an STL, OBJ, PLY or OFF file (read by trimesh, extra ``[mesh]``).

        Args:
            path: the file. A file holding several meshes is merged into one.
            units: the file's length unit (``"m"``, ``"mm"``, ``"cm"``, ``"in"`` or a factor).
            origin, margin, coplanar_tol, repair: as :meth:`from_trimesh`.
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ValueError(f"path: no such file {path!r}")
        ext = os.path.splitext(path)[1].lower()
        if ext not in (".stl", ".obj", ".ply", ".off"):
            raise ValueError(f"path: unsupported mesh format {ext!r} (STL, OBJ, PLY or OFF)")
        try:
            import trimesh
        except ImportError as err:  # pragma: no cover - extra missing
            raise ImportError("Mesh.from_file needs trimesh: pip install "
                              "'robustgrasp[mesh]'") from err
        try:
            tm = trimesh.load(path, force="mesh", process=True)
        except Exception as err:  # trimesh raises many types on broken files
            raise ValueError(f"path: trimesh could not read {path!r}: {err}") from err
        return cls.from_trimesh(tm, units, origin, margin, coplanar_tol, repair,
                                _source=os.path.abspath(path))

    @classmethod
    def from_dict(cls, spec) -> Mesh:
        """A Mesh from :meth:`to_dict`'s output (``{"type": "Mesh", "file": ..., ...}``)."""
        spec = dict(spec)
        if spec.pop("type", "Mesh") != "Mesh" or "file" not in spec:
            raise ValueError(f"spec: expected {{'type': 'Mesh', 'file': ...}}, got {spec!r}")
        return cls.from_file(spec.pop("file"), **spec)

    def to_dict(self) -> dict:
        """JSON-able recipe of a file-loaded mesh (``from_dict`` reloads it; regions are not
        recorded)."""
        g = self.geometry
        if g.source is None:
            raise ValueError("mesh: built from arrays, not a file; save it (e.g. with trimesh) "
                             "to describe it by a file")
        origin = g.origin if g.origin != "point" else (g.origin_offset / g.scale).tolist()
        return {"type": "Mesh", "file": g.source, "units": g.units, "origin": origin,
                "margin": self.margin, "coplanar_tol": g.coplanar_tol}

    # ------------------------------------------------------------------ geometry shortcuts
    @property
    def vertices(self) -> np.ndarray:
        """(V, 3) vertices [m], object frame (float64 numpy)."""
        return self.geometry.vertices

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) vertex indices, counter-clockwise seen from outside (outward normals)."""
        return self.geometry.faces

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) *inward* unit face normals (the contact normals)."""
        return -self.geometry.face_normals

    @property
    def facets(self) -> np.ndarray:
        """(F,) facet label of each face (maximal connected sets of coplanar faces)."""
        return self.geometry.facets

    @property
    def area(self) -> float:
        """Surface area of the whole mesh [m^2]."""
        return self.geometry.area

    @property
    def volume(self) -> float:
        """Enclosed volume [m^3]."""
        return self.geometry.volume

    @property
    def center_of_mass(self) -> np.ndarray:
        """(3,) centre of mass of the solid at uniform density [m], object frame."""
        return self.geometry.center_of_mass

    @property
    def n_triangles(self) -> int:
        """Number of contact triangles (faces after margin / region clipping)."""
        return int(self._a.shape[0])

    def contact_triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """(triangles (T, 3, 3) [m], face index (T,)): the contact surface, object frame."""
        A = np.asarray(self._a, np.float64)
        tri = np.stack([A, A + np.asarray(self._e1, np.float64),
                        A + np.asarray(self._e2, np.float64)], axis=1)
        return tri, np.asarray(self._face).astype(np.int64)

    def facet_table(self) -> dict:
        """Per facet: ``normal`` (n, 3) inward, ``area`` (n,) [m^2], ``centroid`` (n, 3) [m],
        ``faces`` (list of face-index arrays) -- to choose regions by facet."""
        g = self.geometry
        lab = g.facets
        area = np.bincount(lab, g.face_areas, g.n_facets)
        cen = np.stack([np.bincount(lab, g.face_areas * g.vertices[g.faces].mean(1)[:, i],
                                    g.n_facets) for i in range(3)], 1) / area[:, None]
        nrm = np.stack([np.bincount(lab, g.face_areas * g.face_normals[:, i], g.n_facets)
                        for i in range(3)], 1)
        nrm = -nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        order = np.argsort(lab, kind="stable")
        split = np.split(order, np.cumsum(np.bincount(lab, minlength=g.n_facets))[:-1])
        return dict(normal=nrm, area=area, centroid=cen, faces=split)

    def __repr__(self):
        g = self.geometry
        ext = np.ptp(g.vertices, axis=0)
        src = f", file={os.path.basename(g.source)!r}" if g.source else ""
        return (f"Mesh(faces={len(g.faces)}, vertices={len(g.vertices)}, extent="
                f"[{ext[0]:.4g}, {ext[1]:.4g}, {ext[2]:.4g}] m, origin={g.origin!r} at "
                f"{_fmt_point(g.origin_offset)} m in the file frame, convex={g.is_convex}, "
                f"margin={self.margin:.3g} m, region={self.region_name!r}, "
                f"contact triangles={self.n_triangles}{src})")

    def summary(self) -> str:
        """A readable description: size, frame (torque origin), mass properties, contact set."""
        g = self.geometry
        lo, hi = g.vertices.min(0), g.vertices.max(0)
        lines = [
            f"Mesh: {len(g.faces)} faces, {len(g.vertices)} vertices, {g.n_facets} facets, "
            f"{int(g.sharp.sum())} sharp edges" + (f", from {g.source}" if g.source else ""),
            f"  units: {g.units} (x {g.scale:g} to metres); all lengths below in m",
            f"  torque origin: {g.origin!r}, at {_fmt_point(g.origin_offset)} in the file's "
            "frame (its coordinates in metres)",
            f"  bounds (object frame): {_fmt_point(lo)} .. {_fmt_point(hi)}",
            f"  area {g.area:.6g} m^2, volume {g.volume:.6g} m^3, centre of mass "
            f"{_fmt_point(g.center_of_mass)}, convex: {g.is_convex}",
            f"  contact surface: {self.region_name}; {self.n_triangles} triangles, "
            f"{self.contact_area:.6g} m^2 in {int(self._block_lo.shape[0])} block(s); normals: "
            "flat face normals (inward)",
        ]
        return "\n".join(lines)

    # ------------------------------------------------------------------ the shape interface
    def boundary(self, u):
        """Contact point and inward face normal at ONE parameter u = (u1, u2).

        Args:
            u: (2,) parameter, any real values (``wrap`` is applied: u1 modulo 1, u2 reflected).

        Returns:
            (point (3,) [m], normal (3,)) in the object frame; the normal is the flat inward
            normal of the face holding the point.
        """
        u = jnp.asarray(u, default_float())
        if u.shape != (2,):
            raise ValueError(
                f"u: boundary takes one parameter of shape (2,), got {u.shape}; batch with "
                "jax.vmap(shape.boundary)"
            )
        j, a, b = self._locate(self.wrap(u))
        beta, gamma = _cell_map(a, b)
        p = self._a[j] + beta * self._e1[j] + gamma * self._e2[j]
        return p, self._normal[j]

    def _locate(self, u):
        """(triangle index, a, b) of a wrapped parameter."""
        sb, sr, st = self._steps
        u1, u2 = u[0], u[1]
        nb = self._block_lo.shape[0]
        blk = _bisect(self._block_lo, u1, 0, nb, sb)
        x = jnp.clip((u1 - self._block_lo[blk]) / self._block_w[blk], 0.0, 1.0)
        r = _bisect(self._row_lo, u2, self._block_row[blk], self._block_row[blk + 1], sr)
        b = jnp.clip((u2 - self._row_lo[r]) / self._row_h[r], 0.0, 1.0)
        j = _bisect(self._tri_lo, x, self._row_start[r], self._row_start[r + 1], st)
        a = jnp.clip((x - self._tri_lo[j]) / self._tri_w[j], 0.0, 1.0)
        return j, a, b

    def wrap(self, params):
        """Parameters (..., 2) mapped into [0, 1) x [0, 1]: u1 modulo 1, u2 reflected at 0 and 1
        (period 2), so the point is continuous in u2 across the square's top and bottom."""
        u = jnp.asarray(params, default_float())
        w = jnp.mod(u[..., 1], 2.0)
        return jnp.stack([jnp.mod(u[..., 0], 1.0), jnp.where(w > 1.0, 2.0 - w, w)], axis=-1)

    def random_params(self, key, k: int) -> jax.Array:
        """(k, 2) parameters uniform in [0, 1)^2: exactly area-uniform on the contact surface."""
        return jax.random.uniform(key, (k, 2), dtype=default_float())

    def sample_boundary(self, n: int) -> jax.Array:
        """(n, 3) points of the WHOLE surface (not only the contact region), area-uniform and
        deterministic (a low-discrepancy sequence), for plots. The exact geometry is
        ``vertices`` / ``faces``."""
        g = self.geometry
        i = np.arange(n) + 0.5
        phi1, phi2 = 0.7548776662466927, 0.5698402909980532  # R2 sequence (plastic number)
        w = np.stack([np.mod(i * phi1, 1.0), np.mod(i * phi2 + 0.5, 1.0)], 1)
        cdf = np.cumsum(g.face_areas) / g.area
        f = np.minimum(np.searchsorted(cdf, w[:, 0] * cdf[-1], side="right"), len(cdf) - 1)
        lo = np.concatenate([[0.0], cdf[:-1]])[f]
        a = np.clip((w[:, 0] - lo) / (cdf[f] - lo), 0, 1)
        b = w[:, 1]
        lower = a >= b
        beta = np.where(lower, a - b / 2, a / 2)
        gamma = np.where(lower, b / 2, b - a / 2)
        T = g.vertices[g.faces[f]]
        P = T[:, 0] + beta[:, None] * (T[:, 1] - T[:, 0]) + gamma[:, None] * (T[:, 2] - T[:, 0])
        return jnp.asarray(P, default_float())

    # ------------------------------------------------------------------ parameters <-> points
    def face_of(self, params) -> np.ndarray:
        """(k,) index of the mesh face holding each parameter (k, 2)."""
        u = jnp.asarray(params, default_float()).reshape(-1, 2)
        return np.asarray(_face_batch(self, u))

    def params_at(self, points, normals=None, tol=None) -> np.ndarray:
        """Parameters (k, 2) of given contact points (the inverse of :meth:`boundary`).

        Args:
            points: (k, 3) points on the contact surface [m], object frame.
            normals: optional (k, 3) inward normals to choose between faces that meet at an
                edge (the contact triangle whose normal is closest is taken).
            tol: largest accepted distance from the contact surface [m] (default 1e-9 of the
                mesh size); a point farther away raises ValueError.

        Returns:
            (k, 2) float64 u with ``boundary(u)`` within ~1e-12 of the point (float64).
        """
        P = np.asarray(points, np.float64)
        if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
            raise ValueError(f"points: expected finite (k, 3), got shape {P.shape}")
        g = self.geometry
        tol = 1e-9 * g.size if tol is None else float(tol)
        A = np.asarray(self._a, np.float64)
        E1, E2 = np.asarray(self._e1, np.float64), np.asarray(self._e2, np.float64)
        nrm = np.asarray(self._normal, np.float64)
        out = np.zeros((len(P), 2))
        tables = {k: np.asarray(getattr(self, k), np.float64) for k in
                  ("_tri_lo", "_tri_w", "_row_lo", "_row_h", "_block_lo", "_block_w")}
        tables["_row_start"] = np.asarray(self._row_start)
        tables["_block_row"] = np.asarray(self._block_row)
        for i, p in enumerate(P):  # k points (few): vectorised over the triangles
            beta, gamma, dist = _closest_on_triangles(p, A, E1, E2)
            cand = dist <= dist.min() + tol
            if dist.min() > tol:
                raise ValueError(f"points: point {i} {p.tolist()} is {dist.min():.3g} m from the "
                                 f"contact surface ({self.region_name}); tol = {tol:.3g} m")
            if normals is not None:
                nn = np.asarray(normals, np.float64)[i]
                score = np.where(cand, nrm @ (nn / np.linalg.norm(nn)), -np.inf)
            else:
                score = np.where(cand, -dist, -np.inf)
            j = int(np.argmax(score))
            out[i] = _u_of(tables, j, beta[j], gamma[j])
        return out



    # ------------------------------------------------------------------ regions
    def region(self, faces=None, facets=None, box=None, normal=None, max_angle=1e-3,
               margin=None, name=None) -> Mesh:
        """The same object with contacts restricted to a region (all given criteria at once).

        Args:
            faces: allowed mesh face indices.
            facets: allowed facet labels (see :attr:`facets`, :meth:`facet_table`).
            box: ``(lo (3,), hi (3,))`` [m], object frame: contact triangles are clipped to it.
            normal: (3,) an *inward* contact-normal direction; only faces whose inward normal is
                within ``max_angle`` [rad] of it are kept (e.g. ``(0, 0, 1)``: faces touched
                from below, like the bottom of a part resting on locators).
            margin: [m] an additional edge margin (see :class:`Mesh`), None: keep the current.
            name: description (default: built from the criteria).

        Returns:
            A Mesh with the same geometry (and torque origin) and the restricted contact
            surface; ValueError if nothing is left.
        """
        g = self.geometry
        tri, parent = self.contact_triangles()
        keep = np.ones(len(tri), bool)
        desc = []
        if faces is not None:
            fa = np.asarray(faces).reshape(-1)
            if fa.size == 0 or not np.issubdtype(fa.dtype, np.integer) or fa.min() < 0 or \
                    fa.max() >= len(g.faces):
                raise ValueError(f"faces: expected face indices in [0, {len(g.faces)}), got "
                                 f"{faces!r}")
            allowed = np.zeros(len(g.faces), bool)
            allowed[fa] = True
            keep &= allowed[parent]
            desc.append(f"{fa.size} faces")
        if facets is not None:
            fc = np.asarray(facets).reshape(-1)
            if fc.size == 0 or not np.issubdtype(fc.dtype, np.integer) or fc.min() < 0 or \
                    fc.max() >= g.n_facets:
                raise ValueError(f"facets: expected facet labels in [0, {g.n_facets}), got "
                                 f"{facets!r}")
            allowed = np.zeros(g.n_facets, bool)
            allowed[fc] = True
            keep &= allowed[g.facets[parent]]
            desc.append(f"facets {fc.tolist()}" if fc.size <= 6 else f"{fc.size} facets")
        if normal is not None:
            n = np.asarray(normal, np.float64)
            if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
                raise ValueError(f"normal: expected a nonzero (3,) direction, got {normal!r}")
            ang = real(max_angle, "max_angle")
            n = n / np.linalg.norm(n)
            keep &= -g.face_normals[parent] @ n >= np.cos(ang)
            desc.append(f"inward normal within {ang:.3g} rad of {_fmt_point(n)}")
        tri, parent = tri[keep], parent[keep]
        if box is not None:
            try:
                lo, hi = (np.asarray(x, np.float64) for x in box)
            except (TypeError, ValueError) as err:
                raise ValueError(f"box: expected (lo (3,), hi (3,)), got {box!r}") from err
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
                raise ValueError(f"box: expected lo < hi, each (3,), got {box!r}")
            eye = np.eye(3)
            nrm = np.concatenate([eye, -eye])[None].repeat(len(tri), 0)
            off = np.concatenate([lo, -hi])[None].repeat(len(tri), 0)
            tri, parent = _clip(tri, parent, nrm, off, g)
            desc.append(f"box {_fmt_point(lo)} .. {_fmt_point(hi)}")
        m = self.margin
        if margin is not None:
            m2 = real(margin, "margin")
            if m2 < 0:
                raise ValueError(f"margin: must be >= 0 [m], got {m2}")
            if m2 > 0 and len(tri):
                tri, parent = _apply_margin(tri, parent, g, m2)
            m = max(m, m2)
            desc.append(f"{m2:.3g} m from facet edges")
        if len(tri) == 0:
            raise ValueError(f"region: no contact area left ({'; '.join(desc) or 'no criteria'}"
                             f" within {self.region_name})")
        label = name if name is not None else "; ".join(desc) or self.region_name
        return Mesh._from_triangles(g, [_block_atlas(tri, parent)], m, label)

    def with_regions(self, *regions) -> tuple[Mesh, tuple]:
        """Several regions of this object in one parameter space, for per-contact regions.

        Args:
            *regions: Meshes of the same object (from :meth:`region`).

        Returns:
            (mesh, boxes): a Mesh whose u1 axis holds the regions side by side (widths in
            proportion to their areas) and, per region, its parameter box
            ``((u1_lo, u1_hi), (0, 1))`` for ``Constraints(contact_regions={i: boxes[r]})``.
            Inside a box, uniform parameters are area-uniform on that region. Sampling the
            whole parameter square counts area that belongs to several regions once for each.
        """
        if not regions:
            raise ValueError("regions: expected at least one region")
        blocks = []
        for i, r in enumerate(regions):
            if not isinstance(r, Mesh) or r.geometry != self.geometry:
                raise ValueError(f"regions: region {i} is not a region of this mesh")
            if int(r._block_lo.shape[0]) != 1:
                raise ValueError(f"regions: region {i} already holds several regions")
            blocks.append(_block_atlas(*r.contact_triangles()))
        out = Mesh._from_triangles(self.geometry, blocks, max(r.margin for r in regions),
                                   " | ".join(r.region_name for r in regions))
        lo = np.asarray(out._block_lo, np.float64)
        w = np.asarray(out._block_w, np.float64)
        hi = np.minimum(lo + w, 1.0)
        boxes = tuple(((float(a), float(b)), (0.0, 1.0)) for a, b in zip(lo, hi))
        return out, boxes


def _u_of(t, j, beta, gamma):
    """u of triangle j's barycentric coordinates (beta, gamma), nudged inside its cell."""
    if beta >= gamma:
        a, b = beta + gamma, 2 * gamma
    else:
        a, b = 2 * beta, beta + gamma
    eps = 1e-12
    a, b = min(max(a, 0.0), 1 - eps), min(max(b, 0.0), 1 - eps)
    r = int(np.searchsorted(t["_row_start"], j, side="right") - 1)
    blk = int(np.searchsorted(t["_block_row"], r, side="right") - 1)
    x = t["_tri_lo"][j] + a * t["_tri_w"][j]
    return (t["_block_lo"][blk] + x * t["_block_w"][blk], t["_row_lo"][r] + b * t["_row_h"][r])


@jax.jit
def _face_batch(mesh, u):
    return mesh._face[jax.vmap(lambda x: mesh._locate(mesh.wrap(x))[0])(u)]


def _fmt_point(p):
    return "(" + ", ".join(f"{float(x):.6g}" for x in p) + ")"


def _closest_on_triangles(p, A, E1, E2):
    """Barycentric (beta, gamma) of the closest point to p on each triangle, and its distance."""
    # minimise |A + b E1 + c E2 - p|^2 over the triangle: check the interior solution, else the
    # three edges (a standard closest-point construction, vectorised over triangles)
    d = A - p
    a11 = np.einsum("ij,ij->i", E1, E1)
    a12 = np.einsum("ij,ij->i", E1, E2)
    a22 = np.einsum("ij,ij->i", E2, E2)
    r1 = -np.einsum("ij,ij->i", E1, d)
    r2 = -np.einsum("ij,ij->i", E2, d)
    det = a11 * a22 - a12 * a12
    b = (a22 * r1 - a12 * r2) / det
    c = (a11 * r2 - a12 * r1) / det
    cands = [(b, c)]
    t = np.clip(r1 / a11, 0, 1)
    cands.append((t, np.zeros_like(t)))  # edge AB
    t = np.clip(r2 / a22, 0, 1)
    cands.append((np.zeros_like(t), t))  # edge AC
    # edge BC: A + E1 + t (E2 - E1)
    e3 = E2 - E1
    t = np.clip(-np.einsum("ij,ij->i", e3, d + E1) / np.einsum("ij,ij->i", e3, e3), 0, 1)
    cands.append((1 - t, t))
    best_b, best_c = np.zeros_like(b), np.zeros_like(b)
    best = np.full(len(b), np.inf)
    for k, (bb, cc) in enumerate(cands):
        inside = (bb >= 0) & (cc >= 0) & (bb + cc <= 1) if k == 0 else np.ones(len(bb), bool)
        q = d + bb[:, None] * E1 + cc[:, None] * E2
        dist = np.where(inside, np.linalg.norm(q, axis=1), np.inf)
        better = dist < best
        best = np.where(better, dist, best)
        best_b = np.where(better, bb, best_b)
        best_c = np.where(better, cc, best_c)
    return best_b, best_c, best

