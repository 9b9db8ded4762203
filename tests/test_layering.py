"""The package's layers: no module imports a module of a higher layer (checked with ``ast``).

Layers, lowest first (a module may import its own layer and those below):

0. numerics: ``_numerics``, ``_linalg``, ``_highs``, ``_status``, ``_typing``, ``lie``
1. geometry: ``_contacts``, ``_grasp``, ``_friction``, ``_wrenches``, ``cones``, ``kinematics``
2. bound: ``_bound``, ``_pieces``, ``_closure``
3. preload: ``_problem``, ``_solvers``, ``_preload``, ``_lp``, ``_soa_lp``, ``_soa_spatial``,
   ``_batched``, ``_robust``, ``_certify``, ``_margins``
4. design: ``shapes``, ``_design``, ``_search``, ``_screen``, ``_synthesis``
5. applications: ``sim``, ``sweep``, ``plot``, ``cli``, ``_cache``

The package ``__init__`` re-exports every layer and is exempt. The sub-packages of layer 5 (and
``shapes``) do not import the package's ``__init__`` at module level (``import robustgrasp``,
``from .. import name``): that import runs while the package is half-initialised, a cycle.
Imports inside functions (lazy imports of heavy optional modules) follow the layers too.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).parent.parent / "src" / "robustgrasp"

LAYERS = {
    0: ("_numerics", "_linalg", "_highs", "_status", "_typing", "lie"),
    1: ("_contacts", "_grasp", "_friction", "_wrenches", "cones", "kinematics"),
    2: ("_bound", "_pieces", "_closure"),
    3: ("_problem", "_solvers", "solvers", "_preload", "_lp", "_soa_lp", "_soa_spatial",
        "_batched", "_robust", "_certify", "_margins"),
    4: ("shapes", "_design", "_search", "_screen", "_synthesis"),
    5: ("sim", "sweep", "plot", "cli", "_cache", "__main__"),
}
LAYER = {name: layer for layer, names in LAYERS.items() for name in names}
SUBPACKAGES = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}


def modules():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).with_suffix("")
        yield path, rel.parts


def top_of(parts):
    """The layer key of a module path inside the package ("sim" for sim/_verify)."""
    return parts[0]


def resolve(node, parts):
    """Top-level module names (in the package) an import statement reaches, with a flag for a
    bare import of the package ``__init__`` (``import robustgrasp``, ``from .. import f``)."""
    out = []
    if isinstance(node, ast.Import):
        for a in node.names:
            bits = a.name.split(".")
            if bits[0] == "robustgrasp":
                out.append((bits[1], False) if len(bits) > 1 else (None, True))
        return out
    if node.level == 0:
        if not (node.module or "").startswith("robustgrasp"):
            return out
        bits = node.module.split(".")[1:]
    else:
        pkg = list(parts[:-1])  # the importing module's package, inside robustgrasp
        up = node.level - 1
        if up > len(pkg):
            return out
        base = pkg[: len(pkg) - up] if up else pkg
        bits = base + (node.module.split(".") if node.module else [])
    if bits:
        return [(bits[0], False)]
    # "from .. import a, b": submodules are fine, other names come from __init__
    for a in node.names:
        out.append((a.name, False) if a.name in LAYER or a.name in SUBPACKAGES else
                   (None, True))
    return out


def imports(tree):
    """(node, at module level) for every import statement."""
    top = {id(n) for n in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, id(node) in top


def test_every_module_has_a_layer():
    missing = sorted({top_of(p) for _, p in modules()} - set(LAYER) - {"__init__"})
    assert not missing, f"modules without a layer (add them to LAYERS): {missing}"


@pytest.mark.parametrize("path,parts", list(modules()), ids=lambda x: "/".join(x)
                         if isinstance(x, tuple) else None)
def test_no_module_imports_upward(path, parts):
    if parts == ("__init__",):
        return
    me = top_of(parts)
    mine = LAYER[me]
    tree = ast.parse(path.read_text(), str(path))
    bad = []
    for node, module_level in imports(tree):
        for target, package_init in resolve(node, parts):
            if package_init:
                if module_level and me in SUBPACKAGES:
                    bad.append(f"line {node.lineno}: module-level import of the package "
                               "__init__ (a cycle); import the defining module instead")
                continue
            if target == me or target not in LAYER:
                continue
            if LAYER[target] > mine:
                bad.append(f"line {node.lineno}: {me} (layer {mine}) imports {target} "
                           f"(layer {LAYER[target]})")
    assert not bad, f"{'/'.join(parts)}: " + "; ".join(bad)


def test_the_checker_sees_an_upward_import():
    # the resolver on a synthetic module: layer 1 importing layer 3, relative and absolute
    tree = ast.parse("from ._robust import min_preload\nimport robustgrasp._certify\n"
                     "from . import _batched\n")
    found = [t for n, _ in imports(tree) for t, _ in resolve(n, ("_contacts",))]
    assert found == ["_robust", "_certify", "_batched"]
    tree = ast.parse("from .. import synthesize\nfrom .._bound import Bound\n")
    found = [r for n, _ in imports(tree) for r in resolve(n, ("sim", "_verify"))]
    assert found == [(None, True), ("_bound", False)]


def test_version_is_written_once_and_types_are_shipped():
    import importlib.metadata

    import robustgrasp as rg

    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    meta = tomllib.loads((SRC.parent.parent / "pyproject.toml").read_text())
    assert "version" not in meta["project"] and "version" in meta["project"]["dynamic"]
    assert meta["tool"]["hatch"]["version"]["path"] == "src/robustgrasp/__init__.py"
    assert importlib.metadata.version("robustgrasp") == rg.__version__
    assert (SRC / "py.typed").exists()


def test_import_loads_neither_scipy_nor_the_optional_extras():
    # start-up: `import robustgrasp` is jax and numpy; scipy (1-2 s with scipy.optimize), mujoco,
    # trimesh and dask load only where a function needs them
    import subprocess
    import sys

    code = ("import sys, robustgrasp; print(sorted(m for m in ('scipy', 'mujoco', 'trimesh', "
            "'dask', 'cvxpy', 'matplotlib.pyplot') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
