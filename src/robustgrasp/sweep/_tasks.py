"""What a sweep computes per cell: :class:`Synthesize` (one certified design) or :class:`Preload`
(the exact minimal preload of fixed grasps, the batched LP).

A task turns one *chunk* (a block of cells) into block-shaped numpy arrays, one per result
variable. It runs in whatever process the executor chose, so it is a picklable object holding
only its options (and, for :class:`Preload`, the grasps). A cell that raises is recorded, with
status ``"error"`` and the exception in ``error``; it does not stop the sweep.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import traceback
from typing import Any

import numpy as np

from . import _engine
from ._space import CHEAP_AXES, Space, canonical

__all__ = ["Task", "Synthesize", "Preload", "Var", "Chunk", "execute"]


@dataclasses.dataclass(frozen=True)
class Var:
    """A result variable: extra dims after the grid's ((name, size), ...) and a kind."""

    extra: tuple
    kind: str  # "f8", "i8", "bool", "str"
    units: str = ""
    doc: str = ""

    @property
    def fill(self):
        return {"f8": np.nan, "i8": -1, "bool": False, "str": ""}[self.kind]


@dataclasses.dataclass
class Chunk:
    """One task's work: the cells of a block (C order over the space's axes) and its data."""

    key: str
    block: tuple  # (start, stop) per grid dim
    cells: list  # parameter dicts, C order over the block's axis extents
    axes_shape: tuple  # extents of the block over the space's axes
    data: Any = None  # task data for the block (Preload: the grasps of the block)
    cell_keys: list | None = None  # the cells' keys (driver side)


def _error_text(e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)
    where = f" (at {tb[-1].name}, {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" \
        if tb else ""
    return f"{type(e).__name__}: {e}{where}"[:2000]


class Task:
    """Base of a sweep task. Subclasses define the variables and :meth:`compute`.

    A task is a picklable object holding only its options (and data): the executors send it
    to worker processes with each chunk. The two tasks of the library are :class:`Synthesize`
    and :class:`Preload`.

    Examples:
        >>> [issubclass(t, rg.sweep.Task) for t in (rg.sweep.Synthesize, rg.sweep.Preload)]
        [True, True]
        >>> rg.sweep.Synthesize().kind, rg.sweep.Synthesize.defaults["objective"]
        ('synthesize', 'max')
    """

    kind = "task"
    default_chunk = 8

    def options(self) -> dict:
        """The task's options (JSON-able): part of every cell's key."""
        return {}

    def data_dims(self) -> dict:
        """Grid dims that come from the task's data, before the space's axes (name -> size)."""
        return {}

    def data_digest(self) -> str | None:
        return None

    def check(self, space: Space) -> None:
        """Raise ValueError if the space does not fit the task."""

    def variables(self, space: Space) -> dict:
        raise NotImplementedError

    def priority(self, space: Space) -> tuple:
        """Dims the chunk's budget is spent on first (cells that share compiled kernels)."""
        return tuple(d for d in reversed(space.dims) if d in CHEAP_AXES)

    defaults: dict = {}

    def cell(self, space: Space, index) -> dict:
        """The full parameters of one cell: the task's defaults, then the space's values."""
        return {**self.defaults, **space.cell(index)}

    def block_data(self, block, space: Space, layout=None):
        """The data a worker needs for ``block`` (sent with the chunk)."""
        return None

    def static_variables(self) -> dict:
        """Variables over the data dims only (written once), name -> (dims, array)."""
        return {}

    def attrs(self, space: Space) -> dict:
        return {}

    def compute(self, chunk: Chunk) -> dict:
        """Block-shaped arrays of every variable for the chunk."""
        raise NotImplementedError

    def context(self) -> dict:
        return {"task": self.kind, "options": canonical(self.options()),
                "data": self.data_digest()}


def execute(setup, task: Task, chunk: Chunk) -> dict:
    """The function every executor runs: configure the process once, then compute the chunk."""
    _engine.setup_process(setup)
    return task.compute(chunk)


# ----------------------------------------------------------------------------- synthesis
_SYNTH_OPTIONS = ("search", "model", "min_spacing", "include_unloaded", "facets", "cone",
                  "frames")
#: shorthands folded into ``search`` (a config's ``n_iters = 4``): strategy field by name
_SEARCH_SHORTHANDS = {"n_samples": ("cem", "n_samples"), "n_iters": ("cem", "n_iters"),
                      "elite_fraction": ("cem", "elite_fraction"), "steps": ("adam", "steps"),
                      "lr": ("adam", "lr"), "n_starts": ("adam", "n_starts")}


def _fold_search(options: dict) -> dict:
    """``options`` with ``search`` as its JSON dict, the shorthands folded into it."""
    from .._search import search_from_dict, search_to_dict

    opts = dict(options)
    d = search_to_dict(search_from_dict(opts.pop("search", "hybrid")))
    for name, (part, field) in _SEARCH_SHORTHANDS.items():
        if name in opts:
            v = opts.pop(name)
            if d["name"] == "hybrid":
                d[part][field] = v
            elif (part == "cem") == (d["name"] == "cem"):
                d[field] = v
            else:
                raise ValueError(f"{name}: not a field of the {d['name']!r} search")
    return dict(opts, search=search_to_dict(search_from_dict(d)))


class Synthesize(Task):
    """One :func:`robustgrasp.synthesize` per cell, certified in float64: each cell is a
    :class:`robustgrasp.GraspProblem` (shape, n_contacts, wrenches x load_scale, mu,
    stiffness_ratio, objective from the cell; the options below from the task).

    Args:
        **options: ``search`` (a strategy such as ``robustgrasp.Hybrid(...)``, a name, or its
            JSON dict ``{"name": "hybrid", "cem": {...}, "adam": {...}}``), and the problem
            fields ``model``, ``include_unloaded``, ``facets``, ``cone``, ``frames`` (the same
            for every cell; the defaults of :class:`robustgrasp.GraspProblem` for those not
            given).  ``n_samples``, ``n_iters``, ``elite_fraction`` (CEM) and ``steps``, ``lr``,
            ``n_starts`` (Adam) are shorthands for those fields of ``search``.
        min_spacing: least distance between contacts [m] (``robustgrasp.Constraints``).

    The result's variables (dims: the space's axes, then the extra dims named here) are
    ``required_preload`` [N] (inf: infeasible), ``margin``, ``certified``, ``status``
    (``certified`` / ``uncertified`` / ``infeasible`` / ``error``; ``""``: not done),
    ``message``, ``error``, ``evaluations``, ``time`` [s], ``params`` (contact, param),
    ``points`` and ``normals`` (contact, xyz) [m], ``preload`` (coord) [N], padded with NaN
    beyond a cell's k when ``n_contacts`` is swept.

    Examples:
        >>> task = rg.sweep.Synthesize(search=rg.CEM(n_samples=64, n_iters=2), facets=8)
        >>> task.options()["search"]["name"], task.options()["facets"]     # stored as JSON
        ('cem', 8)
        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(shape=shapes.Ellipse(0.05, 0.025), wrenches=W, mu=[0.5, 1.0])
        >>> cell = task.cell(space, [1])                   # the second cell: mu = 1.0
        >>> cell["mu"], cell["n_contacts"], cell["shape"]["type"]
        (1.0, 3, 'Ellipse')
        >>> rg.sweep.Synthesize(steps=10).options()["search"]["adam"]["steps"]  # a shorthand
        10
    """

    kind = "synthesize"
    default_chunk = 4
    defaults = {"mu": 0.5, "load_scale": 1.0, "stiffness_ratio": math.inf, "n_contacts": 3,
                "seed": 0, "objective": "max"}  # those of robustgrasp.synthesize

    def __init__(self, **options):
        bad = [k for k in options if k not in _SYNTH_OPTIONS + tuple(_SEARCH_SHORTHANDS)]
        if bad:
            raise ValueError(f"{bad[0]}: not an option of the synthesize task; expected one of "
                             f"{sorted(_SYNTH_OPTIONS)}")
        if options.get("model", "point") not in ("point", "frictionless"):
            raise ValueError(f"model: expected 'point' or 'frictionless', got "
                             f"{options['model']!r}")
        self._options = canonical(_fold_search(options))  # validated, stored as JSON

    def options(self):
        return dict(self._options)

    def check(self, space):
        if "shape" not in space.fixed and "shape" not in space.axes:
            raise ValueError("shape: the synthesize task needs a shape in the space")
        if "wrenches" not in space.fixed and "wrenches" not in space.axes:
            raise ValueError("wrenches: the space needs a wrench set W")
        first = self.cell(space, [0] * len(space.dims))
        _engine.make_shape(first["shape"])  # a wrong type or field fails here, not per cell

    def _k_max(self, space):
        return int(max(space.axes.get("n_contacts", [space.fixed.get(
            "n_contacts", self.defaults["n_contacts"])])))

    def variables(self, space):
        k, dim = self._k_max(space), space.dim
        cpc = _engine.coords_per_contact(dim, self._options.get("model", "point"))
        p = 1 if dim == 2 else 2
        C, X = ("contact", k), ("xyz", dim)
        return {
            "required_preload": Var((), "f8", "N", "max (or sum) of the normal preloads"),
            "margin": Var((), "f8", "", "robust margin (>= 0: robust)"),
            "certified": Var((), "bool", "", "the float64 certificate holds"),
            "status": Var((), "str"),
            "message": Var((), "str"),
            "error": Var((), "str", "", "the exception of a cell that raised"),
            "evaluations": Var((), "i8", "", "LP evaluations"),
            "time": Var((), "f8", "s", "wall time of the synthesis"),
            "params": Var((C, ("param", p)), "f8", "", "contact parameters"),
            "points": Var((C, X), "f8", "m", "contact points (object frame)"),
            "normals": Var((C, X), "f8", "", "inward unit normals"),
            "preload": Var((("coord", k * cpc),), "f8", "N", "the preload f0"),
        }

    def compute(self, chunk):
        rows = []
        dim = _engine.shape_dim(chunk.cells[0]["shape"]["type"])
        k_max = chunk.data["k_max"]
        cpc = _engine.coords_per_contact(dim, self._options.get("model", "point"))
        for cell in chunk.cells:
            try:
                row = _engine.synthesize_row(cell, self._options, k_max, dim)
            except Exception as e:  # recorded; the sweep goes on
                row = _engine.empty_synthesis_row(k_max, dim, cpc)
                row.update(status="error", error=_error_text(e), message="the cell raised")
            rows.append(row)
        return _stack(rows, chunk.axes_shape)

    def block_data(self, block, space, layout=None):
        return {"k_max": self._k_max(space)}


def _stack(rows, shape):
    out = {}
    for name in rows[0]:
        vals = [r[name] for r in rows]
        a = np.array(vals, dtype=object if isinstance(vals[0], str) else None)
        if a.dtype == object:
            a = a.astype(str)
        out[name] = a.reshape(tuple(shape) + a.shape[1:])
    return out


# ----------------------------------------------------------------------------- fixed grasps
_PRELOAD_OPTIONS = ("include_unloaded", "cone", "facets", "method")


class Preload(Task):
    """The exact minimal robust preload of B fixed grasps in every cell
    (:func:`robustgrasp.min_preload_batch`, batch axis last; ~2e5 planar grasps/s).

    Args:
        contacts: the grasps, a batch of :class:`robustgrasp.Contacts` (points (B, k, d)), as
            ``jax.vmap`` of a constructor returns. With no ``mu`` axis in the space each grasp
            keeps its own friction; a swept or fixed ``mu`` applies to every contact.
        include_unloaded, cone, facets, method: as :func:`robustgrasp.min_preload_batch`.

    Variables (dims ``grasp`` then the space's axes): ``required_preload`` [N] (inf where no
    preload resists W), ``feasible``, ``status`` (``optimal``, ``infeasible``,
    ``not_converged``, ``rank_deficient``; ``error`` for a cell that raised), ``error``,
    ``preload`` (coord) [N]; and, over ``grasp`` only, the grasps' ``grasp_points``,
    ``grasp_normals`` [m] and ``grasp_mu``.

    Examples:
        >>> tri = np.array([[1.0, 0.0], [-0.5, 0.75 ** 0.5], [-0.5, -(0.75 ** 0.5)]])
        >>> batch = jax.vmap(lambda p: rg.Contacts.planar(p, -p / 0.05, mu=0.5))(
        ...     np.stack([0.05 * tri, 0.04 * tri]))            # two fixed grasps
        >>> task = rg.sweep.Preload(batch, cone="exact")
        >>> task.kind, task.options(), task.data_dims()
        ('preload', {'cone': 'exact'}, {'grasp': 2})
        >>> space = rg.sweep.Space(wrenches=rg.WrenchSet.box([-1.0, -1.0, -0.01],
        ...                                                  [1.0, 1.0, 0.01]), mu=[0.5, 1.0])
        >>> sorted(task.variables(space))
        ['error', 'feasible', 'preload', 'required_preload', 'status']
    """

    kind = "preload"
    default_chunk = 1 << 14
    defaults = {"load_scale": 1.0, "stiffness_ratio": math.inf, "objective": "max"}  # min_preload

    def __init__(self, contacts, **options):
        bad = [k for k in options if k not in _PRELOAD_OPTIONS]
        if bad:
            raise ValueError(f"{bad[0]}: not an option of the preload task; expected one of "
                             f"{sorted(_PRELOAD_OPTIONS)}")
        self.contacts = _engine.contacts_numpy(contacts)
        if self.contacts.model not in ("point", "frictionless"):
            raise ValueError(f"contacts: model {self.contacts.model!r} is not supported by the "
                             "batched LP")
        self._options = canonical(options)
        tree, leaves = _engine.contacts_digest_parts(self.contacts)
        h = hashlib.sha256(tree.encode())
        for x in leaves:
            h.update(str((x.dtype.str, x.shape)).encode())
            h.update(x.tobytes())
        self._digest = h.hexdigest()[:32]

    def options(self):
        return dict(self._options)

    def data_dims(self):
        return {"grasp": int(self.contacts.points.shape[0])}

    def data_digest(self):
        return self._digest

    def check(self, space):
        for name in ("shape", "n_contacts", "seed"):
            if name in space.axes or name in space.fixed or (name == "shape" and any(
                    space.labels.get(a, "").startswith("shape.") for a in space.axes)):
                raise ValueError(f"{name}: the preload task solves fixed grasps; a space for it "
                                 f"has no {name}")
        if "wrenches" not in space.fixed and "wrenches" not in space.axes:
            raise ValueError("wrenches: the space needs a wrench set W")
        if space.dim is not None and space.dim != self.contacts.points.shape[-1]:
            raise ValueError(f"wrenches: W is {'planar' if space.dim == 2 else 'spatial'} but "
                             f"the grasps are {self.contacts.points.shape[-1]}-D")

    def priority(self, space):
        return ("grasp",) + super().priority(space)

    def variables(self, space):
        D = int(self.contacts.n_coords)
        return {
            "required_preload": Var((), "f8", "N", "max (or sum) of the normal preloads"),
            "feasible": Var((), "bool"),
            "status": Var((), "str"),
            "error": Var((), "str", "", "the exception of a cell that raised"),
            "preload": Var((("coord", D),), "f8", "N", "the minimal preload f0"),
        }

    def static_variables(self):
        c = self.contacts
        return {"grasp_points": (("grasp", "contact", "xyz"), np.asarray(c.points)),
                "grasp_normals": (("grasp", "contact", "xyz"), np.asarray(c.normals)),
                "grasp_mu": (("grasp", "contact"), np.asarray(c.mu))}

    def attrs(self, space):
        return {"contact_model": str(self.contacts.model),
                "coords_per_contact": list(self.contacts.coords)}

    def block_data(self, block, space, layout=None):
        g0, g1 = block[0]
        c = _engine.contacts_slice(self.contacts, g0, g1)
        full = layout.extents[0] if layout is not None else g1 - g0
        if g1 - g0 < full:  # pad the last block (repeat a grasp): one compile for every block
            pad = np.concatenate([np.arange(g1 - g0), np.full(full - (g1 - g0), g1 - g0 - 1)])
            c = _engine.contacts_take(c, pad)
        return {"contacts": c, "n": g1 - g0}

    def __getstate__(self):  # workers receive their block's grasps in the chunk, not all of them
        d = dict(self.__dict__)
        d["contacts"] = None
        return d

    def compute(self, chunk):
        c, b = chunk.data["contacts"], chunk.data["n"]
        D = int(c.n_coords)
        out = []
        for cell in chunk.cells:
            try:
                r = {k: v[:b] for k, v in _engine.preload_rows(c, cell, self._options).items()}
                r["error"] = np.full(b, "", dtype=object)
            except Exception as e:
                r = dict(required_preload=np.full(b, np.nan), feasible=np.zeros(b, bool),
                         status=np.full(b, "error", dtype=object), preload=np.full((b, D), np.nan),
                         error=np.full(b, _error_text(e), dtype=object))
            out.append(r)
        res = {}
        for name in out[0]:
            a = np.stack([np.asarray(r[name]) for r in out], axis=1)  # (b, n_cells, ...)
            if a.dtype == object:
                a = a.astype(str)
            res[name] = a.reshape((b,) + tuple(chunk.axes_shape) + a.shape[2:])
        return res


def resolve_task(task) -> Task:
    if isinstance(task, Task):
        return task
    if task == "synthesize":
        return Synthesize()
    if task == "preload":
        raise ValueError("task: 'preload' needs the grasps: pass "
                         "robustgrasp.sweep.Preload(contacts)")
    raise ValueError(f"task: expected 'synthesize', robustgrasp.sweep.Synthesize(...) or "
                     f"robustgrasp.sweep.Preload(contacts), got {task!r}")
