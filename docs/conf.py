"""Sphinx configuration of the sysid_deep documentation.

Build with warnings as errors (what CI and ``tests/test_docs.py`` run)::

    sphinx-build -W -b html docs docs/_build/html

The package is imported from the source tree, so the API pages always describe the
code next to them.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
os.environ.setdefault("MPLBACKEND", "Agg")

import sysid_deep  # noqa: E402

project = "sysid_deep"
author = "sysid_deep developers"
copyright = "the sysid_deep developers"
version = release = sysid_deep.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx.ext.intersphinx",
    "numpydoc",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "README.md"]
templates_path = ["_templates"]

# -- API pages ------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = False
# document exactly the names in each module's __all__
autosummary_ignore_module_all = False
autodoc_member_order = "bysource"
autodoc_typehints = "none"
# numpydoc writes the Parameters/Returns sections; the class template lists members
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# -- Markdown pages (experiments, performance, validation, reproduction) -------------
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3

# -- cross-references to the libraries users combine this one with -------------------
# No inventory is downloaded (the build runs offline); references to other projects'
# objects are written as literals.
intersphinx_mapping = {}

html_theme = "alabaster"
html_static_path = []
html_title = f"sysid_deep {release}"
html_theme_options = {
    "description": "Deep dynamical models from image pixels, beside classical system identification",
    "fixed_sidebar": True,
    "page_width": "1180px",
    "body_max_width": "none",
}

# The Markdown pages are written beside the code that produces their numbers, by
# whoever owns that code. "results" lists the known ones that exist, then any other
# .md page of this folder, so the docs build (with -W) whatever pages exist.
RESULT_PAGES = ["experiments", "validation", "reproduction", "performance", "design"]


def markdown_pages():
    found = sorted(f[:-3] for f in os.listdir(HERE) if f.endswith(".md") and f != "README.md")
    return [p for p in RESULT_PAGES if p in found] + [p for p in found if p not in RESULT_PAGES]


def _results_toctree(app, docname, source):
    if docname == "results":
        source[0] = source[0].replace("   RESULT_PAGES", "\n".join(f"   {p}" for p in markdown_pages()))


def setup(app):
    app.connect("source-read", _results_toctree)
