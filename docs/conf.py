"""Sphinx configuration of the documentation site (``python -m sphinx -W --keep-going docs OUT``).

The pages are the Markdown files of ``docs/`` as they are (MyST), the method pages and the API
reference rendered from the module and function docstrings (autodoc + numpydoc), and the command
line guide from the argparse parser itself (``_ext/flexdesign_cli.py``): nothing here repeats their text.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "_ext"))

import flexdesign  # noqa: E402

project = "flexdesign"
author = "the flexdesign authors"
release = version = flexdesign.__version__

extensions = [
    "sphinx.ext.autodoc",
    "numpydoc",
    "myst_parser",
    "flexdesign_api",
    "flexdesign_cli",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
nitpicky = True
# the default theme (alabaster), wide enough for a command's help (80 columns) and a signature
html_theme_options = {"page_width": "1160px"}
myst_heading_anchors = 3  # [text](#a-heading) as on GitHub
autodoc_member_order = "bysource"
# autodoc documents the members that have a docstring (numpydoc's own member tables would list
# them twice); the fields of a dataclass are described once, in its Attributes section, and a
# reference to one links to its class (_ext/flexdesign_api.py).
numpydoc_show_class_members = False
# No inventories of other projects can be fetched here (no intersphinx): names of the standard
# library and of the dependencies are not checked, every name of flexdesign is.
_EXTERNAL = ("numpy", "np", "casadi", "ca", "collections", "pathlib", "sympy", "sp", "control", "ct",
             "scipy", "matplotlib", "argparse", "typing", "fmpy", "dask", "pyarrow", "pandas", "xml",
             "concurrent", "os", "io", "enum", "dataclasses", "threading", "multiprocessing")
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(_EXTERNAL)})(\..+)?"),
    (r"py:class", r"flexdesign\.cache\.[KV]"),  # the type variables of the generic caches
    # pieces of a signature Sphinx cannot parse (a dataclass's field(default_factory=...)):
    # it splits the annotations at their commas; they are types, not names to link
    (r"py:class", r".*[\[\]].*"),
]
