"""Sphinx configuration of the dcm-bench documentation (scikit-image's stack: numpydoc, pydata theme, MyST)."""

import os
import shutil
import sys
import types

# Build from a source tree: the packages are importable from the repository root (studies/ is not
# documented: it is not installed).
sys.path.insert(0, os.path.abspath(".."))

# Importing ``bench.cli.__main__`` runs the CLI (it is ``python -m bench.cli``), and autosummary imports
# every submodule while it walks a package; an empty module stands in for it during the build.
sys.modules.setdefault("bench.cli.__main__", types.ModuleType("bench.cli.__main__"))

project = "dcm-bench"
author = "dcm-bench contributors"
copyright = "dcm-bench contributors"

try:
    from importlib.metadata import version as _version

    release = _version("dcm-bench")
except Exception:  # not installed
    release = "0.1.0"
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# generated/: the API stubs autosummary writes at build time (not committed).
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

# API reference: autosummary walks the packages (``:recursive:`` in api.md), so a module that moves or
# appears is documented without editing a list here. Its stubs are written anew on every build: a stub left
# from a module that has since moved would fail to import.
shutil.rmtree(os.path.join(os.path.dirname(os.path.abspath(__file__)), "generated"), ignore_errors=True)
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

html_theme = "pydata_sphinx_theme"
html_title = "dcm-bench"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
}
html_static_path = []
