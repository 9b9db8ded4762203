"""Sphinx configuration for robustgrasp's documentation (``make docs``; strict: warnings fail).

Pages are MyST Markdown (myst-parser), notebooks are rendered from their stored outputs (myst-nb,
no execution here: the test suite executes them), the API reference is autodoc over the Google
docstrings (napoleon, through ``_ext/rgdocstrings.py``).
"""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "_ext"))
sys.path.insert(0, os.path.join(HERE, "..", "src"))

import robustgrasp  # noqa: E402

project = "robustgrasp"
author = "the robustgrasp authors"
copyright = "2026, the robustgrasp authors"
release = version = robustgrasp.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",  # its config values; the docstrings are converted by rgdocstrings
    "sphinx.ext.mathjax",
    "myst_nb",
    "rgdocstrings",
]

# --- pages -----------------------------------------------------------------------------------
root_doc = "index"
exclude_patterns = [
    "_build",
    "**.ipynb_checkpoints",
]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist", "attrs_inline"]
myst_heading_anchors = 3
nb_execution_mode = "off"  # render the stored outputs; tests/test_notebooks.py executes them
nb_merge_streams = True
suppress_warnings = ["mystnb.unknown_mime_type"]

# --- API reference ---------------------------------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "signature"
autodoc_class_signature = "mixed"
add_module_names = False
napoleon_google_docstring = False  # rgdocstrings runs napoleon's Google parser itself
napoleon_numpy_docstring = False
napoleon_use_ivar = True
napoleon_use_rtype = False

# Strict cross-references (-n): every py reference must resolve, except to libraries whose
# inventories are not fetched (the build runs offline) and to the private objects that some
# docstrings still name (listed one by one; the docstring rewrite after the API redesign removes
# them -- see docs/about.md).
nitpicky = True
nitpick_ignore_regex = [
    ("py:(class|obj|func|mod|data|meth|attr|exc)",
     r"(jax|jaxlib|numpy|np|scipy|optax|mujoco|matplotlib|mpl_toolkits|collections|typing"
     r"|concurrent|multiprocessing|pathlib|enum|dataclasses)(\..*)?"),
    ("py:class", r"(int|float|bool|str|tuple|list|dict|object|None|Any|Callable|Sequence)"),
    # jaxtyping shape annotations (robustgrasp._typing aliases) as autodoc renders them
    ("py:class", r"(jaxtyping(\..*)?|ndarray|'.*'|Points|Normals|Frames|PerContact|Wrench"
                 r"|Wrenches|WrenchMatrix|Directions|Values|VectorLike|WrenchLike"
                 r"|WrenchMatrixLike|IntStatus|StrStatus)"),
    # private engine modules and helpers that docstrings name
    ("py:(class|mod|func|meth)", r"robustgrasp\._.*"),
    ("py:func", r"(lp_rtol|load_rtol|equilibrium_tol|default_float)"),
    ("py:meth", r"PreloadStatus\.messages"),
    ("py:attr", r"(factor|mu_may_be_zero)"),
]
nitpick_ignore = [
    # private helpers that the engine's and design's docstrings name (their owners rewrite them)
    ("py:func", "robustgrasp._lp.solve_lp"),
    ("py:func", "robustgrasp._numerics.soa_jit"),
    ("py:func", "robustgrasp._numerics.load_rtol"),
    ("py:func", "robustgrasp._numerics.equilibrium_tol"),
    ("py:func", "support_hadamard"),  # robustgrasp._bound's private Hadamard ratios
    ("py:func", "default_cache_dir"),  # robustgrasp._cache.default_cache_dir, private
    ("py:func", "wrench_set"),  # epsilon_metric's docstring names a function that does not exist
    ("py:class", "robustgrasp.sweep._tasks.Chunk"),  # the private unit of work a Task computes
    ("py:class", "robustgrasp._search.SearchResult"),  # what a strategy's run returns to synthesize
]

# --- HTML ------------------------------------------------------------------------------------
html_theme = "sphinx_book_theme"
html_title = "robustgrasp"
html_theme_options = {
    "show_toc_level": 2,
    "use_download_button": True,
    "home_page_in_toc": True,
}
html_static_path = ["_static"]
html_css_files = ["custom.css"]
