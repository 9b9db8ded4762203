"""Search strategies over contact placements: small frozen records of hyper-parameters.

A strategy minimises a *search objective* over a batch of latent points z (B, F[, p]): an object
(hashable, a static argument of the jitted kernels) with

* ``latent_shape``: the shape of one point z (without the batch axis);
* ``sample(key, n, data) -> z``: n points drawn from the admissible set, uniformly;
* ``score(z, data) -> (value (B,), ok (B,))``: the value to minimise, +inf where ``ok`` is False;
* ``delta(z, anchor) -> z - anchor`` with periodic coordinates unwrapped;
* ``align(z, anchor) -> z``: each candidate's contacts permuted to best match ``anchor`` (the
  value is invariant under relabelling contacts, a mean of unaligned elites is meaningless);

and optionally ``score_elites(z, data, n_elite) -> (value (B,), ok (B,))``: scores from which
the n_elite best candidates (and their order) are the same as from ``score``, exact for those
and +inf for candidates proven worse (:class:`CEM` uses it; the synthesis objective screens
finite-stiffness batches with certified lower bounds, :mod:`robustgrasp._screen`);

and ``data``, a pytree of arrays the objective reads (traced: a new shape size, friction or wrench
set of the same structure reuses the compiled kernels). :func:`robustgrasp.synthesize` builds the
objective of a :class:`robustgrasp.GraspProblem`: the exact minimal robust preload of the
placement. Every strategy returns a :class:`SearchResult`.

* :class:`CEM`: the cross-entropy method (a uniform first batch, then Gaussian batches refitted
  to the elites).
* :class:`Adam`: Adam (``optax.scale_by_adam``) from many feasible starts at once, each step
  safeguarded: a step that leaves the feasible set, or whose value jumps above ``jump`` times the
  start's best, is rejected (back to the best point, moments cleared, step size halved). The value
  is +inf with zero gradient outside the feasible set, and at stiffness ratio inf it is
  discontinuous at degenerate placements (a support that is singular there becomes a huge vertex
  under any perturbation), where the gradient is finite but says nothing about the jump.
* :class:`Hybrid`: CEM, then Adam from its best elites.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._numerics import default_float, loop_emitters_of, soa_jit

__all__ = ["CEM", "Adam", "Hybrid", "SearchResult", "resolve_search", "search_to_dict",
           "search_from_dict"]

#: ``report(phase, done, total, best)``: called after every CEM iteration / Adam chunk
Report = Callable[[str, int, int, float], None]


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """What a strategy found (latent points; the objective maps them to contact parameters).

    Attributes:
        z: the best latent point; None if nothing feasible was found.
        value: its value (+inf: nothing feasible).
        elites: (E, ...) the best points of the last batch, best first (Adam's starts).
        elite_values: (E,) their values.
        history: dict of numpy arrays, one entry per iteration / Adam step: ``best`` (best value
            so far), ``phase`` (0 CEM, 1 Adam), ``feasible_fraction``, ``evaluations``
            (cumulative). With a screening objective (``score_elites``) a CEM batch's
            ``feasible_fraction`` counts the candidates not proven infeasible: exact for those
            scored exactly, an upper bound over the rest.
        evaluations: candidates scored (a screened batch counts whole: every candidate is
            decided, the elites exactly).
    """

    z: Any
    value: float
    elites: Any
    elite_values: Any
    history: dict
    evaluations: int


def _history(*parts):
    keys = ("best", "phase", "feasible_fraction", "evaluations")
    return {k: np.concatenate([np.asarray(p[k], float) for p in parts]) if parts else
            np.zeros(0) for k in keys}


def _positive_int(name, v, low=1):
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < low:
        raise ValueError(f"{name}: expected an int >= {low}, got {v!r}")


def _number(name, v, lo, hi):
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {v!r}") from None
    if not (math.isfinite(x) and lo < x <= hi):
        raise ValueError(f"{name}: expected a finite number in ({lo:g}, {hi:g}], got {v!r}")


def _loop_emitters(position):
    """Per call: the loop emitters where the objective (static, at ``position``) asks for them."""
    return loop_emitters_of("objective", position)


# =============================================================================== CEM
@dataclasses.dataclass(frozen=True)
class CEM:
    """The cross-entropy method over contact placements.

    Args:
        n_samples: candidates per batch (the elites scored exactly; an objective with
            ``score_elites`` may prove the other candidates worse instead of scoring them).
        n_iters: batches; the first is uniform over the admissible set, the later ones Gaussian
            around the aligned elites of the previous one.
        elite_fraction: fraction of a batch the Gaussian is refitted to (at least 2 points).
        min_std: floor of the Gaussian's spread (latent units), so that the search does not
            collapse onto one point before a refinement.

    Examples:
        >>> import robustgrasp as rg
        >>> rg.CEM(n_samples=256, n_iters=4)
        CEM(n_samples=256, n_iters=4, elite_fraction=0.03, min_std=0.0001)
    """

    n_samples: int = 1024
    n_iters: int = 10
    elite_fraction: float = 0.03
    min_std: float = 1e-4

    def __post_init__(self):
        _positive_int("n_samples", self.n_samples, 2)
        _positive_int("n_iters", self.n_iters)
        _number("elite_fraction", self.elite_fraction, 0.0, 1.0)
        _number("min_std", self.min_std, -math.inf, 1.0)

    def n_elite(self, n_first=None):
        n = max(2, int(round(self.elite_fraction * self.n_samples)))
        return min(n, n_first or self.n_samples)

    def run(self, objective, data, key, *, n_first=None, n_elite=None, n_iters=None,
            report: Report | None = None) -> SearchResult:
        """Minimise ``objective`` (see the module docstring) from PRNG ``key``."""
        n_first = n_first or self.n_samples
        n_elite = n_elite or self.n_elite(n_first)
        n_iters = self.n_iters if n_iters is None else n_iters
        dt = default_float()
        mean, std = self._initial(objective)
        best_z, best_v, evals = None, math.inf, 0
        hist = dict(best=[], phase=[], feasible_fraction=[], evaluations=[])
        for it in range(n_iters):
            n = n_first if it == 0 else self.n_samples
            mean, std, el, ev, n_ok = _cem_step(key, np.int32(it), mean, std, dt.type(
                self.min_std), data, objective, n, n_elite)
            el, ev = np.asarray(el), np.asarray(ev)
            evals += n
            if float(ev[0]) < best_v:
                best_v, best_z = float(ev[0]), el[0]
            for name, v in zip(hist, (best_v, 0, float(n_ok) / n, evals)):
                hist[name].append(v)
            if report is not None:
                report("cem", it + 1, n_iters, best_v)
            if it == 0 and not math.isfinite(best_v):
                break  # nothing feasible in a uniform batch: the Gaussian has nothing to fit
        return SearchResult(best_z, best_v, el, ev, _history(hist), evals)

    @staticmethod
    def _initial(objective):
        """The first batch's Gaussian (unused by it: batch 0 is uniform). Host-side state is
        numpy: an eager jnp operation would compile a kernel of its own."""
        dt = default_float()
        return np.zeros(objective.latent_shape, dt), np.ones(objective.latent_shape, dt)

    def lower(self, objective, data, key):
        """Trace and lower the step program :meth:`run` calls (fills JAX's caches: the first
        call then only compiles)."""
        mean, std = self._initial(objective)
        _cem_step.lower(key, np.int32(0), mean, std, mean.dtype.type(self.min_std), data,
                        objective, self.n_samples, self.n_elite())


@soa_jit(static_argnames=("objective", "n", "n_elite"), loop_emitters=_loop_emitters(6))
def _cem_step(key, it, mean, std, min_std, data, objective, n, n_elite):
    """CEM batch ``it``: sample n points, score them, refit the Gaussian to the n_elite best.

    ``it`` is traced, so every batch shares one compile; batch 0 is the uniform draw.
    """
    k1, k2 = jax.random.split(jax.random.fold_in(key, it))
    first = it == 0
    z0 = objective.sample(k1, n, data).astype(mean.dtype)
    eps = jax.random.normal(k2, (n,) + mean.shape, mean.dtype)
    z = jnp.where(first, z0, mean[None] + std[None] * eps)
    # an objective may decide the elites without scoring every candidate exactly (its
    # ``score_elites``: exact values where needed, +inf for candidates proven worse)
    screen = getattr(objective, "score_elites", None)
    vals, ok = (objective.score(z, data) if screen is None else screen(z, data, n_elite))
    order = jnp.argsort(vals)[:n_elite]
    elite, ev = z[order], vals[order]
    anchor = elite[0]
    elite = objective.align(elite, anchor)
    fin = jnp.isfinite(ev)
    w = (fin.astype(mean.dtype) / jnp.maximum(jnp.sum(fin), 1)).reshape(
        (-1,) + (1,) * (elite.ndim - 1))
    delta = objective.delta(elite, anchor[None])
    m = jnp.sum(w * delta, axis=0)
    var = jnp.sum(w * (delta - m[None]) ** 2, axis=0)
    return anchor + m, jnp.maximum(jnp.sqrt(var), min_std), elite, ev, jnp.sum(ok)


# =============================================================================== Adam
@dataclasses.dataclass(frozen=True)
class Adam:
    """Safeguarded Adam on the exact value from many feasible starts at once.

    Args:
        steps: Adam steps per start.
        lr: initial step size (latent units), cosine-decayed to ``lr * lr_decay``.
        lr_decay: final over initial step size.
        n_starts: starts (the objective is non-convex: each start finds its local optimum).
        n_screen: uniform points screened for the starts when none are given (default
            ``max(1024, 32 * n_starts)``).
        jump: a step whose value exceeds ``jump`` times the start's best is rejected.
        chunk: steps per compiled call (the progress report's granularity).

    Examples:
        >>> import robustgrasp as rg
        >>> rg.Adam(steps=50, n_starts=8).n_starts
        8
    """

    steps: int = 150
    lr: float = 0.003
    lr_decay: float = 0.01
    n_starts: int = 64
    n_screen: int | None = None
    jump: float = 10.0
    chunk: int = 25

    def __post_init__(self):
        _positive_int("steps", self.steps, 0)
        _positive_int("n_starts", self.n_starts)
        _positive_int("chunk", self.chunk)
        if self.n_screen is not None:
            _positive_int("n_screen", self.n_screen)
        _number("lr", self.lr, 0.0, math.inf)
        _number("lr_decay", self.lr_decay, 0.0, 1.0)
        _number("jump", self.jump, 1.0, math.inf)

    def run(self, objective, data, key, *, starts=None, start_values=None,
            report: Report | None = None) -> SearchResult:
        """Minimise ``objective`` from ``starts`` (B, ...) or from the best screened points."""
        screen = None
        if starts is None:
            n = self.n_screen or max(1024, 32 * self.n_starts)
            screen = CEM(n_samples=n, n_iters=1).run(objective, data, key,
                                                     n_elite=min(self.n_starts, n))
            if not math.isfinite(screen.value):
                return screen
            starts, start_values = screen.elites, screen.elite_values
        z0 = np.asarray(starts[: self.n_starts])
        v0 = np.asarray(start_values[: self.n_starts])
        fin = np.isfinite(v0)  # an infeasible start restarts from the best one
        z0 = np.where(fin.reshape((-1,) + (1,) * (z0.ndim - 1)), z0, z0[:1])
        v0 = np.where(fin, v0, v0[0])
        state = self._init(z0, v0)
        done, evals = 0, screen.evaluations if screen else 0
        hist = dict(best=[], phase=[], feasible_fraction=[], evaluations=[])
        best0, B = float(np.min(v0)), z0.shape[0]
        while done < self.steps:
            n = min(self.chunk, self.steps - done)
            state, hb, hok = _adam_chunk(state, np.int32(done), np.int32(self.steps),
                                         self._rates(z0.dtype), data, objective, n)
            hist["best"] += np.minimum(np.asarray(hb), best0).tolist()
            hist["phase"] += [1] * n
            hist["feasible_fraction"] += np.asarray(hok).tolist()
            hist["evaluations"] += (evals + B * (1 + np.arange(n))).tolist()
            done, evals = done + n, evals + n * B
            if report is not None:
                report("adam", done, self.steps, min(float(np.min(np.asarray(hb))), best0))
        # every start's best scored point (the last step, at the decayed step size, is not
        # scored: scoring it would compile the scorer once more for this batch size)
        best_z, best_v = np.asarray(state[1]), np.asarray(state[2])
        order = np.argsort(best_v, kind="stable")
        i = int(order[0])
        parts = [screen.history] if screen else []
        return SearchResult(best_z[i], float(best_v[i]), best_z[order], best_v[order],
                            _history(*parts, hist), evals)

    def lower(self, objective, data, n_starts):
        """Trace and lower the chunk program :meth:`run` calls for ``n_starts`` starts."""
        dt = default_float()
        z = np.zeros((min(n_starts, self.n_starts),) + tuple(objective.latent_shape), dt)
        _adam_chunk.lower(self._init(z, np.zeros(z.shape[0], dt)), np.int32(0),
                          np.int32(self.steps), self._rates(dt), data, objective,
                          min(self.chunk, self.steps))

    def _init(self, z0, v0):
        """(z, best z, best value, Adam state, step factors) as numpy (no eager compiles)."""
        from optax import ScaleByAdamState

        opt = ScaleByAdamState(count=np.zeros((), np.int32), mu=np.zeros_like(z0),
                               nu=np.zeros_like(z0))
        return (z0, z0, v0, opt, np.ones(z0.shape[0], z0.dtype))

    def _rates(self, dtype):
        return np.array([self.lr, self.lr * self.lr_decay, self.jump], dtype)


def _adam():
    import optax  # here: importing optax costs ~0.2 s, and only Adam needs it

    # eps well below the gradients' scale: preload gradients are O(1-100) N per latent unit
    return optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-12)


def _total(z, data, objective):
    vals, ok = objective.score(z, data)
    return jnp.sum(jnp.where(ok, vals, 0.0)), (vals, ok)


# the planar chunk at LLVM optimisation level 1 (fast_compile, with the loop emitters): it
# compiled in 1.4 s instead of 1.8 s and ran no slower (warm planar designs 0.08 vs 0.095 s, a
# loaded machine); a float32 trajectory may differ by rounding (2 of 6 seeds: -6e-5 and +1e-7
# relative in the final value)
@soa_jit(static_argnames=("objective", "n_steps"), loop_emitters=_loop_emitters(5),
         fast_compile=_loop_emitters(5))
def _adam_chunk(state, offset, total, lr, data, objective, n_steps):
    """n_steps safeguarded Adam steps for every start; ``lr`` = (initial, final, jump)."""
    grad_fn = jax.value_and_grad(_total, has_aux=True)
    adam = _adam()
    z0 = state[0]
    bshape = (-1,) + (1,) * (z0.ndim - 1)

    def step(carry, i):
        z, best_z, best_v, opt, lrs = carry
        (_, (vals, ok)), g = grad_fn(z, data, objective)
        better = ok & (vals < best_v)
        best_z = jnp.where(better.reshape(bshape), z, best_z)
        best_v = jnp.where(better, vals, best_v)
        rej = ~ok | (vals > lr[2] * best_v)
        z = jnp.where(rej.reshape(bshape), best_z, z)
        opt = opt._replace(
            mu=jax.tree.map(lambda x: jnp.where(rej.reshape(bshape), 0.0, x), opt.mu),
            nu=jax.tree.map(lambda x: jnp.where(rej.reshape(bshape), 0.0, x), opt.nu))
        lrs = jnp.where(rej, 0.5 * lrs, lrs)
        direction, opt = adam.update(jnp.where(rej.reshape(bshape), 0.0, g), opt)
        frac = (offset + i) / jnp.maximum(total - 1, 1)
        rate = lr[1] + 0.5 * (lr[0] - lr[1]) * (1 + jnp.cos(jnp.pi * frac))
        z = z - (rate * lrs).reshape(bshape) * direction
        return (z, best_z, best_v, opt, lrs), (jnp.min(best_v), jnp.mean(ok))

    state, (hb, hok) = jax.lax.scan(step, state, jnp.arange(n_steps))
    return state, hb, hok


def _score(z, data, objective):
    return objective.score(z, data)


_score_jit = soa_jit(_score, static_argnames=("objective",), loop_emitters=_loop_emitters(2))


# =============================================================================== Hybrid
@dataclasses.dataclass(frozen=True)
class Hybrid:
    """:class:`CEM`, then :class:`Adam` from the best ``adam.n_starts`` elites of its last
    batch (the default strategy; its Adam starts from 16 elites).

    Args:
        cem: the sampling phase.
        adam: the refinement (``adam.steps = 0``: CEM only).

    Examples:
        >>> import robustgrasp as rg
        >>> rg.Hybrid(rg.CEM(n_samples=256), rg.Adam(steps=20, n_starts=8)).adam.steps
        20
    """

    cem: CEM = CEM()
    adam: Adam = Adam(n_starts=16)

    def __post_init__(self):
        if not isinstance(self.cem, CEM) or not isinstance(self.adam, Adam):
            raise ValueError("search: Hybrid(cem, adam) takes a CEM and an Adam")

    def run(self, objective, data, key, *, report: Report | None = None) -> SearchResult:
        ahead = self._trace_adam_ahead(objective, data, key)
        try:
            first = self.cem.run(objective, data, key, report=report)
        finally:
            if ahead is not None:
                ahead.join()
        if not math.isfinite(first.value) or self.adam.steps == 0:
            return first

        def report2(phase, done, total, best):  # the best so far includes the CEM phase
            report(phase, done, total, min(best, first.value))

        second = self.adam.run(objective, data, key, starts=first.elites,
                               start_values=first.elite_values,
                               report=None if report is None else report2)
        h = _history(first.history, second.history)
        h["evaluations"][len(first.history["best"]):] += first.evaluations
        h["best"] = np.minimum.accumulate(h["best"])
        best = second if second.value < first.value else first
        return SearchResult(best.z, best.value, second.elites, second.elite_values, h,
                            first.evaluations + second.evaluations)

    def _trace_adam_ahead(self, objective, data, key):
        """In a process that has not compiled Adam's program yet: trace and lower it on a second
        Python thread while XLA compiles the CEM step (XLA's compile releases the GIL), so that
        Adam's first call only compiles. A fresh process' first design: ~0.5 s less.

        Only tracing and lowering run on that thread: never an XLA compile or execution (two
        XLA:CPU executions from two Python threads deadlocked here once; two compiles did not
        overlap). The CEM step is lowered first on this thread, so that the two traces do not
        share the GIL; the thread is joined before Adam runs, and any error there is dropped
        (the real call then traces again and raises it).
        """
        if self.adam.steps == 0 or _adam_chunk._cache_size():
            return None
        self.cem.lower(objective, data, key)
        x64 = bool(jax.config.jax_enable_x64)  # a thread does not inherit `with enable_x64`

        def work():
            try:
                if bool(jax.config.jax_enable_x64) == x64:
                    self.adam.lower(objective, data, self.cem.n_elite())
            except Exception:  # noqa: BLE001 -- a warm-up only
                pass

        t = threading.Thread(target=work, name="robustgrasp-trace-adam", daemon=True)
        t.start()
        return t


#: the ``search=`` names: today's defaults of each strategy
_NAMES = {"hybrid": Hybrid, "cem": CEM, "sampling": CEM, "adam": Adam, "gradient": Adam}


def resolve_search(search):
    """A strategy object from ``search`` (a strategy, or a name: "hybrid", "cem" (alias
    "sampling"), "adam" (alias "gradient"))."""
    if isinstance(search, str):
        if search not in _NAMES:
            raise ValueError(f"search: expected a strategy (rg.Hybrid(), rg.CEM(), rg.Adam()) or "
                             f"one of {sorted(_NAMES)}, got {search!r}")
        return _NAMES[search]()
    if not isinstance(search, (CEM, Adam, Hybrid)):
        raise ValueError(f"search: expected rg.Hybrid(), rg.CEM(), rg.Adam() or a name, got "
                         f"{type(search).__name__}")
    return search


def search_name(search) -> str:
    return {CEM: "cem", Adam: "adam", Hybrid: "hybrid"}[type(search)]


def search_to_dict(search) -> dict:
    """A strategy as JSON: ``{"name": ..., hyper-parameters}`` (sweep configs, the CLI)."""
    search = resolve_search(search)
    d = {"name": search_name(search)}
    if isinstance(search, Hybrid):
        d.update(cem=dataclasses.asdict(search.cem), adam=dataclasses.asdict(search.adam))
    else:
        d.update(dataclasses.asdict(search))
    return d


def search_from_dict(d):
    """The strategy of :func:`search_to_dict`'s dict (or a name, or a strategy)."""
    if not isinstance(d, dict):
        return resolve_search(d)
    d = dict(d)
    name = d.pop("name", "hybrid")
    if name not in _NAMES:
        raise ValueError(f"search: unknown strategy {name!r}; expected one of {sorted(_NAMES)}")
    cls = _NAMES[name]
    try:
        if cls is Hybrid:
            return Hybrid(CEM(**d.get("cem", {})), Adam(**d.get("adam", {})))
        return cls(**d)
    except TypeError as e:
        raise ValueError(f"search: {e}") from None
