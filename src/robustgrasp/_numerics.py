"""Tolerances and safe operations, one place for every dtype-dependent number.

Every tolerance in robustgrasp comes from this module (the habit of jaxlie's ``get_epsilon``): a
reader can find and change them here, and results report the exact values they used.

* :func:`singular_tol`: the singular-support threshold, on the Hadamard ratio of a support of the
  *nondimensional* grasp matrix (torque rows divided by :func:`contact_length`, the largest
  contact distance from the origin), so that the decision does not depend on the length unit.
* :func:`load_rtol`: decisions in force units (LP feasibility, certificates) are made to
  ``load_rtol * load scale`` newtons, where the load scale is the largest bound force change
  max |Delta f| over W. A tolerance relative to the *preload* would let any astronomically large
  preload pass (its round-off grows with it); this one cannot grow with the preload.
* :func:`equilibrium_tol`: the largest relative equilibrium residual of a preload accepted (and
  then projected onto ker G-bar).
* :func:`feas_tol`: sqrt(eps), relative tolerances of scipy-based analysis (closure margins).

:class:`Tolerances` gathers every tolerance of the engine in one frozen record per dtype
(:func:`tolerances`); the functions above read it, and :class:`robustgrasp.PreloadResult` and
:class:`robustgrasp.Certificate` report the record they used (``.tolerances``).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Tolerances", "tolerances", "singular_tol", "feas_tol", "load_rtol", "lp_rtol",
    "equilibrium_tol", "torque_length", "contact_length", "raw_rank_ok",
    "nondimensional", "lower_precision", "safe_norm", "safe_normalize", "is_traced",
    "default_float", "soa_jit", "soa_compiler_options", "MU_MAX", "stiffness_data",
    "stiffness_value",
]


def stiffness_data(stiffness_ratio, dtype):
    """(data, finite) of a validated stiffness ratio kappa, for a jitted function.

    Only whether kappa is finite is static (a jit's static argument); a finite value is data, a
    scalar array of ``dtype``, so every finite kappa shares one compilation. kappa = inf carries
    a placeholder 1 that is never read (see :func:`stiffness_value`).
    """
    kappa = float(stiffness_ratio)
    finite = math.isfinite(kappa)
    return as_array(kappa if finite else 1.0, dtype), finite


def stiffness_value(data, finite: bool):
    """Inside a jitted function: the traced finite kappa, or math.inf (static)."""
    return data if finite else math.inf


def default_float():
    """The floating dtype JAX uses now (float32 unless ``jax_enable_x64``), read from the
    configuration (creating an array to ask would compile a program of its own)."""
    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64))


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Every tolerance of the preload engine and its certificate, for one dtype (frozen).

    Force tolerances are stated in newtons as a fraction of the *load scale*, the largest bound
    force change max |Delta f| over the bound points of W: they cannot grow with the preload
    (a tolerance relative to the preload would certify any astronomically large preload).

    Attributes:
        dtype: the floating dtype of the computation (``"float64"`` or ``"float32"``).
        singular: threshold on the Hadamard ratio |det| / prod ||column|| of a support of the
            nondimensional grasp matrix (:func:`singular_tol`; of the input's precision when
            that is lower than ``dtype``, e.g. float32 contacts in x64 mode).
        feasibility: sqrt(eps), relative slack of scipy-based analyses (closure margins).
        certificate: the certificate's force tolerance, a fraction of the load scale
            (:func:`load_rtol`: 1e-8 float64, 1e-3 float32); ``tol_newton`` = this times the
            load scale [N].
        lp: the preload LP's feasibility tolerance, a fraction of the load scale
            (:func:`lp_rtol` = certificate / 10, so that what the LP accepts certifies).
        equilibrium: the largest relative equilibrium residual ||G-hat f0|| / ||f0|| of a
            preload accepted (:func:`equilibrium_tol`, sqrt(eps)).
        direction: the largest relative residual ||G-bar d|| / ||d|| of a preload direction
            (float64 check of the user's input).
        dual: the LP's dual-feasibility tolerance (relative to ||c|| + 1), sqrt(eps).
        near: relative constraint violation under which an infeasible LP is reported TOO_LARGE
            (a point meets the rows relative to its own size), 1e3 eps.
        ipm_gap: the interior point's duality-gap / dual-residual certificate (scaled LP).
        ipm_solver: qpax's own convergence tolerance.
        cut_stop: the cutting planes stop once the worst exact-cone violation is below
            ``cut_stop`` times the force tolerance (half: the forces then meet the cones to the
            force tolerance after an independent re-check's round-off).
        recheck: the LP solution f = E nu re-evaluated against the rows is accepted to
            ``recheck`` times the force tolerance (the round-off of the product).
        resolution: the certificate's round-off of a cone slack, in eps times the largest force
            entry; a preload whose resolution exceeds ``tol_newton`` is refused as too large.
        highs: scipy HiGHS's primal and dual feasibility tolerance (the float64 reference).
        mu_max: friction coefficients above this are treated as this value (squares overflow).

    Examples:
        >>> import numpy as np
        >>> from robustgrasp._numerics import tolerances
        >>> t = tolerances(np.float64)
        >>> t.certificate, t.lp, t.singular
        (1e-08, 1e-09, 2.220446049250313e-13)
        >>> tolerances(np.float32).certificate
        0.001
    """

    dtype: str
    singular: float
    feasibility: float
    certificate: float
    lp: float
    equilibrium: float
    direction: float
    dual: float
    near: float
    ipm_gap: float
    ipm_solver: float
    cut_stop: float = 0.5
    recheck: float = 2.0
    resolution: float = 4.0
    highs: float = 1e-10
    mu_max: float = 1e8


@functools.cache
def _tolerances(dtype: str, precision: str) -> Tolerances:
    eps = float(np.finfo(np.dtype(dtype)).eps)
    f64 = np.dtype(dtype) == np.float64
    prec = lower_precision(dtype, precision)
    peps = float(np.finfo(prec).eps)
    certificate = 1e-8 if f64 else 1e-3
    return Tolerances(
        dtype=str(np.dtype(dtype)),
        singular=(1e3 if prec == np.float64 else 10.0) * peps,
        feasibility=math.sqrt(eps),
        certificate=certificate,
        lp=0.1 * certificate,
        equilibrium=math.sqrt(eps),
        direction=1e-6,
        dual=math.sqrt(eps),
        near=(1e3 if f64 else 10.0) * eps,
        ipm_gap=1e-7 if f64 else 1e-3,
        ipm_solver=1e-9 if f64 else 1e-5,
    )


def tolerances(dtype=None, precision=None) -> Tolerances:
    """The :class:`Tolerances` record of ``dtype`` (default: :func:`default_float`).

    ``precision``: the precision the inputs are known to (e.g. ``Contacts.precision``); when it
    is lower than ``dtype`` the singular-support threshold is that of ``precision`` (float32
    geometry evaluated in float64 is still only float32-accurate). Records are cached: equal
    arguments give the same object.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> rg.tolerances(np.float64).lp
        1e-09
        >>> rg.tolerances(np.float64, precision="float32").singular == rg.singular_tol(np.float32)
        True
    """
    dtype = default_float() if dtype is None else dtype
    d = np.dtype(dtype)
    if not np.issubdtype(d, np.floating):
        d = np.dtype(np.float64)
    prec = d if precision is None else np.dtype(precision)
    return _tolerances(str(d), str(prec))


def singular_tol(dtype) -> float:
    """Threshold on the *Hadamard ratio* |det A| / prod_j ||a_j|| of a support matrix.

    The ratio is scale-free and lies in [0, 1]; it is ~1 for well-conditioned supports and tiny
    for supports singular in exact arithmetic (concurrent lines of action). A support below this
    threshold is treated as singular (docs: theory-f6) and reported in ``Bound.dropped``.

    float64: 1e3 eps = 2.2e-13. Exactly singular supports compute at <= 1e-17 (Example 3,
    planar) and <= 6e-18 (spatial k = 3), while a contact moved by 1e-6 must still register as a
    genuine (huge) vertex (Example 3: the bound is discontinuous at singular supports).

    float32: 10 eps = 1.2e-6. Exactly singular supports compute at <= 1e-8 (measured as above),
    and genuine near-singular supports of real grasps reach ~2e-5 (a spatial k = 3 grasp with
    coplanar contacts): a larger threshold (1e3 eps = 1.2e-4 was tried) drops those, and a
    float32 search then *exploits* the hidden vertices — an optimistic bound, which must never
    happen.

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> rg.singular_tol(np.float64), rg.singular_tol(np.float32)
        (2.220446049250313e-13, 1.1920928955078125e-06)
    """
    return tolerances(dtype).singular


def feas_tol(dtype) -> float:
    """Relative slack tolerance for friction-cone checks: sqrt(eps) (3.5e-4 f32, 1.5e-8 f64).

    Examples:
        >>> import numpy as np, robustgrasp as rg
        >>> rg.feas_tol(np.float64)
        1.4901161193847656e-08
    """
    return tolerances(dtype).feasibility


def load_rtol(dtype) -> float:
    """Tolerance of force-unit decisions, as a fraction of the load scale (certificates).

    A force f + b is accepted in its friction cone when its Euclidean distance outside the cone,
    (||f^t|| - mu f^n) / sqrt(1 + mu^2), is at most ``load_rtol * load_scale`` newtons, with
    ``load_scale`` = max |Delta f| over the bound points of W (see :func:`robustgrasp.certify`).
    It cannot grow with the preload: a preload whose own round-off (a few eps times its size)
    exceeds it cannot be certified and is refused as too large (float64: beyond ~1e7 times the
    load scale).

    float64: 1e-8. float32: 1e-3 (the float32 engine's own feasibility decisions; its preloads
    are re-checked in float64 at 1e-8, see ``PreloadResult.safety_factor``).
    """
    return tolerances(dtype).certificate


def lp_rtol(dtype) -> float:
    """The preload LP's feasibility tolerance (fraction of the load scale): load_rtol / 10.

    Tighter than the certificate's, so that what the LP accepts passes :func:`certify` after the
    float64 re-computation (the two differ by round-off).
    """
    return tolerances(dtype).lp


#: Friction coefficients above this are treated as this value by the preload LPs (the cone is
#: then the half-space f^n >= 0 to within 1e-8 relative); larger values overflow squares.
MU_MAX = Tolerances.mu_max


def equilibrium_tol(dtype) -> float:
    """Largest relative equilibrium residual ||G-hat f|| / ||f|| accepted for a preload.

    sqrt(eps) of the preload's own precision (1.5e-8 float64, 3.5e-4 float32): the round-off of
    a preload computed in that precision. G-hat is the nondimensional grasp matrix
    (:func:`nondimensional`). Larger residuals are refused: such a preload does not balance.
    """
    return tolerances(dtype).equilibrium


def lower_precision(*dtypes):
    """The least precise floating dtype among ``dtypes`` (non-floating ones are ignored)."""
    out = np.dtype(np.float64)
    for d in dtypes:
        d = np.dtype(d)
        if np.issubdtype(d, np.floating) and np.finfo(d).eps > np.finfo(out).eps:
            out = d
    return out


def contact_length(points, xp=jnp):
    """The characteristic length L [m] of a grasp: the largest contact distance from the object
    origin, max_i ||p_i|| (1 when every contact is at the origin).

    G-bar's torque rows are divided by L for every singular-support and rank decision, so
    that they do not depend on the length unit: scaling every length by s scales L by s. (The
    closure margin and rank of :func:`robustgrasp.force_closure` use the same length.) No
    gradient: a decision only. ``points`` (..., k, d); returns (...).
    """
    if xp is jnp:
        points = jax.lax.stop_gradient(points)
    L = xp.max(xp.sqrt(xp.sum(points * points, axis=-1)), axis=-1)
    return xp.where(L > 0, L, 1.0)


def torque_length(G, xp=jnp):
    """L [m] from a bare G-bar: the largest moment arm ||tau_j|| / ||f_j|| of its force columns.

    Column j = (f_j, tau_j) (rows (f_x, f_y, tau) planar, (f, tau) spatial); pure torque columns
    (soft-finger torsion, f_j = 0) do not count. For point contacts this is max_i ||p_i|| up to
    a factor sqrt(2) (the tangent and normal arms of one contact); frictionless contacts whose
    normals pass through the origin have zero arms, so for those pass the contacts' length
    (:func:`contact_length`) explicitly. 1 when every arm is zero.
    """
    r = G.shape[0]
    nf = 2 if r == 3 else 3
    if xp is jnp:
        G = jax.lax.stop_gradient(G)
    f = xp.sqrt(xp.sum(G[:nf] ** 2, axis=0))
    t = xp.sqrt(xp.sum(G[nf:] ** 2, axis=0))
    arm = xp.where(f > 0, t / xp.where(f > 0, f, 1.0), 0.0)
    L = xp.max(arm)
    return xp.where(L > 0, L, 1.0)


def raw_rank_ok(G, xp=jnp):
    """sigma_min / sigma_max of the plain G-bar above :func:`singular_tol` (a guard).

    The bare-G-bar length (:func:`torque_length`) cannot tell a zero moment arm from round-off:
    when every arm is round-off (frictionless lines all through the origin) it would blow the
    round-off up to O(1) and report a rank-deficient G-bar as full rank. The plain G-bar's
    singular values catch that case; they are unit-dependent, but only for lengths beyond
    ~1e12 or below ~1e-12 of the unit.
    """
    if xp is jnp:
        G = jax.lax.stop_gradient(G)
    s = xp.linalg.svd(G, compute_uv=False)
    return s[-1] > singular_tol(G.dtype) * s[0]


def nondimensional(G, xp=jnp, length=None):
    """(G-hat, L): G-bar with its torque rows divided by L (unit-free).

    ``length``: L [m], default :func:`torque_length` of G; the engine passes the contacts'
    :func:`contact_length`.
    """
    r = G.shape[0]
    nf = 2 if r == 3 else 3
    L = torque_length(G, xp) if length is None else length
    if xp is jnp:
        L = jax.lax.stop_gradient(jnp.asarray(L, G.dtype))
    scale = xp.concatenate([xp.ones(nf, G.dtype), xp.ones(r - nf, G.dtype) / L])
    return G * scale[:, None], L


def safe_normalize(x, axis=-1):
    """x / ||x|| without overflow or underflow (the norm is taken of x / max|x|).

    ``jnp.linalg.norm`` squares the entries: vectors longer than ~1e154 overflow to inf and come
    out zero, vectors shorter than ~1e-154 underflow. Zero vectors stay zero.
    """
    m = jnp.max(jnp.abs(x), axis=axis, keepdims=True)
    pos = m > 0
    y = x / jnp.where(pos, m, 1.0)
    n = jnp.sqrt(jnp.sum(y * y, axis=axis, keepdims=True))
    return jnp.where(pos, y / jnp.where(pos, n, 1.0), 0.0)


def safe_norm(x, axis=-1, keepdims=False):
    """Euclidean norm whose gradient at 0 is 0, not NaN (double-where, as optax.safe_norm)."""
    sq = jnp.sum(x * x, axis=axis, keepdims=True)
    pos = sq > 0
    n = jnp.sqrt(jnp.where(pos, sq, 1.0))
    n = jnp.where(pos, n, 0.0)
    return n if keepdims else jnp.squeeze(n, axis=axis)


def is_traced(*xs) -> bool:
    """True if any argument is a JAX tracer (value checks are then skipped; shapes are not)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def as_array(x, dtype=None):
    """``jnp.asarray(x, dtype)`` (default: the default float) without compiling anything for a
    concrete value: it is cast in numpy and transferred by ``jax.device_put``. (A device-side cast
    compiles a ``convert_element_type`` program, and with jax 0.10 ``jnp.asarray`` of a numpy
    array a ``stage`` program, per shape: 5-20 ms each in a fresh process.) Tracers pass through
    ``jnp.asarray``."""
    dtype = default_float() if dtype is None else dtype
    if isinstance(x, jax.core.Tracer):
        return jnp.asarray(x, dtype)
    return jax.device_put(np.asarray(x, dtype))


# XLA:CPU (jaxlib >= 0.10) hands reductions to YNNPACK ("__ynn_fusion"). For the batch-last
# (structure-of-arrays) kernels of synthesis, whose reductions run over small *major* axes, that
# inserts a transpose around every reduce and ran 3-4x slower than XLA's own loop emitter
# (benchmarks/bench_synthesis.py: 4e4 -> 1.6e5 candidates/s). The option below turns the YNNPACK
# fusions off for those executables only; nothing else in the process is touched.
_SOA_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}
# the vertex-enumeration kernel (planar synthesis and min_preload_batch) also compiles with the
# classic LLVM loop emitters instead of XLA:CPU's MLIR fusion emitters: ~2/3 of the compile CPU
# and 1.2-1.4x the sampling rate, bitwise equal values (benchmarks/README.md, start-up and
# sampling). Not for the spatial dual-simplex kernel, which ran slower with them.
_LOOP_EMITTERS = {"xla_cpu_use_fusion_emitters": False}
# small programs run once per call (synthesis' final placement) and Adam's chunk: LLVM's
# optimisation level 1 compiles them in about two thirds of the time. Not for the CEM step: at
# level 1 it compiled in half the time but made every warm design ~13 % slower
_FAST_COMPILE = {"xla_backend_optimization_level": 1}


@functools.cache
def _options_accepted() -> bool:
    """One probe per process: this backend is XLA:CPU and accepts every option (a trivial
    function compiled with them)."""
    if jax.default_backend() != "cpu":
        return False
    opts = dict(_SOA_OPTIONS, **_LOOP_EMITTERS, **_FAST_COMPILE)
    try:
        jax.jit(lambda x: x + 1, compiler_options=opts).lower(np.float32(0)).compile()
    except Exception:  # noqa: BLE001 -- any refusal means: compile with the defaults
        return False
    return True


def soa_compiler_options(fast_compile: bool = False, loop_emitters: bool = False) -> dict | None:
    """XLA compiler options for the batch-last kernels, or None where they do not apply.

    ``loop_emitters``: also the classic LLVM loop emitters (the vertex-enumeration kernel).
    ``fast_compile``: also LLVM optimisation level 1 (programs whose compile time exceeds their
    run time in a typical process). A jaxlib that does not know an option (older, or a future
    rename) or a non-CPU backend gets None, i.e. default compilation (probed once per process
    by compiling a trivial function with every option).
    """
    if not _options_accepted():
        return None
    return dict(_SOA_OPTIONS, **(_LOOP_EMITTERS if loop_emitters else {}),
                **(_FAST_COMPILE if fast_compile else {}))


def soa_jit(fun=None, *, fast_compile=False, loop_emitters=False, **jit_kwargs):
    """``jax.jit`` with :func:`soa_compiler_options`, built at the first call.

    The probe needs a JAX backend, which must not start at import (a user may still set
    ``jax_enable_x64`` or the device count), hence the lazy construction. The wrapper exposes
    ``_cache_size()`` and ``lower`` like a jitted function. Called inside another transformation
    (an outer ``jax.jit``, ``jax.grad``, ``jax.vmap``: any argument is a tracer) it uses a plain
    ``jax.jit``, since XLA accepts compiler options only on a top-level jit; the outer
    computation's options then apply. ``fast_compile`` and ``loop_emitters`` (see
    :func:`soa_compiler_options`): each a bool, or a function of the call's ``(args, kwargs)``
    deciding it per call (e.g. from a static argument: one jitted function per choice).
    """
    if fun is None:
        return functools.partial(soa_jit, fast_compile=fast_compile,
                                 loop_emitters=loop_emitters, **jit_kwargs)
    cell: dict = {}

    def jitted(choice=(False, False)):
        if choice not in cell:
            cell[choice] = jax.jit(fun, compiler_options=soa_compiler_options(*choice),
                                   **jit_kwargs)
        return cell[choice]

    def decide(option, args, kwargs):
        return bool(option(args, kwargs) if callable(option) else option)

    def choose(args, kwargs):
        return decide(fast_compile, args, kwargs), decide(loop_emitters, args, kwargs)

    def nested():
        if "plain" not in cell:
            cell["plain"] = jax.jit(fun, **jit_kwargs)
        return cell["plain"]

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if is_traced(args, kwargs):
            return nested()(*args, **kwargs)
        return jitted(choose(args, kwargs))(*args, **kwargs)

    call._cache_size = lambda: sum(f._cache_size() for key, f in cell.items() if key != "plain")
    call.lower = lambda *a, **k: jitted(choose(a, k)).lower(*a, **k)
    return call


def static_arg(name: str, position: int):
    """``(args, kwargs) -> value`` of a jitted function's argument ``name`` at ``position`` (for
    :func:`soa_jit`'s per-call ``loop_emitters``)."""

    def get(args, kwargs):
        return kwargs[name] if name in kwargs else (args[position] if len(args) > position
                                                    else None)

    return get


def loop_emitters_of(name: str, position: int):
    """For :func:`soa_jit`'s per-call ``loop_emitters``: the ``loop_emitters`` attribute of the
    jitted function's static argument ``name`` at ``position`` (False where it has none)."""
    get = static_arg(name, position)
    return lambda args, kwargs: bool(getattr(get(args, kwargs), "loop_emitters", False))
