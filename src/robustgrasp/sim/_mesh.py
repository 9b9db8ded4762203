"""Triangle meshes (``shapes.Mesh``) in the MuJoCo scene: exact contact geometry, mesh inertia.

MuJoCo (and MJX) collide convex geometry only: a mesh geom is replaced by its convex hull. So:

* **Convex mesh** (``mesh_collision="convex"``, the default for ``Mesh.is_convex``): one mesh
  geom with the mesh's own vertices and faces. Its hull *is* the part, every face of the part
  is a face of the hull, and a finger touching a face meets it with the face's exact normal --
  the normal the certificate used (flat face normals, exact for polyhedral parts).
* **Non-convex mesh** (``mesh_collision="pads"``, the default otherwise): the part is split into
  convex pieces by CoACD (approximate convex decomposition, the ``[sim-mesh]`` extra, imported
  lazily and cached per mesh digest, :func:`convex_pieces`), and each finger touches an exact
  **contact pad**: a thin box whose outer face lies in the plane of the contact's face, centred
  at the contact point, with the face's normal. Each finger collides with its own pad only.
  Why pads: CoACD's pieces are convex hulls of cut parts and move the surface by up to its
  concavity threshold (~1e-3 of the size; measured on an L-bracket: its two pieces have
  1.7e-4 more volume than the part), far more than the ~1e-7 m contact penetrations the
  quasi-rigid check resolves, and their faces near a contact need not keep its normal. The
  pieces are the scene's body (for a viewer, for other bodies a user adds), not collided with the
  fingers. What a finger could touch besides its face is checked exactly on the mesh instead
  (:func:`check_mesh_contacts`): the finger sphere must stay ``mesh_clearance`` away from every
  part of the surface outside its face's plane (a 3 mm finger 1 mm from a concave edge would
  also press on the other wall: a different grasp). The quasi-static motions are ~f0 / sigma
  (~1e-3 of the size, below the clearance), so a finger never reaches another piece.

The contact points must lie on the mesh with the normals of their faces (``ValueError``
otherwise): the simulated part is then exactly the certified one at every contact.

**Inertia.** The object's inertial frame is the mesh's: its centre of mass and the inertia
tensor of the solid (signed tetrahedra, exact for a closed mesh), scaled to the object's mass:
``settings.object_mass``, else ``settings.object_density`` x volume (e.g. 2700 kg/m^3 for
aluminium), else the numerical default of the analytic scenes (the fingers' total mass). The
quasi-rigid steady state does not depend on the mass (the load's weight belongs in W; MuJoCo's
gravity is off), and the numerical mass is the faithful default: MuJoCo's soft contacts and
friction are impedances in *acceleration* units, so their stiffness in N/m scales with the
bodies' mass, and a light part between the numerically heavy fingers (mass 2 sigma dt^2, which
resolves their springs) creeps. Measured on the 4-finger box mesh at 1.1x its minimal preload
(32 cases, worst corners): numerical mass (22 kg) all held, force changes within 8e-4 N of
the model; aluminium (0.52 kg) 28/32 "slipped" by ~6e-8 m (0.2 N released, above the 1 %
criterion), forces off by 0.04 N; at dt = 0.3 ms still 18/32. Use a physical density to look
at transients, not to label cases.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["convex_pieces", "mass_properties", "check_mesh_contacts", "mesh_object_xml",
           "is_mesh"]

#: CoACD results per (mesh digest, options): a test or a sweep decomposes a part once
_PIECES: dict = {}


def is_mesh(shape) -> bool:
    """True for a ``shapes.Mesh`` (a closed triangle mesh with a validated geometry)."""
    g = getattr(shape, "geometry", None)
    return g is not None and hasattr(g, "faces") and hasattr(g, "digest")


def convex_pieces(mesh, threshold: float = 0.05, **coacd_options) -> list:
    """Convex decomposition of a mesh by CoACD (cached per mesh digest and options).

    Args:
        mesh: a ``shapes.Mesh`` (object frame, metres).
        threshold: CoACD's concavity threshold in (0, 1] (smaller: more, tighter pieces; its
            default 0.05).
        **coacd_options: passed to ``coacd.run_coacd`` (e.g. ``max_convex_hull``,
            ``preprocess_mode``); ``seed`` defaults to 0 (deterministic).

    Returns:
        list of (vertices (n, 3) [m], faces (f, 3)) convex pieces in the object frame. A convex
        mesh is returned as itself (one piece), without running CoACD.

    Examples:
        A convex mesh is its own single piece (CoACD, the ``[sim-mesh]`` extra, runs only for a
        non-convex one):

        >>> V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.02
        >>> F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        ...               [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        >>> pieces = rg.sim.convex_pieces(shapes.Mesh(V, F))
        >>> len(pieces), pieces[0][0].shape
        (1, (8, 3))
    """
    if not is_mesh(mesh):
        raise ValueError(f"mesh: expected a shapes.Mesh, got {type(mesh).__name__}")
    th = float(threshold)
    if not 0.0 < th <= 1.0:
        raise ValueError(f"threshold: CoACD's concavity threshold must be in (0, 1], got {th}")
    g = mesh.geometry
    if g.is_convex:
        return [(np.asarray(g.vertices, float), np.asarray(g.faces, np.int64))]
    opts = dict(seed=0)
    opts.update(coacd_options)
    key = (g.digest, th, tuple(sorted(opts.items())))
    if key not in _PIECES:
        try:
            import coacd
        except ImportError as e:
            raise ImportError(
                "a non-convex mesh needs CoACD for its convex decomposition: "
                "pip install 'robustgrasp[sim-mesh]'"
            ) from e
        coacd.set_log_level("error")
        parts = coacd.run_coacd(coacd.Mesh(np.asarray(g.vertices, float),
                                           np.asarray(g.faces, np.int64)),
                                threshold=th, **opts)
        pieces = []
        for V, F in parts:
            V, F = np.asarray(V, float), np.asarray(F, np.int64)
            if len(V) >= 4 and mass_properties(V, F)[0] > 1e-12 * g.size**3:
                pieces.append((V, F))
        if not pieces:  # pragma: no cover - CoACD always returns a piece for a solid
            raise ValueError("mesh: CoACD returned no convex piece of positive volume")
        _PIECES[key] = pieces
    return _PIECES[key]


def mass_properties(vertices, faces):
    """(volume [m^3], centre of mass (3,) [m], inertia (3, 3) about it at unit density [m^5]).

    Exact for a closed, outward-wound triangle mesh: the solid is a signed sum of tetrahedra
    (0, a, b, c); each has volume v = a . (b x c) / 6 and second moment
    v / 20 (a a^T + b b^T + c c^T + s s^T), s = a + b + c. The inertia about the centre of mass
    is tr(C) 1 - C with C the central second moment.

    Examples:
        A 2 cm cube: volume 8e-6 m^3, centre (1, 1, 1) cm, inertia a^5 / 6 about it
        (unit density):

        >>> V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.02
        >>> F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        ...               [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        >>> vol, com, inertia = rg.sim.mesh_mass_properties(V, F)
        >>> round(vol * 1e6, 12), (com.round(12) + 0.0).tolist()
        (8.0, [0.01, 0.01, 0.01])
        >>> bool(np.allclose(inertia, 0.02 ** 5 / 6 * np.eye(3)))
        True
    """
    V = np.asarray(vertices, float)
    F = np.asarray(faces, np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    vol = float(v.sum())
    s = a + b + c
    com = (v[:, None] * s).sum(0) / 4.0 / vol
    C = np.einsum("i,ij,ik->jk", v, a, a) + np.einsum("i,ij,ik->jk", v, b, b)
    C += np.einsum("i,ij,ik->jk", v, c, c) + np.einsum("i,ij,ik->jk", v, s, s)
    C = C / 20.0 - vol * np.outer(com, com)
    return vol, com, np.trace(C) * np.eye(3) - C


def _closest(p, V, F):
    from ..shapes._mesh import _closest_on_triangles

    A = V[F[:, 0]]
    E1, E2 = V[F[:, 1]] - A, V[F[:, 2]] - A
    b, c, d = _closest_on_triangles(p, A, E1, E2)
    q = A + b[:, None] * E1 + c[:, None] * E2
    return q, d


def check_mesh_contacts(mesh, contacts, finger_radius=None, clearance=0.0):
    """Contacts on the mesh's faces with their faces' normals; fingers clear of other walls.

    Args:
        mesh: ``shapes.Mesh``.
        contacts: ``rg.Contacts`` (spatial), object frame.
        finger_radius: [m] the finger spheres' radius; None: no clearance check.
        clearance: [m] a finger sphere resting on its contact (centre at p - r n) must keep
            this distance from every point of the surface off its contact's plane.

    Raises:
        ValueError: a point farther than 1e-6 of the mesh size from the surface, a normal that
            differs from every nearest face's inward normal by more than 1e-6, or a finger that
            would touch another part of the object.
    """
    g = mesh.geometry
    V, F = np.asarray(g.vertices, float), np.asarray(g.faces, np.int64)
    n_in = -np.asarray(g.face_normals, float)
    P = np.asarray(contacts.points, float)
    N = np.asarray(contacts.normals, float)
    tol = 1e-6 * g.size
    for i, (p, n) in enumerate(zip(P, N, strict=True)):
        _, d = _closest(p, V, F)
        near = np.flatnonzero(d <= d.min() + tol)
        if d.min() > tol:
            raise ValueError(
                f"contacts: point {i} {p.tolist()} is {d.min():.3g} m from the mesh surface: "
                "the simulated part would not be the certified one"
            )
        err = np.linalg.norm(n_in[near] - n, axis=1).min()
        if err > 1e-6:
            raise ValueError(
                f"contacts: normal {i} {n.tolist()} differs from its face's inward normal by "
                f"{err:.3g} (the physics uses the flat face normals, as the certificate does)"
            )
        if finger_radius is None:
            continue
        r = float(finger_radius)
        center = p - r * n
        q, d = _closest(center, V, F)
        off_plane = np.abs((q - p) @ n) > tol
        bad = off_plane & (d < r + float(clearance))
        if np.any(bad):
            j = int(np.flatnonzero(bad)[np.argmin(d[bad])])
            raise ValueError(
                f"contacts: finger {i} (a {r:.3g} m sphere at point {p.tolist()}) comes within "
                f"{d[j] - r:.3g} m of another wall of the part (face {j}, clearance needed "
                f"{clearance:.3g} m): it would press there too. Keep contacts farther from "
                "concave edges (Mesh(..., margin=...) >= the finger radius) or use a smaller "
                "SimSettings.finger_radius"
            )


@dataclasses.dataclass(frozen=True)
class ObjectGeometry:
    """The object's MJCF parts: assets, geoms, finger pair targets and inertial frame."""

    asset: str
    geoms: list
    radius: float
    pair_geoms: list  # (k,) geom name each finger collides with
    com: np.ndarray | None = None  # (3,) [m], object frame
    inertia_per_mass: np.ndarray | None = None  # (3, 3) inertia / mass [m^2] about the com
    volume: float | None = None
    n_pieces: int = 1


def _fmt(x) -> str:
    """An MJCF number list: the entries of x, 17 significant digits (exact doubles), spaced."""
    return " ".join(f"{float(v):.17g}" for v in np.ravel(x))


def mesh_object_xml(mesh, settings, contacts) -> ObjectGeometry:
    """The MJCF of a ``shapes.Mesh`` object (module docstring): convex hull or pads + pieces."""
    mode = settings.mesh_collision
    if mode not in ("auto", "convex", "pads"):
        raise ValueError(f"settings: mesh_collision must be 'auto', 'convex' or 'pads', got "
                         f"{mode!r}")
    g = mesh.geometry
    if mode == "auto":
        mode = "convex" if g.is_convex else "pads"
    if mode == "convex" and not g.is_convex:
        raise ValueError(
            "settings: mesh_collision='convex' needs a convex mesh (MuJoCo collides the convex "
            "hull); this one is not convex: use 'pads' (the default for it)"
        )
    V, F = np.asarray(g.vertices, float), np.asarray(g.faces, np.int64)
    radius = float(np.max(np.linalg.norm(V, axis=1)))
    vol, com, inertia = mass_properties(V, F)
    check_mesh_contacts(mesh, contacts, settings.finger_radius if mode == "pads" else None,
                        settings.mesh_clearance)
    common = 'contype="0" conaffinity="0"'
    if mode == "convex":
        asset = f'<mesh name="object_mesh" vertex="{_fmt(V)}" face="{_fmt(F)}"/>'
        geoms = [f'<geom name="object" type="mesh" mesh="object_mesh" {common} '
                 'rgba="0.6 0.7 0.9 1"/>']
        return ObjectGeometry(asset, geoms, radius, ["object"] * contacts.k, com,
                              inertia / vol, vol, 1)
    pieces = convex_pieces(mesh, settings.coacd_threshold)
    assets, geoms = [], []
    for j, (Vp, Fp) in enumerate(pieces):
        assets.append(f'<mesh name="object_piece{j}" vertex="{_fmt(Vp)}" face="{_fmt(Fp)}"/>')
        geoms.append(f'<geom name="object_piece{j}" type="mesh" mesh="object_piece{j}" '
                     f'{common} group="1" rgba="0.6 0.7 0.9 0.5"/>')
    h = float(settings.contact_facet)
    if not h > 0:
        raise ValueError(f"settings: contact_facet (the pads' half-width) must be > 0 [m], got "
                         f"{h}")
    P = np.asarray(contacts.points, float)
    R = np.asarray(contacts.frames, float)  # columns (t1, t2, n), n inward
    names = []
    for i in range(contacts.k):
        # outer face at local z = -h/2 through p, the box inside the part along n
        pos = P[i] + 0.5 * h * R[i][:, 2]
        geoms.append(
            f'<geom name="object_pad{i}" type="box" size="{_fmt([h, h, 0.5 * h])}" '
            f'pos="{_fmt(pos)}" xyaxes="{_fmt(np.r_[R[i][:, 0], R[i][:, 1]])}" {common} '
            'rgba="0.3 0.5 0.9 1"/>'
        )
        names.append(f"object_pad{i}")
    return ObjectGeometry("".join(assets), geoms, radius, names, com, inertia / vol, vol,
                          len(pieces))
