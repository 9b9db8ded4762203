"""What every shape family shares: the shape-class decorator, input checks and small helpers.

A shape is a frozen dataclass and a JAX pytree. Its public constructor (``Ellipse(a, b)``,
``Mesh(vertices, faces)``) validates the input and computes every derived field (tables, areas)
in numpy, *once*; the instance is then never changed. Rebuilding a shape from its leaves (what
``jax.tree_util.tree_unflatten`` does inside ``jit``, where the leaves are tracers) goes through a
separate raw path that only assigns the stored fields, so validation is never skipped for a user
call and never run on tracers.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect

import jax
import numpy as np

from .._numerics import as_array, safe_norm

_static = dict(static=True)


def shape_class(cls):
    """Class decorator: a frozen dataclass pytree whose constructor is ``cls._fields``.

    ``cls`` declares its fields (leaves by default, static with ``metadata=_static``) and a
    static method ``_fields(*user_args) -> dict`` that validates the user's arguments and
    returns the value of *every* field. ``cls(*user_args)`` calls it and then the dataclass'
    own (generated) ``__init__`` with those values; nothing is assigned after that. Pytree
    reconstruction calls the generated ``__init__`` directly (no validation: the leaves come
    from a valid shape, possibly as tracers); ``cls._raw(**fields)`` is that path for code that
    has computed valid fields itself. Equality is identity (the fields hold arrays).
    """
    fields_fn = cls.__dict__["_fields"]
    fields_fn = fields_fn.__func__ if isinstance(fields_fn, staticmethod) else fields_fn
    dc = dataclasses.dataclass(frozen=True, eq=False)(cls)
    raw_init = dc.__init__

    @functools.wraps(fields_fn)
    def __init__(self, *args, **kwargs):
        raw_init(self, **fields_fn(*args, **kwargs))

    sig = inspect.signature(fields_fn)
    __init__.__signature__ = sig.replace(
        parameters=[inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
        + list(sig.parameters.values()))
    __init__.__doc__ = None
    dc.__init__ = __init__
    names = [f.name for f in dataclasses.fields(dc)]
    data = tuple(f.name for f in dataclasses.fields(dc) if not f.metadata.get("static", False))
    meta = tuple(n for n in names if n not in data)
    keys = tuple(jax.tree_util.GetAttrKey(n) for n in data)

    def flatten_with_keys(x):
        return [(k, getattr(x, n)) for k, n in zip(keys, data)], tuple(getattr(x, n) for n in meta)

    def flatten(x):
        return [getattr(x, n) for n in data], tuple(getattr(x, n) for n in meta)

    def raw(**fields):
        obj = object.__new__(dc)
        raw_init(obj, **fields)
        return obj

    def unflatten(aux, children):
        return raw(**dict(zip(data, children)), **dict(zip(meta, aux)))

    dc._raw = staticmethod(raw)

    jax.tree_util.register_pytree_with_keys(dc, flatten_with_keys, unflatten, flatten)
    return dc


@jax.jit
def boundary_batch(shape, params):
    # one compiled batch evaluator, keyed by the shape's pytree structure (sample_boundary is
    # called eagerly for plots; op-by-op dispatch of the vmapped boundary is ~100x slower)
    return jax.vmap(shape.boundary)(params)


def left(v, xp):
    """J v with J = [[0, -1], [1, 0]]: v rotated by +90 degrees."""
    return xp.stack([-v[..., 1], v[..., 0]], axis=-1)


def positive(x, name, shape=()):
    """Concrete float64 array of the given shape, finite and > 0, else ValueError naming it."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a real number or array, got {x!r}") from err
    if shape == () and arr.ndim == 0:
        pass
    elif arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite, got {arr}")
    if np.any(arr <= 0):
        raise ValueError(f"{name}: must be > 0, got {arr}")
    return arr


def real(x, name) -> float:
    """A concrete finite real number, else ValueError naming it."""
    try:
        v = float(x)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a real number, got {x!r}") from err
    if not np.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v}")
    return v


def leaf(x):
    """A pytree leaf of the default float dtype."""
    return as_array(x)


def norm(x, xp):
    if xp is np:
        return np.linalg.norm(x, axis=-1, keepdims=True)
    return safe_norm(x, axis=-1, keepdims=True)
