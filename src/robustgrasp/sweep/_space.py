"""The parameter space of a sweep, canonical cell values, deterministic keys and the chunk layout.

A :class:`Space` is an ordered set of named axes (each a list of values) and fixed parameters.
Every value is held in a *canonical* JSON form (Python floats, ints, strings, lists, dicts with
string keys): that form is what the task receives in a worker, what a cell's key hashes and what
the store records, so a key computed in another process, on another machine or under another
``PYTHONHASHSEED`` is the same (SHA-256 of sorted-key JSON; Python's float repr is the shortest
round-trip form, hence deterministic).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["Space", "canonical", "digest", "task_key"]

FORMAT = "robustgrasp.sweep/1"

# Problem parameters a space may sweep or fix, with their defaults.
PARAMETERS = {
    "shape": None,
    "wrenches": None,
    "mu": 0.5,
    "load_scale": 1.0,
    "stiffness_ratio": math.inf,
    "n_contacts": 3,
    "seed": 0,
    "objective": "max",
}
# Axes that leave the engine's compiled kernels valid: chunks span these first so that one task
# compiles once. (A new planar shape size, k or objective compiles new kernels; a stiffness ratio
# compiles the finite-kappa kernels once, at its first finite value, and every other finite value
# reuses them: its value is data. W of another vertex count compiles again.)
CHEAP_AXES = ("seed", "mu", "load_scale", "wrenches", "stiffness_ratio")
# Vector-valued shape fields: fixed unless given as a list of vectors.
_VECTOR_FIELDS = {"vertices", "radii", "half_extents", "coefficients", "knots", "coefs",
                  "exponents"}
_DERIVED_FIELDS = {"perimeter", "arc_length_error", "is_convex"}


def canonical(x) -> Any:
    """A JSON-able canonical form of x: numpy scalars and arrays to Python floats / ints / lists,
    -0.0 to 0.0, tuples to lists, mapping keys to strings."""
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return 0.0 if v == 0.0 else v
    if isinstance(x, str):
        return x
    if x is None:
        return None
    if isinstance(x, Mapping):
        return {str(k): canonical(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return canonical(x.tolist())
    if isinstance(x, (list, tuple)):
        return [canonical(v) for v in x]
    if hasattr(x, "__array__"):  # jax arrays
        return canonical(np.asarray(x).tolist())
    raise ValueError(f"cannot use a {type(x).__name__} as a sweep parameter value: {x!r}")


def _json(x) -> str:
    return json.dumps(canonical(x), sort_keys=True, separators=(",", ":"), allow_nan=True)


def digest(x) -> str:
    """SHA-256 (hex, 32 characters) of x's canonical JSON."""
    return hashlib.sha256(_json(x).encode()).hexdigest()[:32]


def task_key(cell: Mapping, context: Mapping | None = None) -> str:
    """The deterministic key of one cell: a hash of its parameters (seed included) and of the
    sweep's context (task kind and options, the fixed data such as the grasps' digest).

    Equal parameters give equal keys in any process (numpy or Python numbers alike); any change
    of a value changes the key.

    Examples:
        >>> a = rg.sweep.task_key({"mu": 0.5, "seed": 0}, {"kind": "synthesize"})
        >>> a == rg.sweep.task_key({"mu": np.float64(0.5), "seed": 0}, {"kind": "synthesize"})
        True
        >>> a == rg.sweep.task_key({"mu": 0.6, "seed": 0}, {"kind": "synthesize"})
        False
    """
    return digest({"format": FORMAT, "context": dict(context or {}), "cell": dict(cell)})


# ----------------------------------------------------------------------------- shapes and W
def shape_spec(shape) -> dict:
    """A canonical shape spec ``{"type": name, field: value, ...}`` from a spec or a shape object
    of :mod:`robustgrasp.shapes` (its constructor fields; derived tables are not part of it)."""
    if isinstance(shape, Mapping):
        spec = canonical(shape)
        if not isinstance(spec.get("type"), str):
            raise ValueError(f"shape: a spec needs a 'type' (e.g. 'Ellipse'), got {shape!r}")
        return spec
    if not dataclasses.is_dataclass(shape) or not hasattr(shape, "boundary"):
        raise ValueError(f"shape: expected a robustgrasp.shapes shape or a spec dict "
                         f"{{'type': ..., ...}}, got {type(shape).__name__}")
    spec = {"type": type(shape).__name__}
    for f in dataclasses.fields(shape):
        if f.name.startswith("_") or f.name in _DERIVED_FIELDS or f.metadata.get("static"):
            continue
        spec[f.name] = canonical(np.asarray(getattr(shape, f.name), np.float64))
    return spec


def wrench_spec(W) -> dict:
    """A canonical spec of a :class:`robustgrasp.WrenchSet`: ``{"vertices": ...}`` for a polytope,
    ``{"center": c, "matrix": M}`` for the ellipsoid (w - c)^T M^-1 (w - c) <= 1; dicts with
    ``box`` (lower then upper), ``vertices`` or ``center`` and ``matrix`` are accepted (the forms
    of a TOML file)."""
    if isinstance(W, Mapping):
        spec = canonical(W)
        if "box" in spec:
            b = np.asarray(spec["box"], np.float64).ravel()
            if b.size not in (6, 12):
                raise ValueError(f"wrenches: a box takes 6 (planar) or 12 (spatial) numbers, "
                                 f"lower then upper; got {b.size}")
            r = b.size // 2
            lo, hi = b[:r], b[r:]
            if np.any(lo > hi):
                raise ValueError(f"wrenches: box lower {lo.tolist()} exceeds upper {hi.tolist()}")
            corners = np.array(list(itertools.product(*zip(lo, hi))))
            return {"vertices": canonical(np.unique(corners, axis=0))}
        if "vertices" in spec:
            V = np.asarray(spec["vertices"], np.float64)
            if V.ndim != 2 or V.shape[1] not in (3, 6) or not np.all(np.isfinite(V)):
                raise ValueError(f"wrenches: vertices must be a finite (m, 3) or (m, 6) array, "
                                 f"got shape {V.shape}")
            return {"vertices": canonical(V)}
        if "center" in spec and "matrix" in spec:
            return {"center": spec["center"], "matrix": spec["matrix"]}
        raise ValueError(f"wrenches: expected a WrenchSet or a dict with 'box', 'vertices' or "
                         f"'center' and 'matrix' (an ellipsoid), got keys {sorted(spec)}")
    kind = getattr(W, "kind", None)
    if kind == "polytope":
        return {"vertices": canonical(np.asarray(W.vertices, np.float64))}
    if kind == "ellipsoid":  # {w : (w - c)^T M^-1 (w - c) <= 1}, M = L L^T
        L = np.asarray(W.shape, np.float64)
        return {"center": canonical(np.asarray(W.center, np.float64)),
                "matrix": canonical(L @ L.T)}
    raise ValueError(f"wrenches: expected a robustgrasp.WrenchSet, got {type(W).__name__}")


def wrench_dim(spec: dict) -> int:
    v = spec.get("vertices", spec.get("center"))
    r = np.asarray(v).shape[-1]
    return 2 if r == 3 else 3


# ----------------------------------------------------------------------------- validation
def _check_value(name, v):
    if name == "mu":
        if not (isinstance(v, float) and math.isfinite(v) and v >= 0):
            raise ValueError(f"mu: expected finite values >= 0, got {v!r}")
    elif name == "load_scale":
        if not (isinstance(v, float) and math.isfinite(v) and v > 0):
            raise ValueError(f"load_scale: expected finite values > 0, got {v!r}")
    elif name == "stiffness_ratio":
        if not (isinstance(v, float) and v >= 1 and not math.isnan(v)):
            raise ValueError(f"stiffness_ratio: expected values >= 1 (inf: arbitrary "
                             f"stiffnesses), got {v!r}")
    elif name == "n_contacts":
        if not (isinstance(v, int) and v >= 1):
            raise ValueError(f"n_contacts: expected ints >= 1, got {v!r}")
    elif name == "seed":
        if not (isinstance(v, int) and v >= 0):
            raise ValueError(f"seed: expected ints >= 0, got {v!r}")
    elif name == "objective":
        if v not in ("max", "sum"):
            raise ValueError(f"objective: expected 'max' or 'sum', got {v!r}")


def _numeric(name, v):
    """Numbers as the parameter's type (mu 1 -> 1.0; 'inf' -> inf for kappa)."""
    if name in ("mu", "load_scale", "stiffness_ratio"):
        if isinstance(v, str) and v.strip().lower() in ("inf", "infinity"):
            return math.inf
        if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
            return float(v)
    if name in ("n_contacts", "seed") and isinstance(v, (np.integer, float)) and \
            float(v).is_integer():
        return int(v)
    return v


def _depth(v) -> int:
    return 1 + _depth(v[0]) if isinstance(v, list) and v else int(isinstance(v, list))


def _is_list(v) -> bool:
    return isinstance(v, (list, tuple, range)) or (isinstance(v, np.ndarray) and v.ndim >= 1)


# ----------------------------------------------------------------------------- the space
class Space:
    """A design space: named axes (swept) and fixed parameters, in the order given.

    Each keyword is a problem parameter; a list (tuple, range, 1-D array) makes it a swept axis,
    a single value fixes it. The axes keep the order of the keywords.

    Args:
        shape: a :mod:`robustgrasp.shapes` shape or a spec ``{"type": "Ellipse", "a": 0.05,
            "b": [0.02, 0.025]}``; a list-valued scalar field (``a``, ``b``, ``exponent``,
            ``radius``, ``rounding``) is an axis named after the field. A list of shapes / specs
            is an axis ``"shape"`` (indexed 0..n-1). Lengths in m.
        wrenches: the wrench set W (a :class:`robustgrasp.WrenchSet`, or ``{"box": [lower...,
            upper...]}`` / ``{"vertices": [[...]]}``) [N, N m; torques about the object origin];
            a list of them is an axis ``"wrenches"`` (indexed).
        mu: friction coefficient(s), applied to every contact.
        load_scale: W is multiplied by each (the required preload is linear in it).
        stiffness_ratio: kappa = sigma_max / sigma_min (``math.inf`` or ``"inf"``: the paper's
            bound for arbitrary stiffnesses).
        n_contacts: k, contacts per grasp.
        seed: PRNG seed(s) of the search.
        objective: ``"max"`` or ``"sum"`` of the normal preloads [N].

    Examples:
        Two swept axes (the ellipse's b and mu) and fixed values; the axes keep the keywords' order:

        >>> W = rg.WrenchSet.box([-1.0, -1.0, -0.01], [1.0, 1.0, 0.01])
        >>> space = rg.sweep.Space(shape={"type": "Ellipse", "a": 0.05, "b": [0.02, 0.03]},
        ...                        mu=[0.3, 0.5, 1.0], wrenches=W, n_contacts=3)
        >>> space.dims, space.shape
        (('b', 'mu'), (2, 3))
    """

    def __init__(self, **params):
        unknown = [n for n in params if n not in PARAMETERS]
        if unknown:
            raise ValueError(f"{unknown[0]}: not a sweep parameter; expected one of "
                             f"{sorted(PARAMETERS)} (shape fields go in the shape spec)")
        self.axes: dict[str, list] = {}
        self.fixed: dict[str, Any] = {}
        self.labels: dict[str, str] = {}  # axis name -> what its values are ("shape.b", ...)
        for name, value in params.items():
            if name == "shape":
                self._add_shape(value)
            elif name == "wrenches":
                if _is_list(value) and not isinstance(value, np.ndarray):
                    if not len(value):
                        raise ValueError("wrenches: an empty list of wrench sets")
                    self.axes["wrenches"] = [wrench_spec(w) for w in value]
                    self.labels["wrenches"] = "index"
                else:
                    self.fixed["wrenches"] = wrench_spec(value)
            elif _is_list(value):
                vals = [_numeric(name, canonical(v)) for v in list(value)]
                if not vals:
                    raise ValueError(f"{name}: an empty axis")
                for v in vals:
                    _check_value(name, v)
                if len({_json(v) for v in vals}) != len(vals):
                    raise ValueError(f"{name}: repeated values {vals}")
                self.axes[name] = vals
            else:
                v = _numeric(name, canonical(value))
                _check_value(name, v)
                self.fixed[name] = v
        dims = [self._dim_of(s) for s in self._shape_specs()] + \
            [wrench_dim(w) for w in self._wrench_specs()]
        if len(set(dims)) > 1:
            raise ValueError("shape, wrenches: mix of planar and spatial; sweep them separately")
        self.dim = dims[0] if dims else None

    # -- shapes
    def _add_shape(self, value):
        if _is_list(value) and not isinstance(value, np.ndarray):
            specs = [shape_spec(s) for s in value]
            if not specs:
                raise ValueError("shape: an empty list of shapes")
            self.axes["shape"] = specs
            self.labels["shape"] = "index"
            return
        spec = shape_spec(value)
        base = {}
        for field, v in spec.items():
            # a scalar field swept is a list; a vector field swept is a list of vectors
            depth = _depth(v)
            swept = depth >= (1 if field not in _VECTOR_FIELDS else
                              3 if field == "vertices" else 2)
            if field == "type" or not swept:
                base[field] = v
                continue
            if field in self.axes or field in PARAMETERS:
                raise ValueError(f"shape: field {field!r} collides with the axis of that name")
            if not v:
                raise ValueError(f"shape: field {field!r} sweeps an empty list")
            self.axes[field] = [canonical(x) for x in v]
            self.labels[field] = f"shape.{field}"
        self.fixed["shape"] = base

    def _shape_specs(self):
        """Every distinct shape spec of the space (for validation); a few at most per axis."""
        if "shape" in self.axes:
            return list(self.axes["shape"])
        if "shape" not in self.fixed:
            return []
        fields = [a for a in self.axes if self.labels.get(a, "").startswith("shape.")]
        out = []
        for combo in itertools.product(*[self.axes[f] for f in fields]):
            out.append({**self.fixed["shape"], **dict(zip(fields, combo))})
            if len(out) >= 64:
                break
        return out

    def _wrench_specs(self):
        return list(self.axes.get("wrenches", [])) + (
            [self.fixed["wrenches"]] if "wrenches" in self.fixed else [])

    @staticmethod
    def _dim_of(spec) -> int:
        from . import _engine

        return _engine.shape_dim(spec["type"])

    # -- cells
    @property
    def dims(self) -> tuple:
        return tuple(self.axes)

    @property
    def shape(self) -> tuple:
        return tuple(len(v) for v in self.axes.values())

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    def cell(self, index: Sequence[int]) -> dict:
        """The parameters of the cell at ``index`` (one int per axis), shape fields merged into
        the ``shape`` spec: ``{"shape": {...}, "wrenches": {...}, "mu": ..., ...}``."""
        out = {k: v for k, v in self.fixed.items() if k != "shape"}
        shape = dict(self.fixed.get("shape") or {})
        for (name, vals), i in zip(self.axes.items(), index):
            v = vals[int(i)]
            if self.labels.get(name, "").startswith("shape."):
                shape[name] = v
            else:
                out[name] = v
        if shape and "shape" not in self.axes:
            out["shape"] = shape
        return out

    def indexed(self, name) -> bool:
        """Whether an axis is labelled by position (its values are shapes, W or vectors)."""
        return self.labels.get(name) == "index" or any(isinstance(x, (list, dict))
                                                       for x in self.axes[name])

    def coords(self) -> dict:
        """Coordinate values of each axis (positions for the ``shape``, ``wrenches`` and
        vector-valued axes)."""
        return {n: (np.arange(len(v)) if self.indexed(n) else np.asarray(v))
                for n, v in self.axes.items()}

    def to_dict(self) -> dict:
        return {"axes": {n: v for n, v in self.axes.items()}, "fixed": dict(self.fixed),
                "labels": dict(self.labels)}

    @classmethod
    def from_dict(cls, d: Mapping) -> Space:
        self = cls.__new__(cls)
        self.axes = {n: list(v) for n, v in d["axes"].items()}
        self.fixed = dict(d["fixed"])
        self.labels = dict(d.get("labels", {}))
        dims = [cls._dim_of(s) for s in self._shape_specs()] + \
            [wrench_dim(w) for w in self._wrench_specs()]
        self.dim = dims[0] if dims else None
        return self

    def __repr__(self):
        ax = ", ".join(f"{n}[{len(v)}]" for n, v in self.axes.items())
        return f"Space({ax}; fixed {sorted(self.fixed)})"


# ----------------------------------------------------------------------------- chunks
@dataclasses.dataclass(frozen=True)
class Layout:
    """Blocks (hyperrectangles) tiling the grid; each is one task and one atomic commit."""

    dims: tuple  # grid dims (data dims such as "grasp" first, then the space's axes)
    shape: tuple
    extents: tuple  # block extent per dim

    @classmethod
    def make(cls, dims, shape, chunk: int, priority) -> Layout:
        """Extents filling ``chunk`` cells, spending the budget on ``priority`` dims first."""
        if not isinstance(chunk, (int, np.integer)) or chunk < 1:
            raise ValueError(f"chunk: expected an int >= 1 (cells per task), got {chunk!r}")
        ext = {d: 1 for d in dims}
        budget = int(chunk)
        order = list(priority) + [d for d in reversed(dims) if d not in priority]
        for d in order:
            n = shape[dims.index(d)]
            e = max(1, min(n, budget))
            ext[d] = e
            budget = max(1, budget // e)
        return cls(tuple(dims), tuple(int(s) for s in shape), tuple(ext[d] for d in dims))

    def blocks(self):
        """Every block as a tuple of (start, stop) per dim, in C order of the block grid."""
        ranges = [[(s, min(s + e, n)) for s in range(0, n, e)]
                  for n, e in zip(self.shape, self.extents)]
        return itertools.product(*ranges)
