"""The notebooks are narrative documentation: execute every one of them (slow; CI runs it once).

Each runs in a fresh kernel in a temporary directory. The kernel inherits the environment, so under
``CI=true`` a notebook may take its cheap path (fewer random samples; see its ``FAST`` flag). The
stored outputs, which the documentation renders, are checked by ``tests/test_docs.py``.
"""

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    # per-cell timeout: a cell that compiles a spatial search takes minutes on a shared machine
    client = nbclient.NotebookClient(nb, timeout=1500, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [
        out for cell in nb.cells if cell.cell_type == "code"
        for out in cell.get("outputs", []) if out.get("output_type") == "error"
    ]
    assert not errors
    text = "".join(
        out.get("text", "") for cell in nb.cells if cell.cell_type == "code"
        for out in cell.get("outputs", [])
    )
    assert "Traceback" not in text


def test_there_are_notebooks():
    assert NOTEBOOKS, "notebooks/ must hold the narrative documentation"
