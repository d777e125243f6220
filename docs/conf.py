"""Sphinx configuration of the wipcas documentation (``make docs``; docs/dev/docs.md).

Offline and deterministic: no intersphinx, no remote images, the tutorials run with
fixed seeds, the generated pages (docs/reference/) are written from the code by
docs/_ext/wipcas_docs.py before the sources are read.  Warnings are errors (``-W``).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# Sphinx loads local extensions by module name from sys.path: docs/_ext is this site's
sys.path.insert(0, str(HERE / "_ext"))

os.environ.setdefault("MPLBACKEND", "Agg")

from wipcas.base.version import version as _version  # noqa: E402

project = "wipcas"
author = "the wipcas developers"
copyright = "the wipcas developers"
release = version = _version()

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx_gallery.gen_gallery",
    "wipcas_docs",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "reference/exit-codes.md", "reference/layers.md", "reference/exports.md",
                    "reference/modules.md", "tutorials_src/*.md", "**/README.md",
                    "tutorials/*.ipynb",
                    "tutorials/*.py", "tutorials/*.zip", "tutorials/*.json", "tutorials/*.codeobj.json"]
templates_path = []

myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3
# pages added as docs/<topic>.md (Feature guides) may skip a heading level: not a build error
suppress_warnings = ["myst.header"]

autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "none"           # the signatures say it; types in prose where needed
autodoc_class_signature = "mixed"
autoclass_content = "class"        # not __init__: CasADi subclasses carry CasADi's long text
napoleon_numpy_docstring = True
napoleon_google_docstring = False

html_theme = "furo"
html_title = f"wipcas {release}"
html_static_path = []
html_last_updated_fmt = None
html_copy_source = False

# sphinx-gallery: the tutorials (docs/tutorials_src/plot_*.py) are executed at every build
sphinx_gallery_conf = {
    "examples_dirs": ["tutorials_src"],
    "gallery_dirs": ["tutorials"],
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "write_computation_times": False,
    "show_memory": False,
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reset_modules": ("matplotlib",),
    "capture_repr": ("_repr_html_", "__repr__"),
    "min_reported_time": 10**9,
}
