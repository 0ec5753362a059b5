"""Sphinx configuration: the pages are MyST Markdown, the API reference is autodoc over the
docstrings (NumPy style, read by napoleon), and the CLI reference is generated from the parser
itself (sphinx-argparse), so none of them can drift from the code. ``make docs`` builds it with
warnings as errors."""

import os
import sys

sys.path.insert(0, os.path.abspath("../src"))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

project = "valuewalk"
author = "The valuewalk developers"
copyright = "2026, The valuewalk developers"

extensions = [
    "myst_nb",  # MyST Markdown pages, and the tutorial notebook executed at each build
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinxarg.ext",
]
exclude_patterns = ["_build", "screenshots.py"]
# the tutorial runs at each build; an error in it fails the build
nb_execution_mode = "force"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_execution_in_temp = True  # the figures it writes go to a temporary folder, not docs/
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = True
autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_default_options = {"members": True, "show-inheritance": False}

html_theme = "furo"
html_static_path = []
html_title = "valuewalk"

# The $...$ math renders with MathJax, from its CDN by default. VALUEWALK_DOCS_MATHJAX names a
# local copy (a MathJax 3 tex-svg.js) for a build that is viewed offline, as
# docs/screenshots.py does.
_local_mathjax = os.environ.get("VALUEWALK_DOCS_MATHJAX")
if _local_mathjax:
    html_static_path = [os.path.dirname(os.path.abspath(_local_mathjax))]
    mathjax_path = os.path.basename(_local_mathjax)
