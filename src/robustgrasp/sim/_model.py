"""The MuJoCo model of a quasi-rigid grasp: object, spring-loaded sphere fingers, stiff contacts.

The model (MJCF built as a string, compiled with ``mujoco.MjModel.from_xml_string``):

* **Object.** Planar: a body in the x-y plane on ``slide x``, ``slide y``, ``hinge z`` (joints
  ``obj_x, obj_y, obj_th``), all anchored at the object origin, i.e. the frame of the contact
  points. Spatial: a ``freejoint`` whose origin is the object origin. The centre of mass is put at
  the origin (explicit ``<inertial>``), so generalized forces on the object joints are exactly the
  wrench (f, tau) with tau about the object origin, the convention of ``rg.grasp_matrix``. The
  slides come before the hinge, so they are world-aligned; the free joint's torque is in the body
  frame: both equal the object frame to first order (rotations here are ~1e-3 rad).
* **Fingers.** Contact i is a sphere (radius ``finger_radius``, default 3 mm) on slide joints along
  its contact frame ``contacts.frames`` (t, n planar; t1, t2, n spatial; n only for frictionless
  contacts), axes fixed in the world = the object's initial frame; a soft finger (spatial model
  "soft") also turns on a hinge about n. Joint j has stiffness sigma_j (the paper's sigma_i^t,
  sigma_i^n; N m/rad for a torsion hinge) and spring reference f0_j / sigma_j, so at the initial
  pose the springs push the object with exactly the preload f0 (Gbar f0 = 0). The finger springs
  *are* the quasi-rigid contact compliance; the MuJoCo contact itself is made far stiffer (below).
* **Stiffness frames.** The bound's stiffness is diagonal in each contact's coordinates
  (t1, t2, n[, tau]), so in space its answer depends on the tangent frame: the frame is a
  physical property of a finger, the axes of its compliance. The fingers here are built along
  ``contacts.frames`` exactly, so a grasp built with other ``tangents=`` is another finger
  (different bound, different physics).
* **Wrench.** One motor per object degree of freedom (gear = unit vector); ``ctrl`` is the wrench
  (f_x, f_y, tau) or (f, tau), ramped by the caller.

MuJoCo settings and why (measured with mujoco 4.0.1 / mujoco-mjx 3.17; MuJoCo's defaults lose
30-90 % of the preload and let the object creep away under half its capacity):

=============================  =====================================================================
``cone="elliptic"``            Coulomb's cone itself, not a pyramid (the bound's cones are round).
``impratio="100"``             friction constraints 100x harder than normal ones: MuJoCo's friction
                               is regularised and creeps under load; this cuts creep to ~1e-9 m/s.
``noslip_iterations="10"``     post-solve that removes residual tangential slip (C MuJoCo only;
                               MJX ignores it and shows ~2e-7 m/s creep, still far below the slip
                               criterion over a 1 s run).
``solver="Newton"``            exact-enough constraint forces; ``tolerance`` 1e-12, 100 iters.
``ccd_tolerance="1e-10"``,     convex collision (sphere-ellipsoid, sphere-mesh) to ~1e-12 m: the
``ccd_iterations="200"``       default 1e-6 m jitters contact points by ~1e-7 m, which against
                               stiff springs (deflections ~1e-6 of the object) is a large force
                               error (measured: a certified ellipsoid grasp slipped in 20 % of
                               its cases at stiffness ratio 1000; none with 1e-10).
``nativeccd`` off for meshes   MuJoCo's native convex collision still jitters sphere-mesh contacts
                               by ~3e-7 m (a still grasp "slipped"); libccd is exact there, but
                               misses the ~1e-7 m sphere-ellipsoid penetrations the native code
                               resolves: native for primitives, libccd for meshes (``native_ccd``).
``timestep=1e-3``,             implicit joint springs / dampers: stiff finger springs are stable.
``integrator="implicitfast"``
``<pair solref="0.002 1">``    contact time constant 2 ms = 2 dt (MuJoCo clamps values below 2 dt);
``solimp="0.999 0.9999         impedance 0.999 from the first micron: steady penetration ~1e-7 m and
0.001 0.5 2"``                 a contact stiffness ~1e8 x m_eff N/m, >= 100x the finger springs, so
                               the contact is rigid next to the quasi-rigid springs (0.9999 as the
                               first value was fragile).
soft fingers: ``condim="4"``   friction (mu, mu, gamma): Coulomb plus torsional friction. MuJoCo's
                               elliptic condim-4 cone is (|f_t| / mu)^2 + (tau / gamma)^2 <= f_n^2,
                               inside the bound's soft cone {|f_t| <= mu f_n, |tau| <= gamma f_n}
                               and containing it once mu, gamma are scaled by sqrt 2
                               (``soft_friction_scale``): use 1 to show a failure, sqrt 2 to show
                               a hold.
finger mass >= 2 sigma dt^2    keeps every finger mode resolved by the time step (omega dt <= 0.7);
                               a soft finger's inertia likewise for its torsion hinge.
finger damping 2 sqrt(sigma m) critical damping per finger joint: quasi-static response, no ringing;
                               the object joints get critical damping against the finger springs
                               too. Damping changes no steady state (velocities are zero there).
start at steady penetration    each finger starts at the penetration the preload produces
                               (r = (1-d)/(d k) a0, MuJoCo's soft-constraint steady state), placed
                               with ``mj_geomDistance`` (so a mesh's inscribed facets are fine); a
                               short settle phase removes what is left before the load is applied.
contype = conaffinity = 0      only the explicit finger-object pairs collide.
=============================  =====================================================================

Shapes: primitives where MuJoCo has them (planar ``Ellipse`` -> ellipsoid with its equator in the
plane; ``Sphere``, ``Ellipsoid``, square ``Box``), otherwise a convex mesh of ``sample_boundary``
points (planar shapes extruded along z). MuJoCo and MJX collide convex geometry only, so a
non-convex analytic shape is a ``ValueError``. A triangle mesh (``shapes.Mesh``) is built from its
own vertices and faces (:mod:`robustgrasp.sim._mesh`): a convex part as one mesh geom, a
non-convex one as a CoACD decomposition with an exact contact pad (a thin box in the contact's
face plane) per finger; its inertial frame is the mesh's centre of mass and inertia tensor.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._mesh import _fmt

__all__ = ["Scene", "SimSettings", "build_mjcf", "build_model", "Disc", "shape_from_dict"]


# ---------------------------------------------------------------------------------- settings
@dataclasses.dataclass(frozen=True)
class SimSettings:
    """Numerical settings of the physics check (see the module docstring for the reasons).

    Attributes:
        timestep: [s].
        settle_time: [s] zero-load phase at the start; forces and poses are measured from its end.
        ramp_time: [s] the wrench grows linearly from 0 to w (quasi-static: >> the ~10-30 ms modes).
        hold_time: [s] the wrench is held; the steady state is read at the end.
        finger_radius: [m].
        finger_mass_factor: finger mass = factor * sigma_max * dt^2 (>= 1 for a resolved mode).
        object_mass: [kg] object mass; default None = the finger mass times the number of fingers.
        object_damping: object joint damping as a fraction of critical (see _object_damping).
        solref: contact (timeconst [s], dampratio).
        solimp: contact impedance (d0, dwidth, width [m], midpoint, power).
        impratio, noslip_iterations, iterations, tolerance: MuJoCo <option> values.
        integrator: "implicitfast" (or "implicit").
        slip_tol: [m] tangential slip of material points that counts as slipping (in the
            plane held cases stayed <= 1.2e-7 m, slipping ones >= 2e-4 m).
        slip_force_rtol: a contact also slipped if its slip times its stiffest tangential
            spring (the spring force the slip released) exceeds this x the largest normal
            preload. A real slip is tiny in metres with stiff springs (excess force / sigma,
            ~1e-7 m in 3-D, where the other fingers take the load); measured: held cases
            release <= 1e-3 of the preload, slipped ones >= 1.
        break_tol: [N] a normal spring force below this (over the hold phase) counts as broken.
        mesh_points: boundary samples for a convex mesh.
        contact_facet: [m] half-width of the flat facet put at each contact of a sampled mesh
            (0: none), and of the contact pads of a non-convex ``shapes.Mesh``.
        object_geom: "primitive" (MuJoCo primitives where they exist, else mesh), "mesh" (always
            a convex mesh with contact facets) or "auto": primitives on C MuJoCo, mesh on MJX,
            whose ellipsoid collision is not accurate enough (``_mesh_xml``).
        spin_rtol: a soft finger slipped (spun) if its spin times its torsional stiffness
            exceeds this x gamma x the largest normal preload (MuJoCo's spin friction creeps by
            up to ~6 % of that on held cases; a torsional witness released ~50 %).
        soft_friction_scale: MuJoCo's (mu, gamma) of a soft contact = this x the design's
            (module docstring: 1 shows failures, sqrt 2 holds).
        ccd_tolerance, ccd_iterations: MuJoCo's convex collision accuracy (module docstring).
        native_ccd: MuJoCo's native convex collision (True), libccd (False) or None: native
            for primitive objects, libccd for meshes (module docstring).
        mesh_collision: a ``shapes.Mesh`` object: "convex" (one mesh geom of its own vertices
            and faces; convex meshes only), "pads" (an exact thin box at each contact, the
            part itself a CoACD decomposition; ``robustgrasp.sim._mesh``) or "auto"
            (convex meshes "convex", others "pads").
        mesh_clearance: [m] with pads: a finger sphere must keep this distance from every wall
            of the part off its contact's plane (the quasi-static motions are ~1e-3 of the
            size at the default stiffness).
        coacd_threshold: CoACD's concavity threshold for a non-convex mesh's pieces.
        object_density: [kg/m^3] a mesh object's mass = density x volume (when
            ``object_mass`` is None); None: the numerical default (the fingers' total mass).
            Either way its centre of mass and inertia tensor are the mesh's. A physical mass
            makes MuJoCo's contacts softer and creepy next to the heavy numerical fingers
            (measured in ``robustgrasp.sim._mesh``): keep None to label cases.

    Examples:
        >>> s = rg.sim.SimSettings(finger_radius=0.002)
        >>> s.finger_radius, s.timestep
        (0.002, 0.001)
    """

    timestep: float = 1e-3
    settle_time: float = 0.05
    ramp_time: float = 0.30
    hold_time: float = 0.30
    finger_radius: float = 3e-3
    finger_mass_factor: float = 2.0
    object_mass: float | None = None
    object_damping: float = 0.0
    solref: tuple = (0.002, 1.0)
    solimp: tuple = (0.999, 0.9999, 0.001, 0.5, 2.0)
    impratio: float = 100.0
    noslip_iterations: int = 10
    iterations: int = 100
    tolerance: float = 1e-12
    integrator: str = "implicitfast"
    slip_tol: float = 1e-5
    break_tol: float = 1e-3
    mesh_points: int = 96
    contact_facet: float = 1.5e-3
    object_geom: str = "auto"
    slip_force_rtol: float = 1e-2
    spin_rtol: float = 0.2
    ccd_tolerance: float = 1e-10
    ccd_iterations: int = 200
    native_ccd: bool | None = None
    soft_friction_scale: float = 1.0
    mesh_collision: str = "auto"
    mesh_clearance: float = 1e-4
    coacd_threshold: float = 0.05
    object_density: float | None = None

    @property
    def n_settle(self) -> int:
        return int(round(self.settle_time / self.timestep))

    @property
    def n_ramp(self) -> int:
        return int(round(self.ramp_time / self.timestep))

    @property
    def n_hold(self) -> int:
        return int(round(self.hold_time / self.timestep))

    @property
    def n_steps(self) -> int:
        return self.n_settle + self.n_ramp + self.n_hold

    def load_profile(self) -> np.ndarray:
        """(n_steps,) the fraction of the wrench applied at each step: 0, linear ramp, 1."""
        s = np.zeros(self.n_steps)
        i0 = self.n_settle
        s[i0 : i0 + self.n_ramp] = (np.arange(self.n_ramp) + 1) / self.n_ramp
        s[i0 + self.n_ramp :] = 1.0
        return s


# ---------------------------------------------------------------------------------- shapes
@dataclasses.dataclass(frozen=True)
class Disc:
    """A planar disc of radius ``radius`` centred at the origin (a stand-in primitive).

    The full shape library is ``robustgrasp.shapes``; this class only lets the simulator run on a
    disc without it. Interface as there: ``dim``, ``is_convex``, ``sample_boundary(n)``.

    Examples:
        >>> disc = rg.sim.Disc(0.05)
        >>> disc.sample_boundary(4).round(12).tolist()[0], disc.dim
        ([0.05, 0.0], 2)
    """

    radius: float

    dim = 2
    is_convex = True

    def sample_boundary(self, n):
        s = 2 * np.pi * np.arange(n) / n
        return self.radius * np.stack([np.cos(s), np.sin(s)], -1)


def _shape_kind(shape) -> str:
    return type(shape).__name__


def _get(shape, *names):
    for name in names:
        if hasattr(shape, name):
            return getattr(shape, name)
    raise ValueError(
        f"shape: a {_shape_kind(shape)} without any of the attributes {names}; cannot build it"
    )


def shape_from_dict(spec: dict):
    """A shape from a JSON-style dict ``{"type": "Ellipse", "a": 0.05, "b": 0.025}``.

    Uses ``robustgrasp.shapes`` (any class there, keyword arguments passed through); ``"Disc"``
    works without it; ``"Mesh"`` reads its file (``shapes.Mesh.from_dict``: ``file``,
    ``units``, ``origin``, ``margin``).

    Examples:
        >>> ell = rg.sim.shape_from_dict({"type": "Ellipse", "a": 0.05, "b": 0.025})
        >>> type(ell).__name__, float(ell.a)
        ('Ellipse', 0.05)
    """
    spec = dict(spec)
    kind = spec.pop("type", None)
    if kind is None:
        raise ValueError("shape: a shape dict needs a 'type' field")
    if kind == "Disc":
        return Disc(**spec)
    try:
        from .. import shapes
    except ImportError as e:  # pragma: no cover - shapes module missing
        raise ValueError(f"shape: type {kind!r} needs robustgrasp.shapes ({e})") from e
    cls = getattr(shapes, kind, None)
    if cls is None:
        raise ValueError(f"shape: unknown shape type {kind!r}")
    if kind == "Mesh":  # a file-loaded mesh: {"type": "Mesh", "file": ..., "units": ...}
        return cls.from_dict(dict(spec, type="Mesh"))
    kwargs = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in spec.items()}
    return cls(**kwargs)


#: attributes of the object's geoms: no implicit collisions (only the explicit finger pairs)
_OBJECT_GEOM_ATTRS = 'contype="0" conaffinity="0" rgba="0.6 0.7 0.9 1"'


def _object_geom_xml(shape, dim, settings, contacts=None) -> tuple[str, str, float]:
    """(asset xml, geom xml, characteristic radius [m]) for the object's collision geometry."""
    _check_object_shape(shape, dim)
    pos = _object_pos(shape, dim)
    if settings.object_geom == "mesh":
        return _mesh_xml(shape, dim, settings, contacts, pos)
    if settings.object_geom not in ("primitive", "auto"):
        raise ValueError(
            f"settings: object_geom must be 'auto', 'primitive' or 'mesh', got "
            f"{settings.object_geom!r}"
        )
    prim = _primitive_geom_xml(shape, dim, pos)
    if prim is not None:
        return "", *prim
    return _mesh_xml(shape, dim, settings, contacts, pos)


def _check_object_shape(shape, dim):
    """``ValueError`` unless shape is a convex shape of dimension dim."""
    if shape is None:
        raise ValueError("shape: the simulator needs an object shape")
    if not bool(getattr(shape, "is_convex", True)):
        raise ValueError(
            f"shape: {_shape_kind(shape)} is not convex; MuJoCo / MJX collide convex geometry "
            "only (primitives and convex meshes). Use a convex shape or split it."
        )
    sdim = int(getattr(shape, "dim", dim))
    if sdim != dim:
        raise ValueError(f"shape: a {sdim}-D shape for {dim}-D contacts")


def _object_pos(shape, dim):
    """(3,) position of a shape's nonzero ``center`` in the object body [m]; None otherwise."""
    center = getattr(shape, "center", None)
    if center is not None and np.any(np.asarray(center) != 0):
        pos = np.zeros(3)
        pos[:dim] = np.asarray(center, float)
        return pos
    return None


def _primitive_geom_xml(shape, dim, pos):
    """(geom xml, characteristic radius [m]) of a shape MuJoCo has as a primitive (planar
    ellipse / disc as an ellipsoid, sphere, ellipsoid, sharp box); None for any other."""
    kind = _shape_kind(shape)
    common = _OBJECT_GEOM_ATTRS
    pos_attr = f' pos="{_fmt(pos)}"' if pos is not None else ""
    if dim == 2 and kind in ("Ellipse", "Disc"):
        if kind == "Disc":
            a = b = float(shape.radius)
        else:
            a, b = float(_get(shape, "a")), float(_get(shape, "b"))
        # the ellipsoid's equator is the ellipse; its in-plane normals are the ellipse's
        c = max(a, b)
        size = _fmt([a, b, c])
        return f'<geom name="object" type="ellipsoid" size="{size}"{pos_attr} {common}/>', max(a, b)
    if dim == 3 and kind == "Sphere":
        r = float(_get(shape, "radius"))
        return f'<geom name="object" type="sphere" size="{r:.17g}"{pos_attr} {common}/>', r
    if dim == 3 and kind == "Ellipsoid":
        radii = np.asarray(_get(shape, "radii"), float)
        return (
            f'<geom name="object" type="ellipsoid" size="{_fmt(radii)}"{pos_attr} {common}/>',
            float(radii.max()),
        )
    if dim == 3 and kind == "Box" and float(getattr(shape, "rounding", 0.0)) == 0.0:
        h = np.asarray(_get(shape, "half_extents"), float)
        return (
            f'<geom name="object" type="box" size="{_fmt(h)}"{pos_attr} {common}/>',
            float(np.linalg.norm(h)),
        )
    return None


def _object_geometry(shape, dim, settings, contacts):
    """The object's MJCF parts (``_mesh.ObjectGeometry``): a ``shapes.Mesh`` by its exact
    triangles (:mod:`robustgrasp.sim._mesh`), any other shape by :func:`_object_geom_xml`."""
    from ._mesh import ObjectGeometry, is_mesh, mesh_object_xml

    if is_mesh(shape):
        if dim != 3:
            raise ValueError(f"shape: a (3-D) Mesh for {dim}-D contacts")
        return mesh_object_xml(shape, settings, contacts)
    asset, geom, radius = _object_geom_xml(shape, dim, settings, contacts)
    return ObjectGeometry(asset, [geom], radius, ["object"] * contacts.k)


def _mesh_xml(shape, dim, settings, contacts, pos):
    """A convex mesh of boundary samples (MuJoCo takes the convex hull), with contact facets.

    Around each contact point p_i a small flat facet of half-width ``contact_facet`` (in the
    tangent plane, normal n_i) is added, and samples closer than that to p_i are removed: the
    facet lies in the supporting plane at p_i, so it is a face of the hull, and the collision
    normal there is exactly the design's n_i in C MuJoCo and MJX alike (a polygonal mesh would
    otherwise tilt it by up to pi / n, and MJX's ellipsoid collision is off by ~1 degree and
    ~2 um, enough to lose the preload). The shape is changed by ~facet^2 * curvature / 2 there.
    """
    kind = _shape_kind(shape)
    if not hasattr(shape, "sample_boundary"):
        raise ValueError(f"shape: {kind} has no sample_boundary(n); cannot mesh it")
    pts = np.asarray(shape.sample_boundary(settings.mesh_points), float)
    if pts.ndim != 2 or pts.shape[1] != dim:
        raise ValueError(f"shape: sample_boundary returned shape {pts.shape}, expected (n, {dim})")
    if pos is not None:
        pts = pts + pos[:dim]
    radius = float(np.max(np.linalg.norm(pts, axis=1)))
    eps = settings.contact_facet
    if contacts is not None and eps > 0:
        P = np.asarray(contacts.points, float)
        F = np.asarray(contacts.frames, float)
        near = np.min(np.linalg.norm(pts[:, None, :] - P[None], axis=-1), axis=1) < 1.5 * eps
        pts = pts[~near]
        extra = []
        for p, R in zip(P, F, strict=True):
            if dim == 2:
                extra += [p + eps * R[:, 0], p - eps * R[:, 0]]
            else:
                for phi in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                    extra.append(p + eps * (np.cos(phi) * R[:, 0] + np.sin(phi) * R[:, 1]))
        pts = np.concatenate([pts, np.asarray(extra)])
    if dim == 2:
        # a prism of half-height h (the fingers touch at z = 0, far from its ends) closed by two
        # pyramids: flat caps would be coplanar faces with many vertices, which MJX warns about
        h = radius
        apex = np.mean(pts, axis=0)
        verts = np.concatenate(
            [
                np.c_[pts, np.full(len(pts), -h)],
                np.c_[pts, np.full(len(pts), h)],
                [[apex[0], apex[1], -2 * h], [apex[0], apex[1], 2 * h]],
            ],
            axis=0,
        )
    else:
        verts = pts
    common = _OBJECT_GEOM_ATTRS
    asset = f'<mesh name="object_mesh" vertex="{_fmt(verts)}"/>'
    geom = f'<geom name="object" type="mesh" mesh="object_mesh" {common}/>'
    return asset, geom, radius


# ---------------------------------------------------------------------------------- scene
@dataclasses.dataclass(frozen=True)
class Scene:
    """What the simulator needs of a design: contacts, preload and object shape.

    Attributes:
        contacts: ``rg.Contacts`` (planar or spatial, model "point" or "frictionless").
        preload: (D,) preload f0 in the contact coordinates (Gbar f0 = 0) [N].
        shape: the object's shape (``robustgrasp.shapes`` or :class:`Disc`), in the object frame.

    Examples:
        >>> from robustgrasp import sim
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> W = rg.WrenchSet.box([-0.5, -0.5, -0.005], [0.5, 0.5, 0.005])
        >>> f0 = np.asarray(rg.min_preload(c, W, stiffness_ratio=10.0).forces)   # kappa = 10
        >>> scene = sim.Scene.from_design((c, f0, ell))
        >>> scene.contacts.k, scene.preload.shape
        (3, (6,))
    """

    contacts: object
    preload: np.ndarray
    shape: object

    @classmethod
    def from_design(cls, design) -> Scene:
        """A :class:`Scene` from a Scene, a (contacts, preload, shape) tuple or any object with
        ``.contacts``, ``.preload`` and ``.shape`` (e.g. a synthesis ``GraspDesign``)."""
        if isinstance(design, Scene):
            return design
        if isinstance(design, tuple | list):
            if len(design) != 3:
                raise ValueError("design: a tuple must be (contacts, preload, shape)")
            return cls(design[0], np.asarray(design[1], float), design[2])
        try:
            return cls(design.contacts, np.asarray(design.preload, float), design.shape)
        except AttributeError as e:
            raise ValueError(
                "design: expected a Scene, a (contacts, preload, shape) tuple or an object with "
                ".contacts, .preload and .shape"
            ) from e


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Index bookkeeping of a compiled model (numpy only)."""

    dim: int
    k: int
    D: int
    obj_nq: int  # 3 planar, 7 spatial
    obj_nv: int  # 3 planar, 6 spatial
    axes: np.ndarray  # (D, d) world axis of each finger joint (= contact coordinate direction)
    coord_contact: np.ndarray  # (D,) contact index of each coordinate
    finger_qpos: np.ndarray  # (D,) qpos address of coordinate j's slide
    finger_dof: np.ndarray  # (D,) dof address
    finger_joint: np.ndarray  # (D,) joint id
    finger_body: np.ndarray  # (k,) body ids
    finger_center: np.ndarray  # (k, d) initial finger centres (world = object frame)
    normal_coord: np.ndarray  # (k,) coordinate index of each contact's normal
    tangent_coord: np.ndarray  # (k, n_t)
    finger_mass: float
    finger_inertia: float  # rotational inertia of a finger (its torsion hinge, soft contacts)
    torsion_coord: np.ndarray  # (k, 0 or 1) coordinate index of each soft contact's torsion
    object_mass: float
    object_inertia: float
    scale: float  # characteristic radius [m]


def _object_damping(sigma, m_o, inertia, scale, settings):
    """Object joint damping: ``object_damping`` x critical against the summed finger stiffness.

    Default 0: the fingers' critical dampers already damp the object through the rigid contacts
    (damping ratio ~ sqrt(m_f / (m_f + m_o)) ~ 0.6), while object damping sized on the summed
    stiffness over-damps the grasp's soft modes (a 0.2 s creep was measured).
    """
    k_lin = float(np.sum(sigma))
    z = settings.object_damping
    return 2.0 * z * math.sqrt(k_lin * m_o), 2.0 * z * math.sqrt(k_lin * scale**2 * inertia)


def _masses(contacts, obj, sigma_max: float, settings: SimSettings) -> tuple[float, float]:
    """(finger mass m_f, object mass m_o) [kg].

    m_f = ``finger_mass_factor`` x sigma_max x dt^2 (at least 1 g): every finger mode is resolved
    by the time step. m_o = ``object_mass``, else density x volume for a mesh with
    ``object_density``, else the fingers' total mass k m_f.
    """
    s = settings
    m_f = max(s.finger_mass_factor * sigma_max * s.timestep**2, 1e-3)
    m_o = s.object_mass if s.object_mass is not None else contacts.k * m_f
    if obj.volume is not None and s.object_mass is None and s.object_density is not None:
        m_o = float(s.object_density) * obj.volume
    return m_f, m_o


def _check_scene(scene: Scene, sigma) -> tuple[np.ndarray, np.ndarray]:
    """The preload f0 (D,) [N] and stiffnesses sigma (D,) [N/m] as float arrays, validated:
    a simulated contact model, shapes (D,), sigma positive finite, every normal preload > 0."""
    c = scene.contacts
    if c.model not in ("point", "frictionless", "soft"):
        raise ValueError(
            f"contacts: model {c.model!r} is not simulated (point, soft and frictionless only)"
        )
    D = c.n_coords
    f0 = np.asarray(scene.preload, float)
    sigma = np.asarray(sigma, float)
    if f0.shape != (D,):
        raise ValueError(f"preload: expected shape ({D},), got {f0.shape}")
    if sigma.shape != (D,) or not np.all(sigma > 0) or not np.all(np.isfinite(sigma)):
        raise ValueError(f"sigma: expected ({D},) positive finite stiffnesses, got {sigma}")
    if np.any(f0[np.asarray(c.normal_index)] <= 0):
        raise ValueError("preload: every normal preload must be > 0 (a finger must touch)")
    return f0, sigma


def _object_inertial_xml(obj, m_o: float) -> tuple[str, float]:
    """(the object's ``<inertial>`` element, its scalar inertia [kg m^2]).

    A primitive or sampled mesh: centre of mass at the origin, inertia m_o radius^2 / 2 about
    every axis. A ``shapes.Mesh``: its centre of mass and full inertia tensor scaled to m_o
    (the scalar is the tensor's mean diagonal, used for the object's damping).
    """
    if obj.com is None:
        inertia = m_o * obj.radius**2 / 2.0
        return (f'<inertial pos="0 0 0" mass="{m_o:.17g}" '
                f'diaginertia="{_fmt([inertia, inertia, inertia])}"/>'), inertia
    I = m_o * obj.inertia_per_mass
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return (f'<inertial pos="{_fmt(obj.com)}" mass="{m_o:.17g}" '
            f'fullinertia="{_fmt(full)}"/>'), float(np.trace(I)) / 3.0


def _coordinate_axes(contacts) -> tuple[np.ndarray, np.ndarray]:
    """(axes (D, 3), coord_contact (D,)): each contact coordinate's direction in the world
    (= the object's initial frame), padded to 3-D, and the contact it belongs to.

    A tangent / normal coordinate's axis is its column of ``contacts.frames`` (a slide joint);
    a torsion coordinate's axis is the normal (its joint is a hinge about n).
    """
    c = contacts
    dim, k, ncpc = c.dim, c.k, len(c.coords)
    frames = np.asarray(c.frames, float)
    axes = np.zeros((c.n_coords, 3))
    for i in range(k):
        for j, name in enumerate(c.coords):
            col = {"t": 0, "t1": 0, "t2": 1, "n": dim - 1, "tau": dim - 1}[name]
            axes[i * ncpc + j, :dim] = frames[i][:, col]
    return axes, np.repeat(np.arange(k), ncpc)


def _finger_centers(contacts, f0, m_f: float, m_o: float, settings: SimSettings) -> np.ndarray:
    """(k, d) initial finger-sphere centres [m]: at the steady penetration of the preload.

    MuJoCo's soft-constraint steady state penetrates r = (1 - d) / (d k_imp) a0, with
    a0 = f0_n / m_eff (1 / m_eff = 1 / m_f + 1 / m_o) and k_imp = 1 / (d^2 tc^2 zeta^2)
    from ``solimp`` d and ``solref`` (tc, zeta); the centre sits radius - r inside the normal.
    """
    s = settings
    d_ratio = (1 - s.solimp[0]) / s.solimp[0]
    k_imp = 1.0 / (s.solimp[0] ** 2 * s.solref[0] ** 2 * s.solref[1] ** 2)
    pen = d_ratio * f0[np.asarray(contacts.normal_index)] * (1 / m_f + 1 / m_o) / k_imp
    points = np.asarray(contacts.points, float)
    normals = np.asarray(contacts.normals, float)
    return points - (s.finger_radius - pen)[:, None] * normals


def _option_xml(settings: SimSettings, native_ccd: bool) -> str:
    """The ``<option>`` element (time step, no gravity, elliptic cones, solver, collision)."""
    s = settings
    return (
        f'  <option timestep="{s.timestep:.17g}" gravity="0 0 0" cone="elliptic" '
        f'impratio="{s.impratio:.17g}" noslip_iterations="{s.noslip_iterations}" solver="Newton" '
        f'iterations="{s.iterations}" tolerance="{s.tolerance:.17g}" '
        f'integrator="{s.integrator}" ccd_tolerance="{s.ccd_tolerance:.17g}" '
        f'ccd_iterations="{s.ccd_iterations}">'
        f'<flag nativeccd="{"enable" if native_ccd else "disable"}"/></option>'
    )


def _object_body_xml(dim: int, inertial: str, geoms, c_lin: float, c_rot: float) -> list[str]:
    """The object's ``<body>`` lines: inertial, joints (planar slides x, y and hinge z, or a
    free joint) with dampings c_lin [N s/m] and c_rot [N m s/rad], collision geoms."""
    lines = ['    <body name="object" pos="0 0 0">', "      " + inertial]
    if dim == 2:
        lines += [
            f'      <joint name="obj_x" type="slide" axis="1 0 0" damping="{c_lin:.17g}"/>',
            f'      <joint name="obj_y" type="slide" axis="0 1 0" damping="{c_lin:.17g}"/>',
            f'      <joint name="obj_th" type="hinge" axis="0 0 1" damping="{c_rot:.17g}"/>',
        ]
    else:
        lines += [f'      <joint name="obj" type="free" damping="{c_lin:.17g}"/>']
    return lines + ["      " + g for g in geoms] + ["    </body>"]


def _finger_bodies_xml(contacts, f0, sigma, axes, centers, m_f: float, i_f: float,
                       settings: SimSettings) -> list[str]:
    """One ``<body>`` per finger: a sphere of mass m_f [kg] (rotational inertia i_f) on one
    joint per contact coordinate along ``axes`` (D, 3) (slides; a hinge for torsion), each with
    stiffness sigma_j, spring reference f0_j / sigma_j and critical damping 2 sqrt(sigma_j m)."""
    c = contacts
    ncpc = len(c.coords)
    pos3 = np.zeros((c.k, 3))
    pos3[:, : c.dim] = centers
    lines = []
    for i in range(c.k):
        lines.append(f'    <body name="finger{i}" pos="{_fmt(pos3[i])}">')
        lines.append(
            f'      <inertial pos="0 0 0" mass="{m_f:.17g}" '
            f'diaginertia="{_fmt([i_f] * 3)}"/>'
        )
        for j in range(ncpc):
            q = i * ncpc + j
            torsion = c.coords[j] == "tau"
            damp = 2.0 * math.sqrt(sigma[q] * (i_f if torsion else m_f))
            kind = "hinge" if torsion else "slide"
            lines.append(
                f'      <joint name="f{i}_{c.coords[j]}" type="{kind}" axis="{_fmt(axes[q])}" '
                f'stiffness="{sigma[q]:.17g}" springref="{f0[q] / sigma[q]:.17g}" '
                f'damping="{damp:.17g}"/>'
            )
        lines.append(
            f'      <geom name="finger{i}" type="sphere" size="{settings.finger_radius:.17g}" '
            'contype="0" conaffinity="0" rgba="0.9 0.4 0.3 1"/>'
        )
        lines.append("    </body>")
    return lines


def _contact_xml(contacts, pair_geoms, settings: SimSettings) -> list[str]:
    """The ``<contact>`` block: one explicit finger-object ``<pair>`` per contact (condim 1
    frictionless, 3 point, 4 soft with friction (mu, mu, gamma) x ``soft_friction_scale``)."""
    c, s = contacts, settings
    soft = c.model == "soft"
    mu = np.asarray(c.mu, float)
    gamma = np.asarray(c.torsion, float)
    condim = {"frictionless": 1, "point": 3, "soft": 4}[c.model]
    fr = s.soft_friction_scale if soft else 1.0
    lines = ["  <contact>"]
    for i in range(c.k):
        friction = [fr * mu[i], fr * mu[i], fr * gamma[i] if soft else 0.0, 0.0, 0.0]
        lines.append(
            f'    <pair geom1="finger{i}" geom2="{pair_geoms[i]}" condim="{condim}" '
            f'friction="{_fmt(friction)}" solref="{_fmt(s.solref)}" '
            f'solimp="{_fmt(s.solimp)}" margin="0"/>'
        )
    return lines + ["  </contact>"]


def _actuator_xml(dim: int) -> list[str]:
    """The ``<actuator>`` block: one unit-gear motor per object degree of freedom, so that
    ``ctrl`` is the wrench (f_x, f_y, tau) or (f, tau) about the object origin."""
    lines = ["  <actuator>"]
    if dim == 2:
        lines += [f'    <motor joint="{name}" gear="1"/>' for name in ("obj_x", "obj_y", "obj_th")]
    else:
        lines += [f'    <motor joint="obj" gear="{_fmt(g)}"/>' for g in np.eye(6)]
    return lines + ["  </actuator>"]


def build_mjcf(scene: Scene, sigma, sigma_max=None, settings: SimSettings = SimSettings()):
    """The MJCF string of the grasp (stiffnesses sigma (D,) [N/m] set on the finger joints).

    Args:
        scene: contacts, preload f0 (D,) and shape.
        sigma: (D,) stiffness per contact coordinate, G-bar's column order [N/m].
        sigma_max: the largest stiffness this model will be run with (fixes the finger mass, so
            that models with other stiffnesses share one mass matrix); default max(sigma).
        settings: :class:`SimSettings`.

    Returns:
        ``(xml, layout)``.

    Examples:
        >>> from robustgrasp import sim
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> W = rg.WrenchSet.box([-0.5, -0.5, -0.005], [0.5, 0.5, 0.005])
        >>> f0 = np.asarray(rg.min_preload(c, W, stiffness_ratio=10.0).forces)   # kappa = 10
        >>> xml, layout = sim.build_mjcf(sim.Scene.from_design((c, f0, ell)), np.full(6, 1e5))
        >>> xml.startswith("<mujoco"), layout["k"]
        (True, 3)
    """
    c, s = scene.contacts, settings
    dim = c.dim
    f0, sigma = _check_scene(scene, sigma)
    sigma_max = float(sigma.max() if sigma_max is None else sigma_max)
    obj = _object_geometry(scene.shape, dim, s, c)
    m_f, m_o = _masses(c, obj, sigma_max, s)
    inertial, inertia = _object_inertial_xml(obj, m_o)
    axes, coord_contact = _coordinate_axes(c)
    centers = _finger_centers(c, f0, m_f, m_o, s)
    c_lin, c_rot = _object_damping(sigma, m_o, inertia, obj.radius, s)
    # a soft finger also spins about n (a hinge): its rotational inertia [kg m^2] resolves the
    # torsional spring's mode as the mass resolves the slides' (sigma_max dt^2, in SI numbers)
    i_f = m_f if c.model == "soft" else m_f * 1e-4
    # MuJoCo's native convex collision jitters sphere-mesh contacts by ~1e-7 m (a 1 % force
    # error at these stiffnesses: measured slips of 3e-7 m on a still grasp); libccd at
    # ccd_tolerance is exact to ~1e-12 m there, but misses the ~1e-7 m penetrations of
    # sphere-ellipsoid pairs, which the native code resolves at the same tolerance.
    native = (not obj.asset) if s.native_ccd is None else bool(s.native_ccd)
    lines = [
        '<mujoco model="robustgrasp">',
        '  <compiler angle="radian" autolimits="true"/>',
        _option_xml(s, native),
        "  <asset>" + obj.asset + "</asset>" if obj.asset else "",
        "  <worldbody>",
        *_object_body_xml(dim, inertial, obj.geoms, c_lin, c_rot),
        *_finger_bodies_xml(c, f0, sigma, axes, centers, m_f, i_f, s),
        "  </worldbody>",
        *_contact_xml(c, obj.pair_geoms, s),
        *_actuator_xml(dim),
        "</mujoco>",
    ]
    xml = "\n".join(line for line in lines if line)
    layout = dict(
        dim=dim,
        k=c.k,
        D=c.n_coords,
        obj_nq=3 if dim == 2 else 7,
        obj_nv=3 if dim == 2 else 6,
        axes=axes[:, :dim],
        coord_contact=coord_contact,
        normal_coord=np.asarray(c.normal_index),
        tangent_coord=np.asarray(c.tangent_index).reshape(c.k, -1),
        finger_center=centers,
        finger_mass=m_f,
        finger_inertia=i_f,
        object_mass=m_o,
        object_inertia=inertia,
        scale=obj.radius,
        pair_geoms=list(obj.pair_geoms),
    )
    return xml, layout


def _place_fingers(model, contacts, centers, finger_body, object_geoms, settings: SimSettings):
    """(k, d) finger centres [m] moved along their normals until each sphere penetrates its
    object geom by the steady depth build_mjcf placed it at (``mj_geomDistance``, Newton on the
    signed distance: linear for flat / round faces); writes them to ``model.body_pos``.
    ``ValueError`` if a finger does not reach the object within half its radius."""
    import mujoco

    dim, k = contacts.dim, contacts.k
    normals = np.asarray(contacts.normals, float)
    centers = np.array(centers, float)
    points = np.asarray(contacts.points, float)
    r = settings.finger_radius
    target_pen = r - np.linalg.norm(points - centers, axis=1)  # the steady depth from build_mjcf
    data = mujoco.MjData(model)
    fromto = np.zeros(6)
    for _ in range(3):  # Newton on the signed distance along n (linear for flat / round faces)
        mujoco.mj_forward(model, data)
        moved = False
        for i in range(k):
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"finger{i}")
            dist = mujoco.mj_geomDistance(model, data, g, object_geoms[i], 0.5 * r, fromto)
            if dist >= 0.5 * r:
                raise ValueError(
                    f"contacts: finger {i} at point {points[i]} does not reach the object within "
                    f"{0.5 * r:.3g} m: the contact point is not on the shape's boundary"
                )
            err = dist + target_pen[i]  # want dist = -pen
            if abs(err) > 1e-12:
                moved = True
                centers[i] += err * normals[i]
                p3 = np.zeros(3)
                p3[:dim] = centers[i]
                model.body_pos[finger_body[i]] = p3
        if not moved:
            break
    return centers


def build_model(scene: Scene, sigma, sigma_max=None, settings: SimSettings = SimSettings()):
    """Compile the grasp model and place the fingers at the steady penetration.

    The fingers are moved along their normals (with ``mj_geomDistance``) until each sphere
    penetrates the object by the steady-state depth; a finger that cannot reach the object within
    half its radius means the contact point is not on the shape's boundary: ``ValueError``.

    Returns:
        ``(model, layout)``: an ``mujoco.MjModel`` and a layout record (``k``, ``D``, the
        fingers' joint and body indices, masses).

    Examples:
        >>> from robustgrasp import sim
        >>> ell = shapes.Ellipse(0.05, 0.025)
        >>> c = ell.contacts(jnp.array([0.1, 0.45, 0.75]), mu=0.8)
        >>> W = rg.WrenchSet.box([-0.5, -0.5, -0.005], [0.5, 0.5, 0.005])
        >>> f0 = np.asarray(rg.min_preload(c, W, stiffness_ratio=10.0).forces)   # kappa = 10
        >>> model, layout = sim.build_model(sim.Scene.from_design((c, f0, ell)), np.full(6, 1e5))
        >>> type(model).__name__, layout.k, layout.D
        ('MjModel', 3, 6)
    """
    import mujoco

    xml, lay = build_mjcf(scene, sigma, sigma_max, settings)
    model = mujoco.MjModel.from_xml_string(xml)
    c = scene.contacts
    dim, k = lay["dim"], lay["k"]
    ncpc = len(c.coords)
    jid = np.array(
        [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"f{i}_{c.coords[j]}")
            for i in range(k)
            for j in range(ncpc)
        ]
    )
    bid = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"finger{i}") for i in range(k)]
    )
    gobj = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
            for name in lay["pair_geoms"]]
    centers = _place_fingers(model, c, lay["finger_center"], bid, gobj, settings)
    layout = _Layout(
        dim=dim,
        k=k,
        D=lay["D"],
        obj_nq=lay["obj_nq"],
        obj_nv=lay["obj_nv"],
        axes=lay["axes"],
        coord_contact=lay["coord_contact"],
        finger_qpos=np.asarray(model.jnt_qposadr[jid]),
        finger_dof=np.asarray(model.jnt_dofadr[jid]),
        finger_joint=jid,
        finger_body=bid,
        finger_center=centers,
        normal_coord=np.asarray(lay["normal_coord"]),
        tangent_coord=np.asarray(lay["tangent_coord"]),
        torsion_coord=np.asarray(c.torsion_index).reshape(k, -1),
        finger_mass=lay["finger_mass"],
        finger_inertia=lay["finger_inertia"],
        object_mass=lay["object_mass"],
        object_inertia=lay["object_inertia"],
        scale=lay["scale"],
    )
    return model, layout


def set_stiffness(model, layout: _Layout, preload, sigma, settings: SimSettings = SimSettings()):
    """Write stiffnesses sigma (D,) (and the matching spring references and dampings) in place."""
    sigma = np.asarray(sigma, float)
    f0 = np.asarray(preload, float)
    model.jnt_stiffness[layout.finger_joint] = sigma
    model.qpos_spring[layout.finger_qpos] = f0 / sigma
    inert = np.full(len(sigma), layout.finger_mass)
    inert[np.ravel(layout.torsion_coord)] = layout.finger_inertia
    model.dof_damping[layout.finger_dof] = 2.0 * np.sqrt(sigma * inert)
    c_lin, c_rot = _object_damping(
        sigma, layout.object_mass, layout.object_inertia, layout.scale, settings
    )
    if layout.dim == 2:
        model.dof_damping[:3] = [c_lin, c_lin, c_rot]
    else:
        model.dof_damping[:6] = [c_lin] * 3 + [c_rot] * 3
