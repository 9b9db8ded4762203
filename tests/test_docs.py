"""The documentation site's sources: complete API reference, true test citations, runnable pages.

Fast checks of what the strict build (``make docs``, run by CI) cannot see: that every public name
is documented, that every test the theory and errata pages cite exists, that the notebooks are
stored executed and work outside this repository (Colab), and that the pages cite nothing a reader
cannot open. The getting-started example is executed (slow).
"""

import ast
import importlib
import json
import re
from pathlib import Path

import pytest

import robustgrasp as rg

ROOT = Path(__file__).parent.parent
DOCS = ROOT / "docs"
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
#: figures each stored notebook must show (the sweeps notebook has one study)
MIN_FIGURES = {"06_sweeps.ipynb": 1}
PAGES = sorted(DOCS.glob("*.md")) + sorted((DOCS / "api").glob("*.md"))


def documented_names():
    """Fully qualified names given to autodoc directives in docs/api/*.md."""
    names, modules = set(), set()
    for page in sorted((DOCS / "api").glob("*.md")):
        current = None
        for line in page.read_text().splitlines():
            m = re.match(r"\s*\.\. currentmodule:: (\S+)", line)
            if m:
                current = m.group(1)
                continue
            m = re.match(r"\s*\.\. auto(function|class|data|exception|module):: (\S+)", line)
            if not m:
                continue
            kind, name = m.groups()
            if kind == "module":
                modules.add(name)
            elif "." in name or current is None:  # a dotted name is absolute, as for autodoc
                names.add(name)
            else:
                names.add(f"{current}.{name}")
    return names, modules


def test_every_public_name_is_in_the_api_reference():
    names, modules = documented_names()
    missing = []
    for name in rg.__all__:
        obj = getattr(rg, name)
        if isinstance(obj, type(rg)):  # a public submodule: whole-module page or every member
            members = getattr(obj, "__all__", None) or [
                n for n in vars(obj) if not n.startswith("_") and callable(getattr(obj, n))
            ]
            if obj.__name__ in modules:
                assert getattr(obj, "__all__", None), f"{obj.__name__}: automodule needs __all__"
                continue
            full = [f"{obj.__name__}.{n}" for n in members]
            missing += [n for n in full if n not in names]
        elif f"robustgrasp.{name}" not in names:
            missing.append(f"robustgrasp.{name}")
    assert not missing, f"not in docs/api/*.md: {missing}"


def test_documented_names_exist():
    names, modules = documented_names()
    for mod in modules:
        importlib.import_module(mod)
    for name in names:
        mod, _, attr = name.rpartition(".")
        assert hasattr(importlib.import_module(mod), attr), name


def _test_functions():
    found = set()
    for path in (ROOT / "tests").glob("test_*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and node.name.startswith("test_"):
                found.add((path.name, node.name))
    return found


def test_cited_tests_exist():
    """Every ``file.py::test_name`` (or ``::test_name`` continuing the last file) in the pages."""
    found = _test_functions()
    cited = []
    for page in PAGES:
        last = None
        for m in re.finditer(r"`(test_\w+\.py)?::(test_\w+)`", page.read_text()):
            last = m.group(1) or last
            cited.append((page.name, last, m.group(2)))
    assert len(cited) > 60
    wrong = [c for c in cited if (c[1], c[2]) not in found]
    assert not wrong, f"cited tests that do not exist: {wrong}"


def test_theory_page_has_an_anchor_per_fact():
    theory = (DOCS / "theory.md").read_text()
    for label in [f"theory-f{i}" for i in range(1, 9)] + ["theory-closure", "theory-physics"]:
        assert f"({label})=" in theory, label
    errata = (DOCS / "errata.md").read_text()
    for label in ["formula-18", "example-3", "example-4", "example-5", "example-6", "f5"]:
        assert f"(errata-{label})=" in errata, label


def test_every_notebook_is_rendered_in_the_site():
    index = (DOCS / "index.md").read_text()
    for path in NOTEBOOKS:
        assert f"notebooks/{path.stem}\n" in index, f"{path.name} is not in the index's toctree"


def test_pages_cite_nothing_a_reader_cannot_open():
    for page in PAGES + NOTEBOOKS:
        text = page.read_text()
        # internal notes the users do not have (spelled apart so that this file does not match)
        assert "DESIGN" + ".md" not in text and "seeds" + "/" not in text, page.name
        assert not re.search(r"\bissue \d+", text), page.name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_stored_executed_with_figures(path):
    nb = json.loads(path.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    counts = [c["execution_count"] for c in code]
    assert counts == list(range(1, len(code) + 1)), "execute top to bottom and save the outputs"
    outputs = [o for c in code for o in c["outputs"]]
    assert not [o for o in outputs if o["output_type"] == "error"]
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= MIN_FIGURES.get(path.name, 3)
    text = "".join("".join(o.get("text", "")) for o in outputs)
    assert "Traceback" not in text and "Warning" not in text


@pytest.mark.parametrize("path", sorted((ROOT / "notebooks").glob("*.ipynb")), ids=lambda p: p.name)
def test_notebook_runs_in_colab_and_shows_figures_inline(path):
    nb = json.loads(path.read_text())
    if nb.get("nbformat_minor", 0) >= 5:  # nbformat 4.5 requires cell ids (a warning, i.e. error)
        assert all("id" in c for c in nb["cells"]), "cells without an id"
    code = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]
    assert 'find_spec("robustgrasp")' in code[0] and "pip" in code[0], "first cell: install"
    for src in code:
        assert "matplotlib.use(" not in src, "figures must show inline"
        assert "/tmp" not in src, "write nothing to /tmp"


def python_blocks(page):
    return re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), flags=re.S)


@pytest.mark.slow
def test_getting_started_example_runs():
    blocks = python_blocks("getting-started.md")
    assert blocks
    ns = {}
    exec(compile(blocks[0], "getting-started.md", "exec"), ns)
    assert ns["B"].points.shape == (20, 6) and int(ns["B"].dropped.sum()) == 4
    assert ns["cert"].robust and ns["cert"].conditional
    assert float(ns["res10"].value) <= float(ns["res"].value)
    assert ns["design"].certificate.robust
