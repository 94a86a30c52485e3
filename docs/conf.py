"""Sphinx configuration: Markdown pages (MyST), furo, the references generated from the code.
Built offline (no intersphinx, no CDN): ``make docs``."""

import sys
from importlib.metadata import version as _version
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

project = "biorob-ocp"
author = "the biorob-ocp developers"
copyright = "2026, the biorob-ocp developers"
release = version = _version("biorob-ocp")

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinxarg.ext",
    "config_reference",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build"]
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

html_theme = "furo"
html_title = f"biorob-ocp {release}"
html_static_path = []

autodoc_typehints = "none"
autodoc_member_order = "bysource"
napoleon_google_docstring = False
napoleon_numpy_docstring = True
# docstrings name types of numpy, casadi, pinocchio and the standard library, which are not part of
# these pages (no intersphinx: the build is offline); every other reference must resolve
nitpick_ignore_regex = [
    (r"py:.*", r"(np|numpy|ca|casadi|pin|pinocchio|pathlib|typing|enum|dataclasses)\..*"),
    (r"py:.*", r"(ndarray|Path|Enum|str|int|float|bool|dict|list|tuple|None|Callable|optional)"),
    (r"py:exc", r"(KeyboardInterrupt|ValueError|OSError|RuntimeError)"),
]
suppress_warnings = ["myst.header"]
