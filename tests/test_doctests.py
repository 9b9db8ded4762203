"""The docstrings' ``Examples:`` sections run, and every public function and class has one.

1. ``test_docstring_examples_run``: :mod:`doctest` over every module of the package (private ones
   included: that is where the public objects are defined), one test per module. The examples run
   with ``rg`` (robustgrasp), ``np``, ``jnp``, ``jax``, ``math`` and ``shapes`` imported, in float64
   (tests/conftest.py), with ``ELLIPSIS`` and ``NORMALIZE_WHITESPACE``. A module whose optional
   extra is not installed is skipped. The modules in ``HEAVY`` (examples that compile a search,
   a batched LP or a MuJoCo model: ~10-40 s each on a shared 2-core machine) are ``slow``: CI runs
   them (``pytest -m slow``; the examples are already their cheapest form), the default
   ``make test`` runs the rest.
2. ``test_every_public_object_has_an_example``: the public functions and classes (``__all__`` of
   ``robustgrasp`` and of its public subpackages; constants are exempt) whose docstring has no
   ``Examples:`` section. A hard failure for the modules listed in ``STRICT``; for the others the
   names in ``MISSING_EXAMPLES`` are tolerated for now -- an explicit allow-list that each module's
   owner shrinks by writing the examples (``test_allow_list_is_not_stale`` fails when a listed
   name has gained its example or no longer exists, so the list only ever shrinks).
"""

from __future__ import annotations

import doctest
import importlib
import inspect
import math
import pkgutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robustgrasp as rg
from robustgrasp import shapes

#: modules whose public objects must all have an example (defining module prefixes)
STRICT = (
    "robustgrasp.shapes",
    "robustgrasp.sim",
    "robustgrasp.plot",
    "robustgrasp.kinematics",
    "robustgrasp.lie",
    "robustgrasp.sweep._config",
    "robustgrasp.sweep._executors",
    "robustgrasp.sweep._run",
    "robustgrasp.sweep._space",
    "robustgrasp.sweep._store",
)

#: public objects defined outside STRICT that have no ``Examples:`` section yet (module -> names)
MISSING_EXAMPLES = {
}

#: modules whose examples compile a search, a batched LP or a MuJoCo model (run as slow tests)
HEAVY = {
    "robustgrasp.plot._grasp",
    "robustgrasp.plot._sweep",
    "robustgrasp.shapes._mesh",
    "robustgrasp.sim._model",
    "robustgrasp.sim._verify",
    "robustgrasp.sweep._executors",
    "robustgrasp.sweep._run",
    "robustgrasp.sweep._store",
}

PUBLIC_PACKAGES = [rg, rg.shapes, rg.sim, rg.plot, rg.sweep, rg.cones, rg.kinematics, rg.lie]


def _modules():
    names = ["robustgrasp"]
    for info in pkgutil.walk_packages(rg.__path__, prefix="robustgrasp."):
        names.append(info.name)
    return sorted(names)


def _globs():
    return {"rg": rg, "np": np, "jnp": jnp, "jax": jax, "math": math, "shapes": shapes}


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.slow) if n in HEAVY else n for n in _modules()])
def test_docstring_examples_run(name):
    try:
        module = importlib.import_module(name)
    except ImportError as err:  # an optional extra that is not installed
        pytest.skip(f"{name}: {err}")
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, name, globs=_globs()) if t.examples]
    if name == "robustgrasp.sweep":
        # the package docstring's overview is a sketch of a multi-process sweep (it names an
        # output directory and a wrench set defined elsewhere), not an example to run
        tests = [t for t in tests if t.name != name]
    if not tests:
        pytest.skip(f"{name}: no examples")
    import matplotlib

    matplotlib.use("Agg")
    out = []
    for t in tests:
        runner.run(t, out=out.append)
    import matplotlib.pyplot as plt

    plt.close("all")
    assert runner.failures == 0, "".join(out)


def _public_objects():
    """(defining module, name, object) of every public function and class."""
    seen = {}
    for pkg in PUBLIC_PACKAGES:
        names = getattr(pkg, "__all__", None) or [
            n for n in vars(pkg) if not n.startswith("_") and callable(getattr(pkg, n))]
        for n in names:
            obj = getattr(pkg, n)
            if inspect.ismodule(obj) or not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue  # subpackages, constants
            mod = getattr(obj, "__module__", pkg.__name__)
            seen[(mod, obj.__name__)] = obj
    return sorted((m, n, o) for (m, n), o in seen.items())


def _has_example(obj):
    return "Examples:" in (inspect.getdoc(obj) or "")


def _strict(module):
    return any(module == p or module.startswith(p + ".") for p in STRICT)


def test_every_public_object_has_an_example():
    objects = _public_objects()
    assert len(objects) > 100
    missing = [(m, n) for m, n, o in objects if not _has_example(o)]
    strict = [f"{m}.{n}" for m, n in missing if _strict(m)]
    assert not strict, f"public objects without an Examples: section: {strict}"
    unlisted = [f"{m}.{n}" for m, n in missing
                if not _strict(m) and n not in MISSING_EXAMPLES.get(m, [])]
    assert not unlisted, (
        f"public objects without an Examples: section (write one, or list them in "
        f"MISSING_EXAMPLES): {unlisted}")


def test_allow_list_is_not_stale():
    objects = {(m, n): o for m, n, o in _public_objects()}
    stale = [f"{m}.{n}" for m, names in MISSING_EXAMPLES.items() for n in names
             if (m, n) not in objects or _has_example(objects[(m, n)])]
    assert not stale, f"remove from MISSING_EXAMPLES (they exist and have examples now): {stale}"
    assert not [m for m in MISSING_EXAMPLES if _strict(m)]
