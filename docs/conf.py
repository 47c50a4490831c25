"""Sphinx configuration of the alignest documentation site (docs/building.md).

The Markdown pages in docs/ are the source (MyST); the API reference is generated
from the NumPy-style docstrings (autodoc + autosummary + numpydoc); the gallery
(docs/examples/, sphinx-gallery) runs every example at build time. Build with

    python -m sphinx -W -b html docs docs/_build/html
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# document this checkout's package, whatever the environment has installed
sys.path.insert(0, str(ROOT))
# figures of the examples and of autodoc'd code without a display
os.environ.setdefault("MPLBACKEND", "Agg")

import alignest  # noqa: E402

project = "alignest"
author = "alignest developers"
copyright = "alignest developers"
release = version = alignest.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
exclude_patterns = [
    "_build",
    "Thumbs.db",
    ".DS_Store",
    # the gallery sources are Python; sphinx-gallery writes auto_examples/ from them
    "examples/**",
    "**/*.ipynb",
]

# --- MyST: the Markdown pages ---------------------------------------------------
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 4  # `[text](page.md#a-heading)` links resolve
# the pages link to files outside the site (scenarios, source files): not targets
suppress_warnings: list[str] = []

# --- API reference: autodoc + autosummary + numpydoc -----------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()

# --- sphinx-gallery: docs/examples/*.py, run at build time -----------------------
sphinx_gallery_conf = {
    "examples_dirs": ["examples"],
    "gallery_dirs": ["auto_examples"],
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "matplotlib_animations": False,
    "show_memory": False,
    "write_computation_times": False,  # no sg_execution_times page in docs/
    "reset_modules": ("matplotlib",),
}

# --- HTML -----------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"alignest {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
}
html_static_path: list[str] = []
