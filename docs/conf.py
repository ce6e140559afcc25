"""Sphinx configuration of the sb3-penguin documentation (``make docs``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))  # env_tables, version_tables: tables read from the code
sys.path.insert(0, str(ROOT))  # the packages themselves, also without an editable install

# Importing torch and the envs must not fight over the cores of a build machine.
os.environ.setdefault("OMP_NUM_THREADS", "1")

project = "sb3-penguin"
author = "sb3-penguin contributors"
copyright = "2025, sb3-penguin contributors"
try:
    from importlib.metadata import version as _version

    release = _version("sb3-penguin")
except Exception:  # not installed: the docs still build from the source tree
    release = ""
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "env_tables",
    "version_tables",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

# MyST: $...$ and $$...$$ maths, \begin{align} blocks, ::: fences, and anchors for headings down
# to level 3, so that pages can link to each other's sections as `page.md#section`.
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# autodoc: the docstrings are reST with :param x: fields; members in source order.
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}

html_theme = "furo"
html_title = f"sb3-penguin {release}".strip()
html_static_path: list[str] = []
html_show_sourcelink = False
pygments_style = "sphinx"
pygments_dark_style = "monokai"


# Module docstrings that docutils cannot parse, left out (with a note) until they are fixed: the
# simple table in penguin_envs.highway.observation has a first column one character narrower than
# ``vectors (N, 2, 2)`` ("Malformed table"). Empty this set once that table's borders are widened.
BROKEN_MODULE_DOCSTRINGS = {"penguin_envs.highway.observation"}


def _skip_broken_module_docstring(app, what, name, obj, options, lines):
    if what == "module" and name in BROKEN_MODULE_DOCSTRINGS:
        lines[:] = ["(The module docstring is left out here until its table is fixed; see the source.)"]


def setup(app):
    app.connect("autodoc-process-docstring", _skip_broken_module_docstring)
