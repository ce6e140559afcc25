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
copyright = "sb3-penguin contributors"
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
# ignore-module-all: document each object once, in the module that defines it (a package's
# __all__ re-exports names from its submodules, and penguin_envs.mpe.compat re-exports mpe2's).
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}

html_theme = "furo"
html_title = f"sb3-penguin {release}".strip()
html_static_path: list[str] = []
html_show_sourcelink = False
pygments_style = "sphinx"
pygments_dark_style = "monokai"


def _check_results_page(app):
    """Warn (an error under -W) when a committed results report is missing from results.md."""
    page = (DOCS / "results.md").read_text()
    for report in sorted(ROOT.glob("results/**/results.md")):
        if "cache" in report.parts:
            continue
        include = "../" + report.relative_to(ROOT).as_posix()
        if include not in page:
            from sphinx.util import logging

            logging.getLogger(__name__).warning(
                f"{include} is not shown on the results page: add an include of it to docs/results.md"
            )


def setup(app):
    app.connect("builder-inited", _check_results_page)
