"""Sphinx configuration of the dampstab documentation (built by .ci/run with -W)."""

from __future__ import annotations

import importlib.metadata

project = "dampstab"
author = "the dampstab developers"
copyright = "2026, the dampstab developers"
release = importlib.metadata.version("dampstab")
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
autosummary_generate = True
autodoc_typehints = "none"  # numpydoc renders the types of the docstrings
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]
html_theme = "pydata_sphinx_theme"
html_title = "dampstab"
html_static_path: list[str] = []
# the documentation is built offline: no intersphinx inventories are fetched
# numpydoc renames the citations of References sections; those the text does not cite are
# listed all the same (a References section is a reading list, not only footnotes)
suppress_warnings = ["ref.citation"]
