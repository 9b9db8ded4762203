"""The README's Python example runs as written (slow: it synthesises and simulates)."""

import re
from pathlib import Path

import pytest

README = Path(__file__).parent.parent / "README.md"


def python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_the_two_commands():
    text = README.read_text()
    assert "make demo" in text and "make test" in text


@pytest.mark.slow
@pytest.mark.sim
def test_readme_example_runs():
    pytest.importorskip("mujoco")
    blocks = python_blocks()
    assert blocks
    ns = {}
    exec(compile(blocks[0], "README.md", "exec"), ns)
    assert ns["B"].points.shape == (20, 6) and int(ns["B"].dropped.sum()) == 4
    assert ns["cert"].robust
    assert ns["design"].certificate.robust
    assert ns["ds"].required_preload.shape == (500, 3, 2) and bool(ns["ds"].feasible.any())
    assert bool(ns["report"].held.all())
